//! The supervisor behind `runtime up` for topologies with several nodes: one child process per
//! node (`runtime node FILE --node NAME`), started in file order, each awaited until ready.
//!
//! Children talk back on stdout with lines starting with `@` (`@ready`, `@stopped REASON`);
//! every other line is the node's own output and is passed through. Children run in their own
//! process group, so a Ctrl-C at the terminal reaches the supervisor only; it then stops the
//! nodes one by one in reverse start order (SIGTERM, then SIGKILL after [`STOP_GRACE`]), so
//! that consumers go before producers. A child also gets SIGTERM if the supervisor dies.
//!
//! When a node's process ends, its restart policy decides: `never` leaves it down,
//! `on-failure` restarts it unless it finished cleanly, `always` restarts it unless the run is
//! ending. Restarts back off from [`FIRST_BACKOFF`] doubling to [`MAX_BACKOFF`], at most
//! [`RESTART_BUDGET`] times per node. The successor cleans up the dead process's iceoryx2
//! resources when it starts, and the peers, which never stopped, reconnect to it.
//! A node that reports `@stopped requested` (an actor finished the task) ends the run.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use runtime_core::topology::{RestartPolicy, Topology};

/// How long a node may take to build its actors and report ready.
pub const READY_TIMEOUT: Duration = Duration::from_secs(120);
/// How long a node gets to stop after SIGTERM before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(10);
/// How long a node that exited cleanly is given for its `@stopped` line to arrive.
const STOPPED_LINE_WAIT: Duration = Duration::from_secs(2);
/// First delay before a restart.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(200);
/// Longest delay before a restart.
pub const MAX_BACKOFF: Duration = Duration::from_secs(5);
/// Restarts allowed per node and run.
pub const RESTART_BUDGET: u32 = 5;

/// The file a node writes (its recording), from the node's name.
pub type NodeFile = Box<dyn Fn(&str) -> PathBuf>;

/// What every node process is started with.
pub struct Launch {
    /// The `runtime` executable.
    pub exe: PathBuf,
    /// The topology file.
    pub file: PathBuf,
    /// Arguments passed to every `runtime node` (seed, name).
    pub args: Vec<String>,
    /// End of the run, if it has a duration.
    pub deadline: Option<Instant>,
    /// The recording file of each node, if recording.
    pub record: Option<NodeFile>,
}

impl Launch {
    /// `runtime node FILE --node NODE` with the common arguments.
    pub fn command(&self, node: &str) -> Command {
        let mut cmd = Command::new(&self.exe);
        cmd.arg("node")
            .arg(&self.file)
            .arg("--node")
            .arg(node)
            .args(&self.args);
        if let Some(record) = &self.record {
            cmd.arg("--record").arg(record(node));
        }
        cmd
    }
}

enum Event {
    Line {
        node: usize,
        generation: u32,
        line: String,
    },
}

struct Proc {
    name: String,
    policy: RestartPolicy,
    child: Option<Child>,
    generation: u32,
    restarts: u32,
    backoff: Duration,
    restart_at: Option<Instant>,
    ready: bool,
    stopped: Option<String>,
    outcome: Option<String>,
}

/// How the supervised run ended.
pub struct Outcome {
    /// Whether every node ended cleanly (or was stopped) and none was given up on.
    pub success: bool,
}

fn spawn(
    launch: &Launch,
    node: &str,
    index: usize,
    generation: u32,
    tx: &Sender<Event>,
) -> anyhow::Result<Child> {
    let mut cmd = launch.command(node);
    if let Some(deadline) = launch.deadline {
        let left = deadline.saturating_duration_since(Instant::now());
        cmd.arg("--duration")
            .arg(format!("{:.3}", left.as_secs_f64().max(0.001)));
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .process_group(0);
    // SAFETY: prctl is async-signal-safe; it only asks the kernel to send SIGTERM to this
    // child when the supervisor dies, so that no node outlives it.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting node `{node}` ({})", launch.exe.display()))?;
    let stdout = child.stdout.take().context("node stdout")?;
    let tx = tx.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx
                .send(Event::Line {
                    node: index,
                    generation,
                    line,
                })
                .is_err()
            {
                break;
            }
        }
    });
    Ok(child)
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown status".into(),
    }
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, sig) };
}

struct Supervisor<'a> {
    launch: &'a Launch,
    procs: Vec<Proc>,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    stdout: std::io::Stdout,
}

impl Supervisor<'_> {
    fn handle(&mut self, event: Event) {
        let Event::Line {
            node,
            generation,
            line,
        } = event;
        let p = &mut self.procs[node];
        if generation != p.generation {
            // Output of a predecessor still draining: pass through, but no control lines.
            if !line.starts_with('@') {
                let _ = writeln!(self.stdout, "{line}");
            }
            return;
        }
        if line == "@ready" {
            p.ready = true;
            let pid = p.child.as_ref().map_or(0, Child::id);
            tracing::info!("node `{}` ready (pid {pid})", p.name);
        } else if let Some(reason) = line.strip_prefix("@stopped ") {
            p.stopped = Some(reason.to_owned());
        } else {
            let _ = writeln!(self.stdout, "{line}");
        }
    }

    fn pump(&mut self, timeout: Duration) {
        match self.rx.recv_timeout(timeout) {
            Ok(e) => {
                self.handle(e);
                while let Ok(e) = self.rx.try_recv() {
                    self.handle(e);
                }
            }
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {}
        }
    }

    fn start(&mut self, i: usize) -> anyhow::Result<()> {
        let p = &mut self.procs[i];
        p.generation += 1;
        p.ready = false;
        p.stopped = None;
        p.child = Some(spawn(self.launch, &p.name, i, p.generation, &self.tx)?);
        Ok(())
    }

    fn wait_ready(&mut self, i: usize) -> anyhow::Result<()> {
        let until = Instant::now() + READY_TIMEOUT;
        while !self.procs[i].ready {
            if let Some(status) = self.procs[i]
                .child
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten())
            {
                self.pump(Duration::from_millis(50));
                bail!(
                    "node `{}` ended before it was ready ({})",
                    self.procs[i].name,
                    describe(status)
                );
            }
            if Instant::now() > until {
                bail!(
                    "node `{}` was not ready within {} s",
                    self.procs[i].name,
                    READY_TIMEOUT.as_secs()
                );
            }
            self.pump(Duration::from_millis(20));
        }
        Ok(())
    }

    /// Stops every running node, last started first.
    fn stop_all(&mut self) {
        for i in (0..self.procs.len()).rev() {
            let Some(child) = self.procs[i].child.as_ref() else {
                continue;
            };
            signal(child, libc::SIGTERM);
            let until = Instant::now() + STOP_GRACE;
            while let Some(child) = self.procs[i].child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    self.pump(Duration::from_millis(20));
                    let p = &mut self.procs[i];
                    p.outcome
                        .get_or_insert_with(|| format!("stopped ({})", describe(status)));
                    p.child = None;
                    break;
                }
                if Instant::now() > until {
                    let _ = child.kill();
                    tracing::warn!(
                        "node `{}` did not stop within {} s: killed it",
                        self.procs[i].name,
                        STOP_GRACE.as_secs()
                    );
                }
                self.pump(Duration::from_millis(20));
            }
        }
    }

    /// A node's process ended on its own; returns true if that ends the run.
    fn ended(&mut self, i: usize, status: ExitStatus) -> bool {
        let p = &mut self.procs[i];
        p.child = None;
        let clean = status.success() && p.stopped.is_some();
        let reason = p.stopped.clone().unwrap_or_default();
        if clean && reason == "requested" {
            tracing::info!("node `{}` finished its task: stopping the others", p.name);
            p.outcome = Some("finished the task".into());
            return true;
        }
        let restart = match p.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !clean,
            RestartPolicy::Always => reason != "duration",
        };
        let what = if clean {
            format!("ended ({reason})")
        } else {
            format!("died ({})", describe(status))
        };
        if !restart {
            if clean {
                tracing::info!("node `{}` {what}", p.name);
            } else {
                tracing::error!(
                    "node `{}` {what}; restart policy {:?} leaves it down",
                    p.name,
                    p.policy
                );
            }
            p.outcome = Some(what);
            return false;
        }
        if p.restarts >= RESTART_BUDGET {
            tracing::error!(
                "node `{}` {what}; its {RESTART_BUDGET} restarts are used up: leaving it down",
                p.name
            );
            p.outcome = Some(format!("{what}, restart budget used up"));
            return false;
        }
        p.restarts += 1;
        tracing::warn!(
            "node `{}` {what}; restarting in {} ms ({}/{RESTART_BUDGET})",
            p.name,
            p.backoff.as_millis(),
            p.restarts
        );
        p.restart_at = Some(Instant::now() + p.backoff);
        p.backoff = (p.backoff * 2).min(MAX_BACKOFF);
        false
    }
}

/// Runs every node of `topology` as a child process until the run ends.
pub fn run(
    topology: &Topology,
    launch: &Launch,
    interrupt: &Arc<AtomicBool>,
) -> anyhow::Result<Outcome> {
    let (tx, rx) = channel();
    let mut sup = Supervisor {
        launch,
        procs: topology
            .nodes
            .iter()
            .map(|n| Proc {
                name: n.name.clone(),
                policy: n.restart,
                child: None,
                generation: 0,
                restarts: 0,
                backoff: FIRST_BACKOFF,
                restart_at: None,
                ready: false,
                stopped: None,
                outcome: None,
            })
            .collect(),
        tx,
        rx,
        stdout: std::io::stdout(),
    };
    for i in 0..sup.procs.len() {
        let started = sup.start(i).and_then(|()| sup.wait_ready(i));
        if let Err(e) = started {
            sup.stop_all();
            return Err(e);
        }
    }
    tracing::info!(
        "all {} nodes of `{}` are up",
        sup.procs.len(),
        topology.name
    );
    loop {
        if interrupt.load(Ordering::Relaxed) {
            tracing::info!("stopping every node");
            break;
        }
        sup.pump(Duration::from_millis(20));
        let mut finish = false;
        for i in 0..sup.procs.len() {
            let status = sup.procs[i]
                .child
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten());
            if let Some(status) = status {
                // Read what it said last before judging how it ended. A clean exit says
                // `@stopped` first, but on a loaded machine its reader thread can lag behind the
                // exit: wait for that line (briefly), or a clean stop would read as a death.
                let until = Instant::now() + STOPPED_LINE_WAIT;
                loop {
                    sup.pump(Duration::from_millis(20));
                    let said = sup.procs[i].stopped.is_some();
                    if said || !status.success() || Instant::now() > until {
                        break;
                    }
                }
                finish |= sup.ended(i, status);
            }
            if sup.procs[i].restart_at.is_some_and(|t| Instant::now() >= t) {
                sup.procs[i].restart_at = None;
                if let Err(e) = sup.start(i) {
                    tracing::error!("{e:#}");
                    sup.procs[i].outcome = Some("could not be restarted".into());
                }
            }
        }
        let idle = sup
            .procs
            .iter()
            .all(|p| p.child.is_none() && p.restart_at.is_none());
        if finish || idle {
            break;
        }
    }
    sup.stop_all();
    let mut success = true;
    for p in &sup.procs {
        let outcome = p.outcome.clone().unwrap_or_else(|| "stopped".into());
        success &= !(outcome.contains("died")
            || outcome.contains("could not")
            || outcome.contains("budget"));
        eprintln!("node `{}`: {} restart(s); {outcome}", p.name, p.restarts);
    }
    Ok(Outcome { success })
}

/// The path of the running `runtime` executable, to start node processes with.
pub fn current_exe() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("finding the runtime executable")
}
