//! The actor API: the one trait an actor kind implements, and the context it runs in.
//!
//! An actor is built once from its typed parameters and its ports, then ticked. Everything it
//! may need from the outside world at tick time comes through [`Context`]: the time, a seeded
//! random generator, and requests to the run (stop, reset the episode). Hooks other than
//! [`Actor::tick`] have defaults, so a simple actor is a struct, `build` and `tick`.

use std::borrow::Cow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;

use crate::clock::{Clock, Time};
use crate::metrics::Metrics;
use crate::port::{BuildError, PortSpec, Ports};
use crate::status::live::ActorLive;
use crate::transport::TransportError;

/// An actor kind's parameters: deserialized from the topology with unknown fields rejected
/// (`#[serde(deny_unknown_fields)]`), described by a JSON Schema for `runtime kinds`.
pub trait Params: DeserializeOwned + schemars::JsonSchema + Send + 'static {
    /// Checks values that types alone cannot (finite, positive, consistent). The default accepts.
    fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

/// A parameter value that is well-typed but unacceptable.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("parameter `{field}`: {message}")]
pub struct ParamError {
    /// Dotted path of the field, e.g. `gains.kp`.
    pub field: String,
    /// What is wrong and what was expected.
    pub message: String,
}

impl ParamError {
    /// An error about `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }

    /// `Ok` if `value` is finite and > 0, else an error naming `field`.
    pub fn positive(field: &str, value: f64) -> Result<(), ParamError> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(Self::new(
                field,
                format!("expected a finite number > 0, found {value}"),
            ))
        }
    }

    /// `Ok` if `value` is finite and ≥ 0, else an error naming `field`.
    pub fn non_negative(field: &str, value: f64) -> Result<(), ParamError> {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(Self::new(
                field,
                format!("expected a finite number >= 0, found {value}"),
            ))
        }
    }
}

/// Why a tick or hook failed. The executor logs and counts it; the run goes on.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// Publishing failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The actor refused an input or could not do its work.
    #[error("{0}")]
    Failed(Cow<'static, str>),
    /// A lower-level error.
    #[error(transparent)]
    Source(Box<dyn std::error::Error + Send + Sync>),
}

impl ActorError {
    /// An error with a message.
    pub fn failed(message: impl Into<Cow<'static, str>>) -> Self {
        Self::Failed(message.into())
    }
}

/// An actor kind. See the module docs.
pub trait Actor: Send + Sized + 'static {
    /// Typed parameters from the topology's `params:`.
    type Params: Params;
    /// The ports this kind has, checked against the topology's wiring before anything starts.
    const PORTS: &'static [PortSpec];

    /// Builds the actor from validated parameters, taking its ports by name.
    fn build(params: Self::Params, ports: &mut Ports) -> Result<Self, BuildError>;

    /// One step: read inputs, compute, write outputs.
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError>;

    /// Called once before the first tick.
    fn start(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        Ok(())
    }

    /// Called once after the last tick (also on Ctrl-C).
    fn stop(&mut self, _ctx: &mut Context) {}

    /// Called between episodes: return to the initial state.
    fn reset(&mut self, _ctx: &mut Context) {}

    /// For `async` actors in deterministic mode: how long the last tick would take on the
    /// target machine. `None` uses the topology's `compute_time_ms`.
    fn compute_time(&self) -> Option<Duration> {
        None
    }
}

/// The object-safe face of [`Actor`] the executors drive.
pub trait DynActor: Send {
    /// See [`Actor::tick`].
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError>;
    /// See [`Actor::start`].
    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError>;
    /// See [`Actor::stop`].
    fn stop(&mut self, ctx: &mut Context);
    /// See [`Actor::reset`].
    fn reset(&mut self, ctx: &mut Context);
    /// See [`Actor::compute_time`].
    fn compute_time(&self) -> Option<Duration>;
}

impl<A: Actor> DynActor for A {
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        Actor::tick(self, ctx)
    }
    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        Actor::start(self, ctx)
    }
    fn stop(&mut self, ctx: &mut Context) {
        Actor::stop(self, ctx)
    }
    fn reset(&mut self, ctx: &mut Context) {
        Actor::reset(self, ctx)
    }
    fn compute_time(&self) -> Option<Duration> {
        Actor::compute_time(self)
    }
}

/// Requests from actors to the whole run, shared by all actors of a process.
#[derive(Debug, Default)]
pub struct RunControl {
    stop: AtomicBool,
    episode: AtomicU64,
    metrics: Metrics,
    remote: AtomicBool,
}

impl RunControl {
    /// Asks the run to stop after the current ticks.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }
    /// Whether a stop was requested.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
    /// Starts a new episode: every actor's `reset` runs before its next tick.
    pub fn request_reset(&self) {
        self.episode.fetch_add(1, Ordering::AcqRel);
    }
    /// Moves to episode `episode` if this process is behind (another process of a lockstep run
    /// started it).
    pub fn catch_up_episode(&self, episode: u64) {
        self.episode.fetch_max(episode, Ordering::AcqRel);
    }
    /// The current episode number (0 until the first reset).
    pub fn episode(&self) -> u64 {
        self.episode.load(Ordering::Acquire)
    }
    /// The run's wall-clock measurements.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }
    /// Lets command lines on this host reach the actors (`runtime swap`, `runtime rollback`).
    pub fn enable_remote(&self) {
        self.remote.store(true, Ordering::Release);
    }
    /// Whether command lines may reach the actors.
    pub fn remote_enabled(&self) -> bool {
        self.remote.load(Ordering::Acquire)
    }
}

/// What an actor sees of the world while it runs.
pub struct Context {
    name: Arc<str>,
    clock: Clock,
    rng: ChaCha8Rng,
    ticks: u64,
    period: Option<Duration>,
    control: Arc<RunControl>,
    live: Option<Arc<ActorLive>>,
}

impl Context {
    /// The context of actor `name` in a run with `seed`. The random generator is derived from
    /// the seed and the name only, so it is the same on every run and every machine.
    pub fn new(
        name: &str,
        seed: u64,
        clock: Clock,
        period: Option<Duration>,
        control: Arc<RunControl>,
    ) -> Self {
        let mut hasher = blake3::Hasher::new();
        hasher.update(b"runtime actor rng v1\0");
        hasher.update(&seed.to_le_bytes());
        hasher.update(name.as_bytes());
        Self {
            name: name.into(),
            clock,
            rng: ChaCha8Rng::from_seed(*hasher.finalize().as_bytes()),
            ticks: 0,
            period,
            control,
            live: None,
        }
    }

    /// Counts this actor's swaps and refusals into `live` (the status of a run).
    pub(crate) fn counting_into(mut self, live: Arc<ActorLive>) -> Self {
        self.live = Some(live);
        self
    }

    /// The actor's status counters, in a run that keeps them.
    pub(crate) fn live(&self) -> Option<&Arc<ActorLive>> {
        self.live.as_ref()
    }

    /// Shows `text` as this actor's progress in `runtime status` (a line, replacing the last:
    /// `update 120/2930, rolling error 31.0 mm`). For actors off the realtime path (it takes
    /// a lock); a run without status ignores it.
    pub fn set_progress(&self, text: &str) {
        if let Some(live) = &self.live {
            live.set_progress(text);
        }
    }

    /// The run's shared control.
    pub(crate) fn run_control(&self) -> &Arc<RunControl> {
        &self.control
    }

    /// The actor's name in the topology.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The current time (simulated in deterministic mode).
    pub fn now(&self) -> Time {
        self.clock.now()
    }
    /// The clock (for ports that stamp messages).
    pub fn clock(&self) -> &Clock {
        &self.clock
    }
    /// The actor's own seeded random generator.
    pub fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }
    /// A standard normal sample from the actor's generator ([`gaussian`]).
    pub fn gaussian(&mut self) -> f64 {
        gaussian(&mut self.rng)
    }
    /// Ticks completed before this one.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
    /// The period of a rate-driven actor.
    pub fn period(&self) -> Option<Duration> {
        self.period
    }
    /// Asks the run to stop (a study that finished its episodes).
    pub fn request_stop(&self) {
        self.control.request_stop();
    }
    /// Ends the episode: every actor is reset before its next tick.
    pub fn request_reset(&self) {
        self.control.request_reset();
    }
    /// The current episode number.
    pub fn episode(&self) -> u64 {
        self.control.episode()
    }
    /// The run's wall-clock measurements, for reports only (see [`crate::metrics`]).
    pub fn metrics(&self) -> &Metrics {
        self.control.metrics()
    }
    /// Reports that the actor swapped in a new model or weights (shown by `runtime status`).
    pub fn swapped(&self) {
        if let Some(l) = &self.live {
            l.swapped();
        }
    }
    /// Reports that the actor refused an offer (weights, a model) and why; the reason becomes
    /// its last error in `runtime status`. The actor keeps what it had.
    pub fn refused(&self, reason: &dyn std::fmt::Display) {
        if let Some(l) = &self.live {
            l.refused(reason);
        }
    }
    pub(crate) fn count_tick(&mut self) {
        self.ticks += 1;
    }
}

/// A standard normal sample drawn from `rng` (Box–Muller, one draw of each pair).
pub fn gaussian(rng: &mut impl rand::Rng) -> f64 {
    use rand::RngExt;
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
