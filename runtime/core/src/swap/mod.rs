//! Live model hot swap: new weights between two ticks, without missing one.
//!
//! A policy actor holds a [`HotSwap`] of its models (one *slot* per named model). The protocol:
//!
//! 1. **Offer.** Weights arrive as a safetensors file (on the actor's weights input, or pushed
//!    with `runtime swap`). Its metadata names the model, the architecture and a version and
//!    carries a digest and, where security is on, a signature ([`offer`]).
//! 2. **Load, off the realtime thread.** A loader checks the offer (format, digest, signature,
//!    model, architecture, newer version), then the actor's own builder checks the tensors
//!    (shapes, dtypes, finite values) and builds the ready-to-run model with all its buffers.
//!    On the wall clock the loader is a thread of its own; in deterministic runs it runs on the
//!    simulation thread at the tick boundary, so a swap lands at the same tick on every run.
//! 3. **Gate (optional).** With `shadow_ticks: K` the candidate first runs beside the live model
//!    for K ticks on the same inputs; it is refused if any of its actions is not finite or
//!    differs from the live one by more than `max_difference`.
//! 4. **Swap.** At a tick boundary the realtime thread takes the accepted model with one atomic
//!    operation ([`handoff`]); the previous one is kept for rollback, the one before it goes back
//!    to the loader thread to be freed.
//! 5. **Watch.** An action that is not finite or outside `action_limit` rolls back to the
//!    previous model at once (the tick is recomputed with it). `runtime rollback` asks for the
//!    same.
//!
//! Every swap, rollback and refusal is published as a [`SwapEvent`] (version, tick, latency)
//! when the actor has an events output, counted in `runtime status`, and refusals are logged with
//! their reason. Nothing on the tick path allocates, locks or does I/O.

mod control;
pub mod handoff;
pub mod keys;
mod loader;
pub mod offer;
#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

use serde::Deserialize;

use crate::actor::{ActorError, Context};
use crate::message::Header;
use crate::port::{BuildError, Output, Ports};
pub use control::{ControlSender, key as control_key};
use handoff::{Handoff, Note, Staged};
pub use keys::{SigningKey, TrustedKey};
use loader::Loader;
pub use offer::{Offer, Refusal, seal};

crate::message! {
    /// One step of the hot-swap protocol of a policy actor.
    pub struct SwapEvent = "rt.SwapEvent" {
        pub header: Header,
        /// What happened: see the `SwapEvent::*` constants.
        pub kind: u64,
        /// Which model slot (0-based, in the actor's order).
        pub slot: u64,
        /// The version now in use (refused: the version offered).
        pub version: u64,
        /// The version in use before (0: none).
        pub previous: u64,
        /// The tick (of this actor, 0-based) from which the new state acts.
        pub tick: u64,
        /// From the loader's acceptance to the swap, wall-clock nanoseconds (0 in
        /// deterministic runs, where both happen at one tick boundary).
        pub latency_ns: u64,
        /// Tick boundaries begun from the loader's acceptance to the swap, the swapping one
        /// included: 1 = swapped at the first boundary after acceptance (0 in deterministic
        /// runs, where both happen at one boundary).
        pub boundaries: u64,
        /// Why, for refusals: [`Refusal::code`].
        pub reason: u64,
        /// Largest action difference seen in shadow mode.
        pub difference: f64,
    }
}

impl SwapEvent {
    /// A new model acts from `tick` on.
    pub const APPLIED: u64 = 1;
    /// A candidate runs in shadow mode from `tick` on.
    pub const SHADOW: u64 = 2;
    /// Rolled back on request (`runtime rollback`).
    pub const ROLLED_BACK: u64 = 3;
    /// Rolled back because the model's action was not finite or out of bounds.
    pub const AUTO_ROLLED_BACK: u64 = 4;
    /// An offer was refused (`reason` says why).
    pub const REFUSED: u64 = 5;
    /// A rollback was asked for with no previous model to return to.
    pub const NO_PREVIOUS: u64 = 6;

    /// The kind's name.
    pub fn kind_name(kind: u64) -> &'static str {
        match kind {
            Self::APPLIED => "applied",
            Self::SHADOW => "shadow",
            Self::ROLLED_BACK => "rolled back",
            Self::AUTO_ROLLED_BACK => "rolled back (bad action)",
            Self::REFUSED => "refused",
            Self::NO_PREVIOUS => "no previous model",
            _ => "?",
        }
    }
}

/// How an actor's hot swap is gated and watched (the `swap:` part of a policy's parameters).
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SwapConfig {
    /// Accept only offers signed by this Ed25519 public key (PEM, `runtime keygen` writes one).
    #[serde(default)]
    pub trusted_key: Option<PathBuf>,
    /// Run a candidate beside the live model for this many ticks before it takes over (0: swap
    /// at once).
    #[serde(default)]
    pub shadow_ticks: u32,
    /// In shadow mode, the largest allowed difference between the candidate's and the live
    /// model's action (any component, physical units). Default: no limit, only finite.
    #[serde(default)]
    pub max_difference: Option<f64>,
    /// Largest magnitude of any action component; a model that exceeds it (or outputs a
    /// non-finite value) is rolled back at once. Default: only finite.
    #[serde(default)]
    pub action_limit: Option<f64>,
}

impl SwapConfig {
    /// Checks the numbers and reads the trusted key.
    pub fn trust(&self) -> Result<Option<TrustedKey>, String> {
        for (name, v) in [
            ("max_difference", self.max_difference),
            ("action_limit", self.action_limit),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(format!("`swap.{name}` must be a number > 0, found {v}"));
            }
        }
        self.trusted_key
            .as_deref()
            .map(TrustedKey::read)
            .transpose()
            .map_err(|e| format!("`swap.trusted_key`: {e}"))
    }
}

/// A model slot: a name offers address and the architecture they must have.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSlot {
    /// The model's name (the offer's `model`).
    pub name: String,
    /// Its architecture (the offer's `architecture`, compared exactly).
    pub architecture: String,
}

/// Builds a ready-to-run model from checked offer bytes (slot index, file bytes); the error
/// says what is wrong with the tensors.
pub type BuildModel<M> = Box<dyn FnMut(usize, &[u8]) -> Result<M, String> + Send>;

/// Refusal codes of the shadow gate (see [`Refusal::code`]).
const SHADOW_ACTION: u64 = 10;
const SHADOW_DIVERGED: u64 = 11;

/// What [`HotSwap::act`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Acted {
    /// The slot has no model yet; `out` is untouched.
    NoModel,
    /// The live model's action is in `out`.
    Fresh,
    /// The live model's action was bad; the previous model's action is in `out` and that model
    /// is live again.
    RolledBack,
    /// No model of the slot gave a valid action; `out` must not be sent.
    Invalid,
}

/// The realtime side of one slot.
struct Active<M> {
    current: Option<Box<Staged<M>>>,
    previous: Option<Box<Staged<M>>>,
    candidate: Option<Shadow<M>>,
}

struct Shadow<M> {
    staged: Box<Staged<M>>,
    ticks: u32,
    difference: f64,
}

enum Mode<M: Send + 'static> {
    /// Built, not started: the loader waits here.
    Idle(Box<Loader<M>>),
    /// Deterministic: the loader runs at each tick boundary on this thread.
    Inline(Box<Loader<M>>),
    /// Wall clock: the loader runs on its own thread.
    Thread(JoinHandle<Box<Loader<M>>>),
    /// Stopped.
    Done,
}

/// The hot-swappable models of one actor; see the module docs.
pub struct HotSwap<M: Send + 'static> {
    slots: Vec<Active<M>>,
    shared: Arc<Handoff<M>>,
    mode: Mode<M>,
    shadow_ticks: u32,
    max_difference: f64,
    action_limit: f64,
    scratch: Vec<f64>,
    events: Option<Output<SwapEvent>>,
    refused: u64,
    /// Events published so far, and the count at the last [`take_change`](Self::take_change).
    changes: u64,
    shown: Option<u64>,
}

impl<M: Send + 'static> HotSwap<M> {
    /// Hot swap for `slots`, taking offers on the blob input `offers` of `ports` and publishing
    /// events on the output `events` (if given and declared). `max_outputs` bounds the action
    /// length [`act`](Self::act) is called with (the shadow buffer's size).
    pub fn new(
        ports: &mut Ports,
        offers: &str,
        events: Option<&str>,
        slots: Vec<ModelSlot>,
        config: &SwapConfig,
        max_outputs: usize,
        build: BuildModel<M>,
    ) -> Result<Self, BuildError> {
        let trust = config.trust().map_err(BuildError::Invalid)?;
        let shared = Arc::new(Handoff::new(slots.len()));
        let input = ports.blob_input(offers)?;
        let events = events.map(|e| ports.output(e)).transpose()?;
        let loader = Loader::new(
            input,
            slots.clone(),
            trust,
            build,
            Arc::clone(&shared),
            ports.topology_name().to_owned(),
            ports.actor_name().to_owned(),
            config.max_difference.unwrap_or(f64::INFINITY),
        );
        Ok(Self {
            slots: slots
                .iter()
                .map(|_| Active {
                    current: None,
                    previous: None,
                    candidate: None,
                })
                .collect(),
            shared,
            mode: Mode::Idle(Box::new(loader)),
            shadow_ticks: config.shadow_ticks,
            max_difference: config.max_difference.unwrap_or(f64::INFINITY),
            action_limit: config.action_limit.unwrap_or(f64::INFINITY),
            scratch: vec![0.0; max_outputs],
            events,
            refused: 0,
            changes: 0,
            shown: None,
        })
    }

    /// Starts the loader: on its own thread on the wall clock, inline in deterministic runs.
    /// Call from the actor's `start` hook.
    pub fn start(&mut self, ctx: &Context) -> Result<(), ActorError> {
        let Mode::Idle(mut loader) = std::mem::replace(&mut self.mode, Mode::Done) else {
            return Ok(());
        };
        loader.attach(ctx);
        if ctx.clock().is_sim() {
            self.mode = Mode::Inline(loader);
            return Ok(());
        }
        loader.listen_for_control(ctx);
        let handle = std::thread::Builder::new()
            .name(format!("loader-{}", ctx.name()))
            .spawn(move || {
                loader.run();
                loader
            })
            .map_err(|e| ActorError::failed(format!("starting the weights loader: {e}")))?;
        self.mode = Mode::Thread(handle);
        Ok(())
    }

    /// Stops the loader thread. Call from the actor's `stop` hook.
    pub fn stop(&mut self) {
        self.shared
            .stop
            .store(true, std::sync::atomic::Ordering::Release);
        if let Mode::Thread(handle) = std::mem::replace(&mut self.mode, Mode::Done) {
            match handle.join() {
                Ok(mut loader) => loader.finish(),
                Err(_) => tracing::error!("the weights loader thread panicked"),
            }
        }
        self.shared.free_retired();
    }

    /// The version `slot` runs (0: none).
    pub fn version(&self, slot: usize) -> u64 {
        self.slots
            .get(slot)
            .and_then(|s| s.current.as_ref())
            .map_or(0, |m| m.version)
    }

    /// The live model of `slot`, if any.
    pub fn model(&mut self, slot: usize) -> Option<&mut M> {
        self.slots
            .get_mut(slot)?
            .current
            .as_mut()
            .map(|s| &mut s.model)
    }

    /// Whether `slot` has a candidate in shadow mode.
    pub fn in_shadow(&self, slot: usize) -> bool {
        self.slots.get(slot).is_some_and(|s| s.candidate.is_some())
    }

    /// The tick boundary: takes in what the loader accepted and what was asked (rollbacks), and
    /// publishes the events. Call at the start of every tick, before [`act`](Self::act).
    pub fn boundary(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let boundary = self.shared.boundaries.fetch_add(1, Ordering::AcqRel) + 1;
        if let Mode::Inline(loader) = &mut self.mode {
            loader.poll();
        }
        while let Some(n) = self.shared.to_rt.pop() {
            self.publish_at(n, ctx.ticks())?;
        }
        let inline = matches!(self.mode, Mode::Inline(_));
        for slot in 0..self.slots.len() {
            if self.shared.rollback_requested(slot) {
                let kind = match self.roll_back(slot) {
                    true => SwapEvent::ROLLED_BACK,
                    false => SwapEvent::NO_PREVIOUS,
                };
                self.emit(ctx, slot, kind, 0, 0.0, 0)?;
            }
            let Some(staged) = self.shared.take(slot) else {
                continue;
            };
            let latency_ns = if inline {
                0
            } else {
                staged.accepted.elapsed().as_nanos() as u64
            };
            let boundaries = boundary.saturating_sub(staged.boundary);
            let active = &mut self.slots[slot];
            if self.shadow_ticks > 0 && active.current.is_some() {
                let version = staged.version;
                if let Some(old) = active.candidate.replace(Shadow {
                    staged,
                    ticks: 0,
                    difference: 0.0,
                }) {
                    self.shared.retire(old.staged);
                }
                let note = Note {
                    boundaries,
                    ..self.note(slot, SwapEvent::SHADOW, version, 0, 0.0, latency_ns)
                };
                self.send(ctx, note)?;
            } else {
                self.apply(slot, staged);
                let note = Note {
                    previous: self.previous_version(slot),
                    boundaries,
                    ..self.note(
                        slot,
                        SwapEvent::APPLIED,
                        self.version(slot),
                        0,
                        0.0,
                        latency_ns,
                    )
                };
                self.send(ctx, note)?;
            }
        }
        Ok(())
    }

    /// Runs the live model of `slot` through `f` into `out`, checks the action, rolls back on
    /// a bad one, and runs a shadow candidate beside it. `out.len()` must not exceed the
    /// `max_outputs` given to [`new`](Self::new).
    pub fn act(
        &mut self,
        ctx: &mut Context,
        slot: usize,
        out: &mut [f64],
        mut f: impl FnMut(&mut M, &mut [f64]),
    ) -> Result<Acted, ActorError> {
        let limit = self.action_limit;
        let ok = |a: &[f64]| a.iter().all(|v| v.is_finite() && v.abs() <= limit);
        let Some(active) = self.slots.get_mut(slot) else {
            return Err(ActorError::failed(format!("no model slot {slot}")));
        };
        let Some(current) = active.current.as_mut() else {
            return Ok(Acted::NoModel);
        };
        f(&mut current.model, out);
        let mut acted = Acted::Fresh;
        if !ok(out) {
            let bad = current.version;
            if !self.roll_back(slot) {
                return Ok(Acted::Invalid);
            }
            self.emit(ctx, slot, SwapEvent::AUTO_ROLLED_BACK, bad, 0.0, 0)?;
            let Some(current) = self.slots[slot].current.as_mut() else {
                return Ok(Acted::Invalid);
            };
            f(&mut current.model, out);
            if !ok(out) {
                return Ok(Acted::Invalid);
            }
            acted = Acted::RolledBack;
        }
        let Some(shadow) = self.slots[slot].candidate.as_mut() else {
            return Ok(acted);
        };
        let Some(scratch) = self.scratch.get_mut(..out.len()) else {
            return Err(ActorError::failed(format!(
                "an action of {} values; the hot swap was built for {}",
                out.len(),
                self.scratch.len()
            )));
        };
        f(&mut shadow.staged.model, scratch);
        let verdict = if !ok(scratch) {
            Some(SHADOW_ACTION)
        } else {
            let d = scratch
                .iter()
                .zip(out.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            shadow.difference = shadow.difference.max(d);
            shadow.ticks += 1;
            (shadow.difference > self.max_difference).then_some(SHADOW_DIVERGED)
        };
        match verdict {
            Some(reason) => {
                let Some(shadow) = self.slots[slot].candidate.take() else {
                    return Ok(acted);
                };
                let note = Note {
                    reason,
                    ..self.note(
                        slot,
                        SwapEvent::REFUSED,
                        shadow.staged.version,
                        0,
                        shadow.difference,
                        0,
                    )
                };
                self.shared.retire(shadow.staged);
                self.send(ctx, note)?;
            }
            None if shadow.ticks >= self.shadow_ticks => {
                let difference = shadow.difference;
                let Some(shadow) = self.slots[slot].candidate.take() else {
                    return Ok(acted);
                };
                self.apply(slot, shadow.staged);
                // It acts from the next tick on.
                let note = self.note(
                    slot,
                    SwapEvent::APPLIED,
                    self.version(slot),
                    0,
                    difference,
                    0,
                );
                let note = Note {
                    previous: self.previous_version(slot),
                    ..note
                };
                self.send_at(ctx, note, ctx.ticks() + 1)?;
            }
            None => {}
        }
        Ok(acted)
    }

    fn previous_version(&self, slot: usize) -> u64 {
        self.slots[slot].previous.as_ref().map_or(0, |m| m.version)
    }

    /// Makes `staged` live in `slot`; the current model becomes the previous one.
    fn apply(&mut self, slot: usize, staged: Box<Staged<M>>) {
        let active = &mut self.slots[slot];
        if let Some(old) = active.previous.take() {
            self.shared.retire(old);
        }
        active.previous = active.current.replace(staged);
    }

    /// Returns `slot` to its previous model; false if it has none.
    fn roll_back(&mut self, slot: usize) -> bool {
        let active = &mut self.slots[slot];
        let Some(previous) = active.previous.take() else {
            return false;
        };
        if let Some(bad) = active.current.replace(previous) {
            self.shared.retire(bad);
        }
        true
    }

    fn note(
        &self,
        slot: usize,
        kind: u64,
        version: u64,
        previous: u64,
        difference: f64,
        latency_ns: u64,
    ) -> Note {
        Note {
            kind,
            slot,
            version,
            previous,
            reason: 0,
            difference,
            latency_ns,
            boundaries: 0,
        }
    }

    /// An event about the slot's state now (version in use, previous from `previous` or the
    /// slot's previous model).
    fn emit(
        &mut self,
        ctx: &mut Context,
        slot: usize,
        kind: u64,
        previous: u64,
        difference: f64,
        latency_ns: u64,
    ) -> Result<(), ActorError> {
        let previous = if previous == 0 {
            self.previous_version(slot)
        } else {
            previous
        };
        let note = self.note(
            slot,
            kind,
            self.version(slot),
            previous,
            difference,
            latency_ns,
        );
        self.send(ctx, note)
    }

    fn send(&mut self, ctx: &mut Context, note: Note) -> Result<(), ActorError> {
        self.send_at(ctx, note, ctx.ticks())
    }

    /// Counts, tells the loader (which logs and shows it) and publishes `note`.
    fn send_at(&mut self, ctx: &mut Context, note: Note, tick: u64) -> Result<(), ActorError> {
        if matches!(note.kind, SwapEvent::APPLIED) {
            ctx.swapped();
        }
        self.shared.note(&self.shared.from_rt, note);
        if let Mode::Inline(loader) = &mut self.mode {
            loader.drain_notes();
        }
        self.publish_at(note, tick)
    }

    /// Publishes `n` as an event acting from `tick`.
    fn publish_at(&mut self, n: Note, tick: u64) -> Result<(), ActorError> {
        self.changes += 1;
        if n.kind == SwapEvent::REFUSED {
            self.refused += 1;
        }
        let Some(out) = &mut self.events else {
            return Ok(());
        };
        out.publish(SwapEvent {
            header: Header::default(),
            kind: n.kind,
            slot: n.slot as u64,
            version: n.version,
            previous: n.previous,
            tick,
            latency_ns: n.latency_ns,
            boundaries: n.boundaries,
            reason: n.reason,
            difference: n.difference,
        })?;
        Ok(())
    }

    /// Offers refused so far (by the loader or the shadow gate).
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The versions the first `N` slots run (0: none), for a status message.
    pub fn versions<const N: usize>(&self) -> [u64; N] {
        std::array::from_fn(|k| self.version(k))
    }

    /// Whether anything happened (a swap, rollback or refusal) since the last call: when a
    /// status message is due. True on the first call.
    pub fn take_change(&mut self) -> bool {
        let changed = self.shown != Some(self.changes);
        self.shown = Some(self.changes);
        changed
    }
}

impl<M: Send + 'static> Drop for HotSwap<M> {
    fn drop(&mut self) {
        self.stop();
    }
}

/// What a trainer signs its offers with: a trainer's `signing_key` parameter, read once.
#[derive(Debug, Default)]
pub struct Signer(Option<SigningKey>);

impl Signer {
    /// Reads the key at `path`, if one is given.
    pub fn new(path: Option<&std::path::Path>) -> Result<Self, BuildError> {
        path.map(SigningKey::read)
            .transpose()
            .map(Self)
            .map_err(|e| BuildError::Invalid(format!("`signing_key`: {e}")))
    }

    /// `bytes` (a sealed safetensors file), signed if there is a key.
    pub fn sign(&self, bytes: Vec<u8>) -> Result<Vec<u8>, ActorError> {
        match &self.0 {
            None => Ok(bytes),
            Some(key) => seal(&bytes, None, Some(key))
                .map_err(|e| ActorError::failed(format!("signing the weights: {e}"))),
        }
    }
}
