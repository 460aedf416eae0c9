//! The loader: checks offers and builds models, off the realtime thread.
//!
//! It reads the actor's weights input and, on the wall clock, the actor's control service
//! (`runtime swap`, `runtime rollback`). It logs, counts and shows in `runtime status` what the
//! realtime thread did (its notes), and frees the models the realtime thread retired.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::control::{Control, ControlListener};
use super::handoff::{Handoff, Note, Staged};
use super::keys::TrustedKey;
use super::offer::{self, Refusal};
use super::{BuildModel, ModelSlot, SHADOW_ACTION, SHADOW_DIVERGED, SwapEvent};
use crate::actor::Context;
use crate::message::Blob;
use crate::port::Input;
use crate::status::live::ActorLive;

/// How long the loader thread sleeps when there is nothing to do.
const IDLE: Duration = Duration::from_millis(1);

pub(crate) struct Loader<M> {
    offers: Input<Blob>,
    slots: Vec<ModelSlot>,
    trust: Option<TrustedKey>,
    build: BuildModel<M>,
    shared: Arc<Handoff<M>>,
    /// The newest version accepted per slot (offers must be newer).
    accepted: Vec<u64>,
    topology: String,
    actor: String,
    live: Option<Arc<ActorLive>>,
    control: Option<ControlListener>,
    max_difference: f64,
}

impl<M: Send + 'static> Loader<M> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        offers: Input<Blob>,
        slots: Vec<ModelSlot>,
        trust: Option<TrustedKey>,
        build: BuildModel<M>,
        shared: Arc<Handoff<M>>,
        topology: String,
        actor: String,
        max_difference: f64,
    ) -> Self {
        Self {
            accepted: vec![0; slots.len()],
            offers,
            slots,
            trust,
            build,
            shared,
            topology,
            actor,
            live: None,
            control: None,
            max_difference,
        }
    }

    /// Takes the actor's status counters from its context.
    pub fn attach(&mut self, ctx: &Context) {
        self.live = ctx.live().cloned();
    }

    /// Opens the control service, where the run allows remote control (`runtime up`).
    pub fn listen_for_control(&mut self, ctx: &Context) {
        if !ctx.run_control().remote_enabled() {
            return;
        }
        match ControlListener::open(&self.topology, &self.actor) {
            Ok(l) => self.control = Some(l),
            Err(e) => tracing::warn!(
                actor = %self.actor,
                "`runtime swap` and `runtime rollback` cannot reach this actor: {e}"
            ),
        }
    }

    /// Until asked to stop: offers, control requests, notes, freeing.
    pub fn run(&mut self) {
        while !self.shared.stop.load(std::sync::atomic::Ordering::Acquire) {
            if !self.poll() {
                std::thread::sleep(IDLE);
            }
        }
        self.finish();
    }

    /// The last notes and frees, after the realtime thread stopped.
    pub fn finish(&mut self) {
        self.drain_notes();
        self.shared.free_retired();
    }

    /// One round of work; false if there was none.
    pub fn poll(&mut self) -> bool {
        let mut worked = false;
        while let Some(blob) = self.offers.recv() {
            worked = true;
            if &*blob.format != "safetensors" {
                self.refuse(
                    None,
                    0,
                    Refusal::Malformed(format!("format `{}`", blob.format)),
                );
                continue;
            }
            self.consider(&blob.data);
        }
        while let Some(request) = self.control.as_mut().and_then(ControlListener::try_recv) {
            worked = true;
            match request {
                Control::Offer(bytes) => self.consider(&bytes),
                Control::Rollback(model) => self.rollback(&model),
            }
        }
        worked |= self.shared.free_retired() > 0;
        worked |= self.drain_notes();
        worked
    }

    fn rollback(&mut self, model: &str) {
        let mut any = false;
        for (i, s) in self.slots.iter().enumerate() {
            if model.is_empty() || s.name == model {
                self.shared.request_rollback(i);
                any = true;
            }
        }
        if any {
            tracing::info!(actor = %self.actor, model, "rollback requested");
        } else {
            tracing::warn!(actor = %self.actor, "rollback of unknown model `{model}` ignored");
        }
    }

    /// Checks an offer and stages it, or refuses it.
    fn consider(&mut self, bytes: &[u8]) {
        let started = Instant::now();
        match self.check(bytes) {
            Ok((slot, staged)) => {
                let version = staged.version;
                self.accepted[slot] = version;
                tracing::info!(
                    actor = %self.actor,
                    model = %self.slots[slot].name,
                    version,
                    "weights accepted after {:.1} ms of checks",
                    started.elapsed().as_secs_f64() * 1e3
                );
                if let Some(old) = self.shared.stage(slot, staged) {
                    tracing::info!(
                        actor = %self.actor,
                        "version {} was superseded before it was swapped in",
                        old.version
                    );
                }
            }
            Err((slot, version, why)) => self.refuse(slot, version, why),
        }
    }

    #[allow(clippy::type_complexity)]
    fn check(
        &mut self,
        bytes: &[u8],
    ) -> Result<(usize, Box<Staged<M>>), (Option<usize>, u64, Refusal)> {
        let offer = offer::inspect(bytes, self.trust.as_ref()).map_err(|r| (None, 0, r))?;
        let v = offer.version;
        let slot = self
            .slots
            .iter()
            .position(|s| s.name == offer.model)
            .ok_or_else(|| (None, v, Refusal::UnknownModel(offer.model.clone())))?;
        let expected = &self.slots[slot].architecture;
        if &offer.architecture != expected {
            return Err((
                Some(slot),
                v,
                Refusal::Architecture {
                    found: offer.architecture,
                    expected: expected.clone(),
                },
            ));
        }
        if v <= self.accepted[slot] {
            return Err((
                Some(slot),
                v,
                Refusal::NotNewer {
                    offered: v,
                    current: self.accepted[slot],
                },
            ));
        }
        let model = (self.build)(slot, bytes).map_err(|e| (Some(slot), v, Refusal::Weights(e)))?;
        Ok((
            slot,
            Box::new(Staged {
                model,
                version: v,
                accepted: Instant::now(),
                boundary: 0,
            }),
        ))
    }

    fn refuse(&mut self, slot: Option<usize>, version: u64, why: Refusal) {
        tracing::warn!(actor = %self.actor, "weight offer refused: {why}");
        if let Some(live) = &self.live {
            live.refused(&format_args!("weight offer refused: {why}"));
        }
        let note = Note {
            kind: SwapEvent::REFUSED,
            slot: slot.unwrap_or(usize::MAX),
            version,
            previous: 0,
            reason: why.code(),
            difference: 0.0,
            latency_ns: 0,
            boundaries: 0,
        };
        self.shared.note(&self.shared.to_rt, note);
    }

    /// Logs and shows what the realtime thread did; true if there was anything.
    pub fn drain_notes(&mut self) -> bool {
        let mut any = false;
        while let Some(n) = self.shared.from_rt.pop() {
            any = true;
            let model = self.slots.get(n.slot).map_or("?", |s| s.name.as_str());
            let actor = &self.actor;
            match n.kind {
                SwapEvent::APPLIED => tracing::info!(
                    actor = %actor,
                    model,
                    "version {} swapped in (was {}), {:.1} µs after acceptance",
                    n.version,
                    n.previous,
                    n.latency_ns as f64 / 1e3
                ),
                SwapEvent::SHADOW => tracing::info!(
                    actor = %actor,
                    model,
                    "version {} runs in shadow mode beside the live model",
                    n.version
                ),
                SwapEvent::ROLLED_BACK => tracing::info!(
                    actor = %actor,
                    model,
                    "rolled back to version {}",
                    n.version
                ),
                SwapEvent::AUTO_ROLLED_BACK => tracing::warn!(
                    actor = %actor,
                    model,
                    "version {} gave a non-finite or out-of-bounds action: rolled back to {}",
                    n.previous,
                    n.version
                ),
                SwapEvent::NO_PREVIOUS => tracing::warn!(
                    actor = %actor,
                    model,
                    "rollback asked for, but there is no previous version"
                ),
                SwapEvent::REFUSED => {
                    let why = match n.reason {
                        SHADOW_ACTION => {
                            Refusal::ShadowAction("not finite or out of bounds").to_string()
                        }
                        SHADOW_DIVERGED => Refusal::ShadowDiverged {
                            difference: n.difference,
                            limit: self.max_difference,
                        }
                        .to_string(),
                        _ => "refused".to_owned(),
                    };
                    tracing::warn!(actor = %actor, model, "version {} refused: {why}", n.version);
                    if let Some(live) = &self.live {
                        live.refused(&format_args!("version {} refused: {why}", n.version));
                    }
                }
                _ => {}
            }
            if let (Some(live), Some(slot)) = (&self.live, self.slots.get(n.slot)) {
                // The version in use after this step.
                let running = match n.kind {
                    SwapEvent::REFUSED | SwapEvent::SHADOW => None,
                    _ => Some(n.version),
                };
                if let Some(v) = running {
                    live.set_model_version(&slot.name, v);
                }
            }
        }
        any
    }
}
