//! The policy actor: runs the active GRU model on the regressor of the last `l` errors.
//!
//! It holds every model of the study (CDL, MDL, MDL with other regressor lengths) and runs the
//! one the episode setup names. When the camera loses the blob it commands a stop rather than
//! act on an old error. Weights arrive as safetensors blobs; each offer is checked
//! (model name and architecture in the metadata, tensor names, shapes, dtypes, finite values)
//! before it replaces anything — a refused offer is counted and logged, and the model keeps its
//! previous weights. The versions in use are published on `status`.
//!
//! The forward pass is [`GruInference`]: no allocation in the tick. Weights arrive through the
//! runtime's hot swap ([`runtime_core::swap`]): checked and built off the realtime thread, swapped
//! in at a tick boundary with one atomic operation, rolled back when an action is not finite or
//! out of bounds; each step is published on `swaps`.

use std::time::Instant;

use runtime_core::exec::realtime::in_realtime_tick;
use runtime_core::message::{Command, CommandMode};
use runtime_core::swap::{Acted, HotSwap, ModelSlot, SwapConfig, SwapEvent};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::gru::{GruInference, ModelSpec, OutputKind, Weights};
use super::kinematics::MOTORS;
use super::msgs::{BlobObservation, EpisodeSetup, MAX_MODELS, ModelStatus, Phase};
use super::task::error_of;

/// Parameters of [`Policy`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PolicyParams {
    /// The models, in the order the episode setup's `controller` counts them (from 1).
    pub models: Vec<ModelSpec>,
    /// How weight offers are gated and watched (signature, shadow mode, action bounds).
    #[serde(default)]
    pub swap: SwapConfig,
}

impl Params for PolicyParams {
    fn validate(&self) -> Result<(), ParamError> {
        check_models(&self.models)?;
        self.swap
            .trust()
            .map(|_| ())
            .map_err(|e| ParamError::new("swap", e))
    }
}

/// Checks a model list (shared with the trainer and the study).
pub fn check_models(models: &[ModelSpec]) -> Result<(), ParamError> {
    if models.is_empty() || models.len() > MAX_MODELS {
        return Err(ParamError::new(
            "models",
            format!("expected 1..={MAX_MODELS} models"),
        ));
    }
    for (i, m) in models.iter().enumerate() {
        m.check()
            .map_err(|e| ParamError::new(format!("models.{i}"), e))?;
        if models[..i].iter().any(|o| o.name == m.name) {
            return Err(ParamError::new(
                format!("models.{i}.name"),
                format!("model `{}` is listed twice", m.name),
            ));
        }
    }
    Ok(())
}

/// What the policy keeps per model besides the network.
struct Slot {
    metric: String,
    spec: ModelSpec,
    regressor: Vec<[f64; 3]>,
}

/// The GRU policy; see the module docs.
pub struct Policy {
    slots: Vec<Slot>,
    models: HotSwap<GruInference>,
    observation: Input<BlobObservation>,
    setup: Input<EpisodeSetup>,
    command: Output<Command>,
    status: Output<ModelStatus>,
}

impl Policy {
    fn publish_status(&mut self) -> Result<(), ActorError> {
        if self.models.take_change() {
            self.status.publish(ModelStatus {
                versions: self.models.versions::<MAX_MODELS>(),
                refused: self.models.refused(),
                ..Default::default()
            })?;
        }
        Ok(())
    }
}

impl Actor for Policy {
    type Params = PolicyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<BlobObservation>("observation", "camera measurements").optional(),
        PortSpec::latest::<EpisodeSetup>(
            "setup",
            "which model drives (none: the policy only takes weights)",
        )
        .optional(),
        PortSpec::blob_input(
            "weights",
            runtime_core::transport::InputMode::Queue(16),
            "safetensors weight offers (none: only `runtime swap` gives weights)",
        )
        .optional(),
        PortSpec::output::<Command>("command", "η* (Cartesian) or u* (motor speeds)"),
        PortSpec::output::<ModelStatus>("status", "the version each model runs"),
        PortSpec::output::<SwapEvent>("swaps", "each swap, rollback and refusal"),
    ];

    fn build(p: PolicyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let specs = p.models.clone();
        let slots = specs
            .iter()
            .map(|m| ModelSlot {
                name: m.name.clone(),
                architecture: m.architecture(),
            })
            .collect();
        let models = HotSwap::new(
            ports,
            "weights",
            Some("swaps"),
            slots,
            &p.swap,
            MOTORS,
            Box::new(move |slot, bytes| {
                let spec = &specs[slot];
                let w = Weights::from_safetensors(bytes, spec).map_err(|e| e.to_string())?;
                Ok(GruInference::new(spec, w))
            }),
        )?;
        let slots = p
            .models
            .into_iter()
            .map(|spec| Slot {
                metric: format!("decision.{}", spec.name),
                regressor: Vec::with_capacity(spec.regressor),
                spec,
            })
            .collect();
        Ok(Self {
            slots,
            models,
            observation: ports.input("observation")?,
            setup: ports.input("setup")?,
            command: ports.output("command")?,
            status: ports.output("status")?,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.models.start(ctx)
    }

    fn stop(&mut self, _ctx: &mut Context) {
        self.models.stop();
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.models.boundary(ctx)?;
        self.publish_status()?;
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        let new_obs = self.observation.recv();
        if setup.controller == 0 || Phase::from_u64(setup.phase) != Some(Phase::Evaluate) {
            return Ok(());
        }
        let index = setup.controller as usize - 1;
        let Some(slot) = self.slots.get_mut(index) else {
            return Err(ActorError::failed(format!(
                "setup names model {} of {}",
                setup.controller,
                self.slots.len()
            )));
        };
        let Some(obs) = new_obs else { return Ok(()) };
        let dims = match slot.spec.output {
            OutputKind::Cartesian => 3,
            OutputKind::Motor => MOTORS,
        };
        let mode = match slot.spec.output {
            OutputKind::Cartesian => CommandMode::Cartesian,
            OutputKind::Motor => CommandMode::Velocity,
        };
        if !(obs.visible == 1 && obs.r.iter().all(|v| v.is_finite())) {
            // Blind: stop rather than act on an old error.
            self.command
                .publish(Command::new(mode, &[0.0; MOTORS][..dims]))?;
            return Ok(());
        }
        let e = error_of(&obs.r);
        let l = slot.spec.regressor;
        if slot.regressor.is_empty() {
            slot.regressor.resize(l, e);
        } else {
            slot.regressor.rotate_left(1);
            slot.regressor[l - 1] = e;
        }
        // Decision times go into the run's metrics, except on a realtime thread (it locks).
        let started = (!in_realtime_tick()).then(Instant::now);
        let mut out = [0.0; MOTORS];
        let regressor = &slot.regressor;
        let acted = self.models.act(ctx, index, &mut out[..dims], |engine, o| {
            let mut full = [0.0; MOTORS];
            engine.forward(regressor, &mut full);
            o.copy_from_slice(&full[..o.len()]);
        })?;
        if let Some(t) = started {
            ctx.metrics()
                .record(&slot.metric, t.elapsed().as_secs_f64());
        }
        match acted {
            Acted::NoModel => Ok(()),
            Acted::Invalid => Err(ActorError::failed(
                "the policy produced a non-finite or out-of-bounds action; not sent",
            )),
            Acted::Fresh | Acted::RolledBack => {
                self.command.publish(Command::new(mode, &out[..dims]))?;
                Ok(())
            }
        }
    }

    fn reset(&mut self, _ctx: &mut Context) {
        for s in &mut self.slots {
            s.regressor.clear();
        }
        self.observation.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h2arm::gru::{CandleGru, Normalisation};
    use rand::SeedableRng;
    use runtime_core::actor::RunControl;
    use runtime_core::message::Blob;
    use runtime_core::transport::inproc::InProcess;
    use runtime_core::transport::{InputMode, TopicKey, Transport};
    use runtime_core::{Clock, Context};
    use std::sync::Arc;

    #[test]
    fn bad_offers_are_refused_and_the_loaded_model_kept() {
        let spec = ModelSpec {
            name: "cdl".into(),
            layers: 1,
            hidden: 4,
            regressor: 3,
            output: OutputKind::Cartesian,
        };
        let (t, clock) = (InProcess::new(), Clock::sim());
        let key = |a: &str, p: &str| TopicKey::new("t", a, p);
        let inputs = [
            ("weights", key("trainer", "weights")),
            ("setup", key("study", "setup")),
            ("observation", key("camera", "observation")),
        ];
        let mut ports = Ports::for_test(
            "t",
            "policy",
            Policy::PORTS,
            &inputs,
            t.clone(),
            clock.clone(),
        );
        let mut policy = Policy::build(
            PolicyParams {
                models: vec![spec.clone()],
                swap: SwapConfig::default(),
            },
            &mut ports,
        )
        .expect("build");
        let mut offers = t.blob_publisher(&key("trainer", "weights")).expect("pub");
        let mut status = t
            .subscriber::<ModelStatus>(&key("policy", "status"), InputMode::Latest, None)
            .expect("sub");
        let mut ctx = Context::new("policy", 1, clock, None, Arc::new(RunControl::default()));
        policy.start(&mut ctx).expect("start");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let net = CandleGru::new(&spec, &mut rng, &Normalisation::identity(3)).expect("net");
        let good = |v| {
            net.weights(v)
                .expect("weights")
                .to_safetensors(&spec)
                .expect("bytes")
        };
        let mut offer = |bytes: Vec<u8>| {
            offers.send(&Blob::new("safetensors", bytes)).expect("send");
            policy.tick(&mut ctx).expect("tick");
            let s = status.try_recv().expect("status after every offer");
            (s.versions[0], s.refused)
        };
        assert_eq!(offer(good(1)), (1, 0));
        let v1 = good(1);
        assert_eq!(offer(v1[..v1.len() - 9].to_vec()), (1, 1), "truncated");
        assert_eq!(offer(good(1)), (1, 2), "not newer");
        let other = ModelSpec {
            hidden: 5,
            ..spec.clone()
        };
        let wrong = CandleGru::new(&other, &mut rng, &Normalisation::identity(3)).expect("net");
        assert_eq!(
            offer(
                wrong
                    .weights(5)
                    .expect("w")
                    .to_safetensors(&other)
                    .expect("b")
            ),
            (1, 3),
            "wrong architecture"
        );
        let mut nan = net.weights(6).expect("weights");
        nan.tensors.get_mut("gru.weight_hh_l0").expect("tensor")[3] = f32::NAN;
        assert_eq!(
            offer(nan.to_safetensors(&spec).expect("bytes")),
            (1, 4),
            "NaN"
        );
        assert_eq!(offer(b"not a model at all".to_vec()), (1, 5), "garbage");
        assert_eq!(offer(good(2)), (2, 5), "a good newer version is taken");
    }
}
