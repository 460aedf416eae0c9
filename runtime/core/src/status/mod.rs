//! Live status of running topologies: what `runtime status` shows.
//!
//! Every actor has an [`ActorLive`](live::ActorLive): lock-free counters its executor updates
//! on each tick (ticks, tick-time histogram, deadline misses, overruns, errors, queue drops,
//! swaps, refusals, last error). When a run is started with status on (`runtime up` and
//! `runtime node` do), a thread of its process reads them every [`PERIOD`] into a
//! [`NodeStatus`] and publishes it as JSON:
//!
//! - on this host, over iceoryx2, as the service `rt/<topology>/@status/<node>` (history 1,
//!   so a reader that joins gets the last one); `runtime status` lists these services;
//! - to other hosts, over the node's zenoh session when it has one, as a queryable on the key
//!   of the same name; `runtime status FILE --host H` asks every node of the other hosts.
//!
//! The reader never touches the realtime path: it loads atomics, and the publisher thread runs
//! at normal priority. JSON keeps the status readable from any language (`jq`, Python).

pub mod discover;
pub mod live;
mod publish;

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

pub use publish::StatusPublisher;

/// How often a running process publishes its status.
pub const PERIOD: Duration = Duration::from_millis(500);

/// The window over which the tick rate is measured.
const RATE_WINDOW: Duration = Duration::from_secs(5);

/// The iceoryx2 flavour of the status services.
pub(crate) type Svc = iceoryx2::prelude::ipc_threadsafe::Service;

/// An iceoryx2 node for publishing or reading statuses, after removing what dead processes
/// left behind (so their stale status services go too).
pub(crate) fn shm_node() -> Result<iceoryx2::node::Node<Svc>, String> {
    use iceoryx2::prelude::*;
    crate::transport::shm::quiet_iceoryx2_logs();
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("iceoryx2 node: {e:?}"))?;
    node.try_cleanup_dead_nodes();
    Ok(node)
}

/// The iceoryx2 service, and zenoh key, of `node`'s status in a run of `topology`.
pub fn key(topology: &str, node: &str) -> String {
    format!("rt/{topology}/@status/{node}")
}

/// The status of the actors one process runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NodeStatus {
    /// The topology (its run name).
    pub topology: String,
    /// The node (`main` for a run of every actor in one process).
    pub node: String,
    /// The host of the node.
    pub host: String,
    /// The process.
    pub pid: u32,
    /// `wall` or `sim`.
    pub clock: String,
    /// Seconds since the actors started.
    pub uptime_s: f64,
    /// Simulated seconds so far (deterministic runs).
    #[serde(default)]
    pub sim_time_s: Option<f64>,
    /// Where this status came from: `iceoryx2` (this host) or `zenoh` (another host).
    #[serde(default)]
    pub via: String,
    /// Its actors, in topology order.
    pub actors: Vec<ActorStatus>,
}

/// The status of one actor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorStatus {
    /// The actor.
    pub name: String,
    /// `realtime`, `thread` or `async`.
    pub class: String,
    /// `50 Hz` or `on port, …`.
    pub trigger: String,
    /// Ticks completed.
    pub ticks: u64,
    /// Ticks per second over the last few seconds.
    pub rate_hz: f64,
    /// Median tick time, µs (wall clock; `None` before the first tick).
    pub tick_p50_us: Option<f64>,
    /// 99th percentile tick time, µs.
    pub tick_p99_us: Option<f64>,
    /// Longest tick, µs.
    pub tick_max_us: Option<f64>,
    /// Ticks of a periodic actor that ended after its next period had begun.
    pub deadline_misses: u64,
    /// Periods skipped because it fell more than a period behind.
    pub overruns: u64,
    /// Ticks that returned an error.
    pub errors: u64,
    /// Messages its queue inputs dropped.
    pub queue_drops: u64,
    /// Models or weights swapped in.
    pub swaps: u64,
    /// Offers refused.
    pub refused: u64,
    /// Whether a panic disabled it.
    pub disabled: bool,
    /// The last error (tick error, refusal, panic), if any.
    pub last_error: Option<String>,
    /// How long ago it happened, seconds.
    pub last_error_age_s: Option<f64>,
    /// Median wake-up latency of a periodic thread actor, µs (woke after its deadline by).
    #[serde(default)]
    pub wake_p50_us: Option<f64>,
    /// 99th percentile wake-up latency, µs.
    #[serde(default)]
    pub wake_p99_us: Option<f64>,
    /// Largest wake-up latency, µs.
    #[serde(default)]
    pub wake_max_us: Option<f64>,
    /// The model versions it runs (hot-swapping actors), by model name.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub models: std::collections::BTreeMap<String, u64>,
    /// What a long-running actor last said it is doing ([`crate::Context::set_progress`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress: Option<String>,
}

/// One actor as the board shows it.
pub(crate) struct BoardActor {
    pub name: String,
    pub class: String,
    pub trigger: String,
    pub live: Arc<live::ActorLive>,
    /// (when, ticks) samples over the last [`RATE_WINDOW`].
    history: VecDeque<(Instant, u64)>,
}

impl BoardActor {
    pub fn new(spec: &crate::topology::ActorSpec, live: Arc<live::ActorLive>) -> Self {
        use crate::topology::Trigger;
        let trigger = match &spec.trigger {
            Trigger::Rate { hz, .. } => format!("{hz} Hz"),
            Trigger::On(ports) => format!("on {}", ports.join(", ")),
        };
        Self::named(&spec.name, &spec.class.to_string(), &trigger, live)
    }

    pub fn named(name: &str, class: &str, trigger: &str, live: Arc<live::ActorLive>) -> Self {
        Self {
            name: name.into(),
            class: class.into(),
            trigger: trigger.into(),
            live,
            history: VecDeque::new(),
        }
    }
}

/// What one process publishes about its actors.
pub(crate) struct Board {
    pub topology: String,
    pub node: String,
    pub host: String,
    pub clock: &'static str,
    /// The simulated clock of a deterministic run.
    pub sim_clock: Option<crate::clock::Clock>,
    pub started: Instant,
    pub actors: Vec<BoardActor>,
}

impl Board {
    /// The status now; remembers tick counts for the rate.
    pub fn snapshot(&mut self) -> NodeStatus {
        let now = Instant::now();
        let started = self.started;
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        let actors = self
            .actors
            .iter_mut()
            .map(|a| {
                let c = a.live.counters();
                a.history.push_back((now, c.ticks));
                while a
                    .history
                    .front()
                    .is_some_and(|(t, _)| now.duration_since(*t) > RATE_WINDOW)
                {
                    a.history.pop_front();
                }
                // Until the window is full, count from the start of the run.
                let (since, base) = match a.history.front() {
                    Some(&(t, n)) if now.duration_since(started) > RATE_WINDOW => (t, n),
                    _ => (started, 0),
                };
                let span = now.duration_since(since).as_secs_f64();
                let rate_hz = if span > 0.0 {
                    (c.ticks - base) as f64 / span
                } else {
                    0.0
                };
                let times = a.live.tick_times();
                let p50 = times.quantile(0.5);
                let last = a.live.last_error();
                ActorStatus {
                    name: a.name.clone(),
                    class: a.class.clone(),
                    trigger: a.trigger.clone(),
                    ticks: c.ticks,
                    rate_hz,
                    tick_p50_us: p50.map(us),
                    tick_p99_us: times.quantile(0.99).map(us),
                    tick_max_us: p50.map(|_| us(times.max())),
                    deadline_misses: c.deadline_misses,
                    overruns: c.overruns,
                    errors: c.errors,
                    queue_drops: c.queue_drops,
                    swaps: c.swaps,
                    refused: c.refused,
                    disabled: c.disabled,
                    last_error_age_s: last
                        .as_ref()
                        .map(|e| now.duration_since(e.at).as_secs_f64()),
                    last_error: last.map(|e| e.message),
                    wake_p50_us: a.live.wakeups().quantile(0.5).map(us),
                    wake_p99_us: a.live.wakeups().quantile(0.99).map(us),
                    wake_max_us: a
                        .live
                        .wakeups()
                        .quantile(0.5)
                        .map(|_| us(a.live.wakeups().max())),
                    models: a.live.model_versions(),
                    progress: a.live.progress(),
                }
            })
            .collect();
        NodeStatus {
            topology: self.topology.clone(),
            node: self.node.clone(),
            host: self.host.clone(),
            pid: std::process::id(),
            clock: self.clock.to_owned(),
            uptime_s: now.duration_since(started).as_secs_f64(),
            sim_time_s: self.sim_clock.as_ref().map(|c| c.now().as_secs_f64()),
            via: String::new(),
            actors,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn a_snapshot_shows_counters_percentiles_and_the_last_error() {
        let live = Arc::new(live::ActorLive::default());
        let mut board = Board {
            topology: "t".into(),
            node: "n".into(),
            host: "h".into(),
            clock: "wall",
            sim_clock: None,
            started: Instant::now() - Duration::from_secs(2),
            actors: vec![
                BoardActor::named("policy", "realtime", "50 Hz", Arc::clone(&live)),
                BoardActor::named("idle", "thread", "on x", Arc::default()),
            ],
        };
        for _ in 0..100 {
            live.tick_done(Duration::from_micros(40));
        }
        live.tick_failed(&"sensor value out of range");
        live.deadline_missed();
        let s = board.snapshot();
        assert_eq!((s.topology.as_str(), s.actors.len()), ("t", 2));
        let p = &s.actors[0];
        assert_eq!((p.name.as_str(), p.trigger.as_str()), ("policy", "50 Hz"));
        assert_eq!((p.ticks, p.errors, p.deadline_misses), (100, 1, 1));
        // 100 ticks over the 2 s since the start.
        assert!((45.0..=55.0).contains(&p.rate_hz), "rate {}", p.rate_hz);
        let p50 = p.tick_p50_us.expect("timed ticks");
        assert!((40.0..=45.0).contains(&p50), "p50 {p50}");
        assert_eq!(p.last_error.as_deref(), Some("sensor value out of range"));
        let idle = &s.actors[1];
        assert_eq!(
            (idle.ticks, idle.tick_p50_us, idle.trigger.as_str()),
            (0, None, "on x")
        );
        assert_eq!(s.sim_time_s, None);
        assert_eq!(
            (p.progress.as_deref(), idle.progress.as_deref()),
            (None, None)
        );
        // A long-running actor's progress line shows, the last one only, cut to length.
        live.set_progress("update 1/2930");
        live.set_progress("update 2/2930, rolling error 31.0 mm");
        let s = board.snapshot();
        assert_eq!(
            s.actors[0].progress.as_deref(),
            Some("update 2/2930, rolling error 31.0 mm")
        );
        live.set_progress(&"é".repeat(500));
        let long = board.snapshot().actors[0]
            .progress
            .clone()
            .expect("progress");
        assert_eq!(long.chars().count(), live::PROGRESS_CHARS);
        // A deterministic run's status says how far simulated time has got.
        let clock = crate::clock::Clock::sim();
        clock.set(crate::clock::Time::ZERO.after(Duration::from_millis(2500)));
        board.sim_clock = Some(clock);
        assert_eq!(board.snapshot().sim_time_s, Some(2.5));
        // It round-trips through JSON, the form it is published in.
        let json = serde_json::to_string(&s).expect("json");
        assert_eq!(serde_json::from_str::<NodeStatus>(&json).expect("back"), s);
    }
}
