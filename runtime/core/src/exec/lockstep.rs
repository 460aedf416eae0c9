//! Lockstep: one deterministic run on simulated time, split over several processes.
//!
//! Each node process runs a [`SimCore`] over its own actors; topics between nodes go over
//! iceoryx2. A coordinator (the `runtime up` supervisor) owns simulated time and advances all
//! nodes together, so the run stays bit-for-bit repeatable although it spans processes:
//!
//! 1. The coordinator picks the earliest pending event time `T` over all nodes.
//! 2. It sends `@step T …` to each node with an event due at `T`, **one node at a time, in
//!    file order**. A node first collects the wake-ups of messages that reached it, then runs
//!    every event up to `T`. Because steps never overlap, what a node reads from shared memory
//!    never depends on timing.
//! 3. If any node sent a message across processes during the pass, every node is polled
//!    (`@poll T`) so that the receivers schedule their triggers at `T`; a trigger at `T` makes
//!    `T` the earliest time again, and the pass repeats.
//!
//! Episodes, stop requests and [metrics](crate::metrics) are per process; the coordinator
//! carries the highest episode and the stop decision in every `@step`, and passes each node's
//! metric records to the others before their next command. The run's digest is a BLAKE3
//! hash over the nodes' digests in file order.
//!
//! The protocol is text lines, one command or reply per line (`@`-prefixed; a node's other
//! output lines are its own):
//!
//! | from | line | meaning |
//! |---|---|---|
//! | node | `@ready` | actors built and started |
//! | coordinator | `@poll T` | collect wake-ups at time `T` (ns) |
//! | coordinator | `@step T EPISODE STOPPING` | catch up, collect wake-ups, run events ≤ `T` |
//! | node | `@next NEXT SENT EPISODE STOP BUSY` | state after a poll or step (`NEXT` is `-` when idle) |
//! | both | `@metric NAME VALUE` | a metric recorded in another process (before a command or `@next`) |
//! | coordinator | `@end REASON T` | run the stop hooks; the run ended at `T` |
//! | node | `@done DIGEST MESSAGES` | final digest and message count |
//! | node | `@zsent KEY=N …` | samples published so far on these zenoh topics (before `@next`) |
//! | coordinator | `@await N` | first wait until the topics from other hosts brought `N` samples |
//!
//! Nodes on other hosts get their commands over zenoh (see [`super::lockstep_remote`]).
//! Delivery there is asynchronous, so the coordinator adds a barrier: from the `@zsent`
//! counts it knows how many samples each node's imported topics carry, and sends `@await`
//! before a node's next command; the node waits for them and fires their wake-ups in a fixed
//! order. Before it reports ready, a node waits until its publishers see their subscribers on
//! the other hosts, so no first message is lost. The run stays bit-for-bit what it is on one
//! host.

use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicBool, Ordering};

use std::collections::HashMap;
use std::time::Duration;

use super::sim::SimCore;
use super::{RunError, RunOptions, RunReport, StopReason};
use crate::clock::Time;
use crate::registry::Registry;
use crate::topology::{Carrier, Topology};
use crate::transport::TopicKey;
use crate::transport::shm::WakeMode;
use crate::transport::zenoh::{Zenoh, key_expr};

/// A protocol failure: a node died, or a line made no sense.
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// The other side closed the connection.
    #[error("{0} hung up")]
    HungUp(String),
    /// A line that is not part of the protocol.
    #[error("{who}: unexpected line `{line}`")]
    Protocol {
        /// Who sent it.
        who: String,
        /// The line.
        line: String,
    },
    /// Reading or writing failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// How long a node waits for its first subscribers on other hosts.
pub const ROUTE_TIMEOUT: Duration = Duration::from_secs(300);
/// How long a node waits for samples from other hosts it was told to expect.
pub const AWAIT_TIMEOUT: Duration = Duration::from_secs(120);

/// Per node (in the order of `nodes`), the zenoh keys of the topics it reads from other hosts.
pub fn imports(topology: &Topology, nodes: &[&str]) -> Vec<Vec<String>> {
    let node_of = |actor: &str| topology.actor(actor).map(|a| a.node.as_str());
    nodes
        .iter()
        .map(|n| {
            let mut keys: Vec<String> = topology
                .links
                .iter()
                .filter(|l| l.carrier == Carrier::Zenoh && node_of(&l.to_actor) == Some(n))
                .map(|l| key_expr(&TopicKey::new(&topology.name, &l.from_actor, &l.from_port)))
                .collect();
            keys.sort();
            keys.dedup();
            keys
        })
        .collect()
}

fn reason_name(r: StopReason) -> &'static str {
    match r {
        StopReason::Duration => "duration",
        StopReason::Requested => "requested",
        StopReason::Interrupted => "interrupted",
        StopReason::Idle => "idle",
    }
}

fn parse_reason(s: &str) -> Option<StopReason> {
    Some(match s {
        "duration" => StopReason::Duration,
        "requested" => StopReason::Requested,
        "interrupted" => StopReason::Interrupted,
        "idle" => StopReason::Idle,
        _ => return None,
    })
}

fn state_line(core: &SimCore, sent: u64) -> String {
    let next = core
        .next_time()
        .map_or_else(|| "-".to_owned(), |t| t.as_nanos().to_string());
    format!(
        "@next {next} {sent} {} {} {}",
        core.control.episode(),
        u8::from(core.control.stop_requested() || core.stopping == Some(StopReason::Requested)),
        u8::from(core.busy())
    )
}

/// Runs node `options.node` of `topology` under a coordinator that speaks the protocol on the
/// commands / replies `channel` opens (given the node's zenoh transport, if it has one). Returns the node's report when the coordinator ends the run (or
/// hangs up).
pub fn run_node<R: BufRead, W: Write>(
    topology: &Topology,
    registry: &Registry,
    options: &RunOptions,
    channel: impl FnOnce(Option<&Zenoh>) -> Result<(R, W), RunError>,
) -> Result<RunReport, RunError> {
    let (mut core, fabric) = SimCore::new(topology, registry, options, WakeMode::Polled)?;
    let (commands, mut replies) = channel(fabric.zenoh())?;
    let shm = fabric.shm().cloned();
    let zenoh = fabric.zenoh().cloned();
    let sent = || shm.as_ref().map_or(0, |s| s.sent()) + zenoh.as_ref().map_or(0, |z| z.sent());
    let poll = |core: &mut SimCore| {
        if let Some(s) = &shm {
            s.poll_wakes();
        }
        if let Some(z) = &zenoh {
            z.poll_wakes();
        }
        core.collect_wakes();
    };
    let io = |e: std::io::Error| RunError::Os(e);
    let mut reported: HashMap<TopicKey, u64> = HashMap::new();
    core.control.metrics().enable_journal();
    writeln!(replies, "@ready").map_err(io)?;
    replies.flush().map_err(io)?;
    let never = AtomicBool::new(false);
    let mut stop = StopReason::Interrupted;
    for line in commands.lines() {
        let line = line.map_err(io)?;
        let words: Vec<&str> = line.split_whitespace().collect();
        let time = |w: Option<&&str>| w.and_then(|w| w.parse::<u64>().ok()).map(Time);
        match words.as_slice() {
            ["@metric", name, value] => {
                if let Ok(v) = value.parse::<f64>() {
                    core.control.metrics().record_remote(name, v);
                }
                continue;
            }
            ["@hello"] => continue,
            ["@await", n] => {
                let (Some(z), Ok(n)) = (&zenoh, n.parse::<u64>()) else {
                    break;
                };
                if !z.wait_received(n, AWAIT_TIMEOUT) {
                    return Err(RunError::Transport(format!(
                        "{n} samples from other hosts were due, {} arrived within {} s",
                        z.received_total(),
                        AWAIT_TIMEOUT.as_secs()
                    )));
                }
                continue;
            }
            ["@poll", t] => {
                if let Some(t) = time(Some(t)) {
                    core.now = core.now.max(t);
                }
                poll(&mut core);
            }
            ["@step", t, episode, stopping] => {
                let Some(t) = time(Some(t)) else { break };
                core.control
                    .catch_up_episode(episode.parse().unwrap_or_default());
                if *stopping == "1" {
                    core.stop(StopReason::Requested);
                }
                core.now = core.now.max(t);
                core.clock.set(core.now);
                poll(&mut core);
                core.run_through(t, &never);
            }
            ["@end", reason, t] => {
                stop = parse_reason(reason).unwrap_or(StopReason::Interrupted);
                if let Some(t) = time(Some(t)) {
                    core.now = core.now.max(t);
                }
                break;
            }
            _ => {
                tracing::error!("lockstep: unexpected command `{line}`; ending this node");
                break;
            }
        }
        for (name, value) in core.control.metrics().take_journal() {
            writeln!(
                replies,
                "@metric {} {value}",
                name.replace(char::is_whitespace, "_")
            )
            .map_err(io)?;
        }
        if let Some(z) = &zenoh {
            let mut changed: Vec<String> = Vec::new();
            for (k, n) in z.sent_by_topic() {
                if reported.get(&k) != Some(&n) {
                    changed.push(format!("{}={n}", key_expr(&k)));
                    reported.insert(k, n);
                }
            }
            if !changed.is_empty() {
                writeln!(replies, "@zsent {}", changed.join(" ")).map_err(io)?;
            }
        }
        writeln!(replies, "{}", state_line(&core, sent())).map_err(io)?;
        replies.flush().map_err(io)?;
    }
    let report = core.finish(stop);
    writeln!(
        replies,
        "@done {} {}",
        report.digest.as_deref().unwrap_or("-"),
        report.messages
    )
    .map_err(io)?;
    replies.flush().map_err(io)?;
    Ok(report)
}

/// The coordinator's end of one node.
pub trait NodeLink {
    /// The node's name, for errors.
    fn name(&self) -> &str;
    /// Sends one command line.
    fn send(&mut self, line: &str) -> Result<(), LockstepError>;
    /// The next protocol (`@`) line from the node; other lines are the node's own output and
    /// are passed on by the implementation.
    fn recv(&mut self) -> Result<String, LockstepError>;
}

#[derive(Clone, Copy, Default)]
struct NodeState {
    next: Option<Time>,
    sent: u64,
    episode: u64,
    stop: bool,
    busy: bool,
}

/// Reads a node's `@next` reply; the `@metric` lines before it go to `metrics`, the counts
/// of its `@zsent` lines into `zsent`.
fn read_state(
    link: &mut dyn NodeLink,
    metrics: &mut Vec<String>,
    zsent: &mut HashMap<String, u64>,
) -> Result<NodeState, LockstepError> {
    let mut line = link.recv()?;
    loop {
        if line.starts_with("@metric ") {
            metrics.push(line);
        } else if let Some(counts) = line.strip_prefix("@zsent ") {
            for item in counts.split_whitespace() {
                if let Some((key, n)) = item.rsplit_once('=')
                    && let Ok(n) = n.parse()
                {
                    zsent.insert(key.to_owned(), n);
                }
            }
        } else {
            break;
        }
        line = link.recv()?;
    }
    let bad = || LockstepError::Protocol {
        who: link.name().to_owned(),
        line: line.clone(),
    };
    let w: Vec<&str> = line.split_whitespace().collect();
    let ["@next", next, sent, episode, stop, busy] = w.as_slice() else {
        return Err(bad());
    };
    Ok(NodeState {
        next: match *next {
            "-" => None,
            t => Some(Time(t.parse().map_err(|_| bad())?)),
        },
        sent: sent.parse().map_err(|_| bad())?,
        episode: episode.parse().map_err(|_| bad())?,
        stop: *stop == "1",
        busy: *busy == "1",
    })
}

/// The coordinator's view of the nodes, and the metric records on their way between them.
struct Coordinator<'a> {
    states: Vec<NodeState>,
    outbox: Vec<Vec<String>>,
    /// Samples published so far per zenoh topic.
    zsent: HashMap<String, u64>,
    /// Per node, the zenoh topics it imports, and the count it was last told to await.
    imports: &'a [Vec<String>],
    awaited: Vec<u64>,
}

impl Coordinator<'_> {
    /// Sends `command` to node `i`, after the metric records the others made meanwhile and,
    /// if samples from other hosts are due, an `@await`.
    fn send(
        &mut self,
        links: &mut [&mut dyn NodeLink],
        i: usize,
        command: &str,
    ) -> Result<(), LockstepError> {
        for line in std::mem::take(&mut self.outbox[i]) {
            links[i].send(&line)?;
        }
        let due: u64 = self
            .imports
            .get(i)
            .into_iter()
            .flatten()
            .filter_map(|k| self.zsent.get(k))
            .sum();
        if due > self.awaited[i] {
            self.awaited[i] = due;
            links[i].send(&format!("@await {due}"))?;
        }
        links[i].send(command)
    }

    /// Reads node `i`'s state, passing its metric records to every other node.
    fn read(&mut self, links: &mut [&mut dyn NodeLink], i: usize) -> Result<(), LockstepError> {
        let mut metrics = Vec::new();
        self.states[i] = read_state(&mut *links[i], &mut metrics, &mut self.zsent)?;
        if !metrics.is_empty() {
            for (j, outbox) in self.outbox.iter_mut().enumerate() {
                if j != i {
                    outbox.extend(metrics.iter().cloned());
                }
            }
        }
        Ok(())
    }

    fn poll_all(&mut self, links: &mut [&mut dyn NodeLink], t: Time) -> Result<(), LockstepError> {
        for i in 0..links.len() {
            self.send(links, i, &format!("@poll {}", t.as_nanos()))?;
        }
        for i in 0..links.len() {
            self.read(links, i)?;
        }
        Ok(())
    }
}

/// How a lockstep run ended.
#[derive(Clone, Debug)]
pub struct LockstepOutcome {
    /// Why.
    pub stop: StopReason,
    /// Simulated time covered.
    pub elapsed: std::time::Duration,
    /// BLAKE3 over the nodes' digests, in file order.
    pub digest: String,
    /// Messages published by all nodes.
    pub messages: u64,
    /// Rounds of steps run.
    pub steps: u64,
}

/// Drives the nodes behind `links` (in file order, each already `@ready`) through
/// `duration` of simulated time; `imports` lists each node's topics from other hosts (see
/// [`imports`]). See the module docs.
pub fn coordinate(
    links: &mut [&mut dyn NodeLink],
    imports: &[Vec<String>],
    duration: std::time::Duration,
    interrupt: &AtomicBool,
) -> Result<LockstepOutcome, LockstepError> {
    let end = Time::ZERO.after(duration);
    let mut nodes = Coordinator {
        states: vec![NodeState::default(); links.len()],
        outbox: vec![Vec::new(); links.len()],
        zsent: HashMap::new(),
        imports,
        awaited: vec![0; links.len()],
    };
    nodes.poll_all(links, Time::ZERO)?;
    let mut stopping: Option<StopReason> = None;
    let mut now = Time::ZERO;
    let mut steps = 0u64;
    let stop = loop {
        if stopping.is_none() {
            if interrupt.load(Ordering::Relaxed) {
                stopping = Some(StopReason::Interrupted);
            } else if nodes.states.iter().any(|s| s.stop) {
                stopping = Some(StopReason::Requested);
            }
        }
        let states = &nodes.states;
        let busy = states.iter().any(|s| s.busy);
        if let Some(reason) = stopping
            && !busy
        {
            break reason;
        }
        // While stopping, only nodes with async ticks under way still matter.
        let due = states
            .iter()
            .filter(|s| stopping.is_none() || s.busy)
            .filter_map(|s| s.next)
            .min();
        let Some(t) = due else {
            break stopping.unwrap_or(StopReason::Idle);
        };
        if t > end {
            now = end;
            break stopping.unwrap_or(StopReason::Duration);
        }
        now = t;
        let episode = states.iter().map(|s| s.episode).max().unwrap_or(0);
        let sent_before: u64 = states.iter().map(|s| s.sent).sum();
        for i in 0..links.len() {
            let state = nodes.states[i];
            if state.next.is_some_and(|n| n <= t) && (stopping.is_none() || state.busy) {
                let command = format!(
                    "@step {} {episode} {}",
                    t.as_nanos(),
                    u8::from(stopping.is_some())
                );
                nodes.send(links, i, &command)?;
                nodes.read(links, i)?;
            }
        }
        steps += 1;
        if nodes.states.iter().map(|s| s.sent).sum::<u64>() != sent_before {
            nodes.poll_all(links, t)?;
        }
    };
    let mut hasher = blake3::Hasher::new();
    let mut messages = 0;
    for i in 0..links.len() {
        nodes.send(
            links,
            i,
            &format!("@end {} {}", reason_name(stop), now.as_nanos()),
        )?;
    }
    for link in links.iter_mut() {
        let line = link.recv()?;
        let w: Vec<&str> = line.split_whitespace().collect();
        let ["@done", digest, count] = w.as_slice() else {
            return Err(LockstepError::Protocol {
                who: link.name().to_owned(),
                line,
            });
        };
        hasher.update(digest.as_bytes());
        messages += count.parse::<u64>().unwrap_or(0);
    }
    Ok(LockstepOutcome {
        stop,
        elapsed: now.since(Time::ZERO),
        digest: hasher.finalize().to_hex().to_string(),
        messages,
        steps,
    })
}
