//! Executors: what ticks the actors of a checked topology.
//!
//! - [`sim`]: the deterministic executor — one thread, discrete events on simulated time.
//! - [`wall`]: the wall-clock executor — a thread per `realtime`/`thread` actor, tokio for
//!   `async` actors.
//!
//! Both build the actors the same way ([`build_actors`]): every actor gets its ports from the
//! in-process transport, a [`Context`] with its own seeded generator, and, if it is
//! event-driven, a wake handle on its `on:` inputs. Both survive a failing actor: a tick that
//! returns an error is logged and counted; a tick that panics disables that actor only.

pub mod hosts;
pub mod lockstep;
pub mod lockstep_remote;
pub mod placement;
pub mod realtime;
pub mod replay;
pub mod sim;
pub mod wall;

use std::collections::HashMap;
use std::fmt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use crate::actor::{ActorError, Context, DynActor, RunControl};
use crate::clock::Clock;
use crate::port::{BuildError, Deferral, InputWiring, Ports};
use crate::registry::Registry;
use crate::status::live::ActorLive;
use crate::status::{Board, BoardActor, StatusPublisher};
use crate::topology::{ActorSpec, ExecClass, Topology, Trigger};
use crate::transport::fabric::Fabric;
use crate::transport::{Tap, TopicKey, Wake};

/// How a run is started and observed.
#[derive(Clone, Default)]
pub struct RunOptions {
    /// Stop after this long (simulated time in deterministic mode). Deterministic runs need one.
    pub duration: Option<Duration>,
    /// Set from outside (Ctrl-C) to stop the run.
    pub interrupt: Arc<AtomicBool>,
    /// Shown every publication, in order (recorders, test probes).
    pub taps: Vec<Arc<dyn Tap>>,
    /// Run only this node's actors (a node process); `None` runs every actor here.
    pub node: Option<String>,
    /// Called once every actor of this process is built and started.
    pub on_ready: Option<Arc<dyn Fn() + Send + Sync>>,
    /// Actors replaced by recorded publications.
    pub replay: Option<Arc<replay::Replay>>,
    /// Certificate folder for links between hosts, instead of the one the file names.
    pub certificates: Option<std::path::PathBuf>,
    /// Publish the actors' live status for `runtime status` (see [`crate::status`]).
    pub status: bool,
}

impl RunOptions {
    /// Options for a run of `duration`.
    pub fn for_duration(duration: Duration) -> Self {
        Self {
            duration: Some(duration),
            ..Default::default()
        }
    }
}

/// Shows each publication to several taps.
pub(crate) struct Taps(pub Vec<Arc<dyn Tap>>);

impl Tap for Taps {
    fn published(&self, key: &TopicKey, type_name: &'static str, bytes: &[u8]) {
        for t in &self.0 {
            t.published(key, type_name, bytes);
        }
    }
}

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// An actor could not be built.
    #[error("building actor `{actor}`: {source}")]
    Build {
        /// The actor.
        actor: String,
        /// Why.
        source: BuildError,
    },
    /// An actor's start hook failed.
    #[error("starting actor `{actor}`: {source}")]
    Start {
        /// The actor.
        actor: String,
        /// Why.
        source: ActorError,
    },
    /// A topology references a kind this registry lacks (a different registry than checked it).
    #[error("actor `{actor}`: kind `{kind}` is not registered")]
    UnknownKind {
        /// The actor.
        actor: String,
        /// The kind.
        kind: String,
    },
    /// A deterministic run was asked for without a duration.
    #[error("a deterministic run needs a duration")]
    NoDuration,
    /// `--node` names a node the topology lacks.
    #[error("the topology has no node `{0}`")]
    UnknownNode(String),
    /// The iceoryx2 transport could not start.
    #[error("starting the iceoryx2 transport: {0}")]
    Transport(String),
    /// The OS refused a thread or runtime.
    #[error("starting the executor: {0}")]
    Os(#[from] std::io::Error),
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Its duration elapsed.
    Duration,
    /// An actor asked it to stop.
    Requested,
    /// Ctrl-C or the caller's stop flag.
    Interrupted,
    /// Nothing was left to happen (deterministic mode without periodic actors).
    Idle,
}

/// What one actor did during a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActorStats {
    /// The actor.
    pub name: String,
    /// Its class.
    pub class: String,
    /// Ticks completed.
    pub ticks: u64,
    /// Ticks that returned an error.
    pub errors: u64,
    /// Periods skipped because a tick (or the machine) ran late, or a busy async actor.
    pub overruns: u64,
    /// Ticks of a periodic actor that ended after its next period had begun (wall clock).
    pub deadline_misses: u64,
    /// Whether a panic disabled it.
    pub panicked: bool,
    /// Longest tick, measured on the wall clock (in deterministic mode too: it is reported,
    /// never published, so the trace stays the same).
    pub max_tick: Duration,
    /// 99th percentile tick duration (wall clock).
    pub p99_tick: Option<Duration>,
    /// Wake-up latency of a periodic thread actor (wall clock): p50, p99, p99.9, max.
    pub wakeup: Option<[Duration; 4]>,
    /// Models swapped in (hot swap).
    pub swaps: u64,
    /// Offers refused.
    pub refused: u64,
}

/// The outcome of a run.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// Time covered (simulated or wall).
    pub elapsed: Duration,
    /// Why it ended.
    pub stop: StopReason,
    /// Per-actor statistics, in topology order.
    pub actors: Vec<ActorStats>,
    /// Trace digest (deterministic mode only).
    pub digest: Option<String>,
    /// Messages published (deterministic mode only).
    pub messages: u64,
    /// Wall-clock measurements the actors recorded.
    pub metrics: std::collections::BTreeMap<String, crate::metrics::Summary>,
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "run ended after {:.3} s ({:?})",
            self.elapsed.as_secs_f64(),
            self.stop
        )?;
        writeln!(
            f,
            "{:<20} {:<9} {:>10} {:>7} {:>9} {:>7} {:>12} {:>19}",
            "actor",
            "class",
            "ticks",
            "errors",
            "overruns",
            "misses",
            "max tick µs",
            "wake p99/max µs"
        )?;
        for a in &self.actors {
            let wake = a.wakeup.map_or_else(
                || "-".to_owned(),
                |w| {
                    format!(
                        "{:.1}/{:.1}",
                        w[1].as_secs_f64() * 1e6,
                        w[3].as_secs_f64() * 1e6
                    )
                },
            );
            writeln!(
                f,
                "{:<20} {:<9} {:>10} {:>7} {:>9} {:>7} {:>12.1} {:>19}{}{}",
                a.name,
                a.class,
                a.ticks,
                a.errors,
                a.overruns,
                a.deadline_misses,
                a.max_tick.as_secs_f64() * 1e6,
                wake,
                if a.swaps + a.refused > 0 {
                    format!("  (swaps {}, refused {})", a.swaps, a.refused)
                } else {
                    String::new()
                },
                if a.panicked {
                    "  (panicked, disabled)"
                } else {
                    ""
                }
            )?;
        }
        if let Some(d) = &self.digest {
            writeln!(f, "messages published: {}", self.messages)?;
            write!(f, "trace digest: {d}")?;
        }
        Ok(())
    }
}

/// One built actor and everything needed to drive it.
pub(crate) struct Instance {
    pub spec: ActorSpec,
    pub actor: Box<dyn DynActor>,
    pub ctx: Context,
    pub deferral: Option<Arc<Deferral>>,
    /// Its counters, shared with the status publisher.
    pub live: Arc<ActorLive>,
    /// Whether a panic disabled it.
    panicked: bool,
    /// Tick errors so far (for quieting the log).
    errors: u64,
    /// The episode this actor was last reset for.
    pub episode: u64,
}

impl Instance {
    /// Runs one tick, counting errors and its wall-clock duration and containing panics.
    /// Returns false if the actor is (now) disabled.
    pub fn tick(&mut self) -> bool {
        if self.panicked {
            return false;
        }
        let episode = self.ctx.episode();
        if episode != self.episode {
            self.episode = episode;
            self.reset();
            if self.panicked {
                return false;
            }
        }
        let started = Instant::now();
        let (actor, ctx) = (&mut self.actor, &mut self.ctx);
        match catch_unwind(AssertUnwindSafe(|| actor.tick(ctx))) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                self.errors += 1;
                self.live.tick_failed(&e);
                if self.errors <= 5 {
                    tracing::warn!(actor = %self.spec.name, "tick failed: {e}");
                } else if self.errors == 6 {
                    tracing::warn!(actor = %self.spec.name, "tick failed again; further errors are only counted");
                }
            }
            Err(_) => {
                tracing::error!(actor = %self.spec.name, "tick panicked; the actor is disabled for the rest of the run");
                self.panicked = true;
                self.live
                    .disable("tick panicked; disabled for the rest of the run");
                return false;
            }
        }
        self.live.tick_done(started.elapsed());
        self.ctx.count_tick();
        true
    }

    fn reset(&mut self) {
        let (actor, ctx) = (&mut self.actor, &mut self.ctx);
        if catch_unwind(AssertUnwindSafe(|| actor.reset(ctx))).is_err() {
            tracing::error!(actor = %self.spec.name, "reset panicked; the actor is disabled");
            self.panicked = true;
            self.live
                .disable("reset panicked; disabled for the rest of the run");
        }
    }

    pub fn stop(&mut self) {
        let (actor, ctx) = (&mut self.actor, &mut self.ctx);
        if catch_unwind(AssertUnwindSafe(|| actor.stop(ctx))).is_err() {
            tracing::error!(actor = %self.spec.name, "stop hook panicked");
        }
    }

    /// What it did, for the run's report.
    pub fn stats(&self) -> ActorStats {
        let c = self.live.counters();
        ActorStats {
            name: self.spec.name.clone(),
            class: self.spec.class.to_string(),
            ticks: c.ticks,
            errors: c.errors,
            overruns: c.overruns,
            deadline_misses: c.deadline_misses,
            panicked: self.panicked,
            max_tick: self.live.tick_times().max(),
            p99_tick: self.live.tick_times().quantile(0.99),
            wakeup: self.live.wakeups().quantile(0.5).map(|p50| {
                let w = self.live.wakeups();
                let q = |q| w.quantile(q).unwrap_or_default();
                [p50, q(0.99), q(0.999), w.max()]
            }),
            swaps: c.swaps,
            refused: c.refused,
        }
    }
}

/// Starts publishing the status of `actors` (this process's), if `options` ask for it.
pub(crate) fn publish_status(
    topology: &Topology,
    options: &RunOptions,
    clock: &Clock,
    actors: &[Instance],
    transport: &Fabric,
) -> Option<StatusPublisher> {
    if !options.status {
        return None;
    }
    let node = options.node.as_deref();
    let host = node
        .and_then(|n| crate::topology::hosts::host_of(topology, n))
        .or_else(|| topology.hosts.first().map(|h| h.name.as_str()))
        .unwrap_or("local");
    let board = Board {
        topology: topology.name.clone(),
        node: node.unwrap_or("main").to_owned(),
        host: host.to_owned(),
        clock: if clock.is_sim() { "sim" } else { "wall" },
        sim_clock: clock.is_sim().then(|| clock.clone()),
        started: Instant::now(),
        actors: actors
            .iter()
            .map(|i| BoardActor::new(&i.spec, Arc::clone(&i.live)))
            .collect(),
    };
    Some(StatusPublisher::start(
        board,
        transport.zenoh().map(|z| z.session()),
    ))
}

/// Builds the actors of `topology` that run in this process (all, or those of `node`) on
/// `transport`, in file order, and runs their start hooks.
#[allow(clippy::too_many_arguments)]
pub(crate) fn build_actors(
    topology: &Topology,
    registry: &Registry,
    node: Option<&str>,
    transport: &Fabric,
    clock: &Clock,
    control: &Arc<RunControl>,
    mut wake_for: impl FnMut(usize, &ActorSpec) -> Option<Arc<dyn Wake>>,
    defer_async: bool,
    replay: Option<&replay::Replay>,
) -> Result<Vec<Instance>, RunError> {
    let mut instances = Vec::with_capacity(topology.actors.len());
    for spec in topology
        .actors
        .iter()
        .filter(|a| node.is_none_or(|n| a.node == n))
    {
        let index = instances.len();
        let kind = registry
            .get(&spec.kind)
            .ok_or_else(|| RunError::UnknownKind {
                actor: spec.name.clone(),
                kind: spec.kind.clone(),
            })?;
        let triggers: &[String] = match &spec.trigger {
            Trigger::On(ports) => ports,
            Trigger::Rate { .. } => &[],
        };
        let mut inputs: HashMap<String, InputWiring> = HashMap::new();
        for link in topology.links.iter().filter(|l| l.to_actor == spec.name) {
            inputs.insert(
                link.to_port.clone(),
                InputWiring {
                    source: Some(TopicKey::new(
                        &topology.name,
                        &link.from_actor,
                        &link.from_port,
                    )),
                    triggers: triggers.contains(&link.to_port),
                },
            );
        }
        let deferral =
            (defer_async && spec.class == ExecClass::Async).then(|| Arc::new(Deferral::default()));
        let live = Arc::new(ActorLive::default());
        let wake = wake_for(index, spec);
        let mut ports = Ports::new(
            &topology.name,
            &spec.name,
            kind.ports,
            inputs,
            transport.clone(),
            clock.clone(),
            wake,
            deferral.clone(),
        )
        .counting_into(Arc::clone(&live));
        let built = match replay.and_then(|r| r.build(spec, kind, &mut ports)) {
            Some(stand_in) => stand_in,
            None => kind.build(&spec.params, &mut ports),
        };
        let actor = built.map_err(|source| RunError::Build {
            actor: spec.name.clone(),
            source,
        })?;
        let period = match spec.trigger {
            Trigger::Rate { period, .. } => Some(period),
            Trigger::On(_) => None,
        };
        instances.push(Instance {
            ctx: Context::new(
                &spec.name,
                topology.seed,
                clock.clone(),
                period,
                Arc::clone(control),
            )
            .counting_into(Arc::clone(&live)),
            actor,
            deferral,
            live,
            panicked: false,
            errors: 0,
            episode: control.episode(),
            spec: spec.clone(),
        });
    }
    // A deterministic run across hosts: every publisher must reach its subscribers on the
    // other hosts before a start hook publishes anything.
    if let Some(z) = transport.zenoh().filter(|z| z.is_polled())
        && let Err(missing) = z.wait_routed(lockstep::ROUTE_TIMEOUT)
    {
        let names: Vec<String> = missing.iter().map(ToString::to_string).collect();
        return Err(RunError::Transport(format!(
            "no subscriber on the other hosts appeared for {} within {} s",
            names.join(", "),
            lockstep::ROUTE_TIMEOUT.as_secs()
        )));
    }
    for inst in &mut instances {
        inst.actor
            .start(&mut inst.ctx)
            .map_err(|source| RunError::Start {
                actor: inst.spec.name.clone(),
                source,
            })?;
    }
    Ok(instances)
}
