//! The policy actor: runs the active GRU model on the regressor of the last `l` errors.
//!
//! It holds every model of the study (CDL, MDL, MDL with other regressor lengths) and runs the
//! one the episode setup names. When the camera loses the blob, the EKF's belief of this very
//! step (its prediction from the arm's dead-reckoned motion) stands in for the measurement, as
//! it does for the BSP teacher, which plans on the belief; without a belief of this step (no
//! `belief` link, or the blob not seen yet this episode) the policy commands a stop rather than
//! act on an old error. Weights arrive as safetensors blobs; each offer is checked
//! (model name and architecture in the metadata, tensor names, shapes, dtypes, finite values)
//! before it replaces anything — a refused offer is counted and logged, and the model keeps its
//! previous weights. The versions in use are published on `status`.
//!
//! The forward pass is [`GruInference`]: no allocation in the tick. After the action is sent,
//! the tick computes the next window's first `l − 1` steps, which it already knows, so that the
//! next decision — from the new observation to the action — runs only the last step. Weights
//! arrive through the runtime's hot swap ([`runtime_core::swap`]): checked and built off the
//! realtime thread, swapped in at a tick boundary with one atomic operation, rolled back when an
//! action is not finite or out of bounds; each step is published on `swaps`.

use std::time::Instant;

use runtime_core::exec::realtime::in_realtime_tick;
use runtime_core::message::{Belief, Command, CommandMode};
use runtime_core::swap::{Acted, HotSwap, ModelSlot, SwapConfig, SwapEvent};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::gru::{self, GruInference, ModelSpec, OutputKind, Weights};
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
            .map_err(|e| ParamError::new(format!("models.{i}"), e.to_string()))?;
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
    belief: Input<Belief>,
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

/// The error `obs` gives: measured when the blob is in view, else the EKF's `belief` when it is
/// of this observation (stamped no earlier) and finite; `None`: blind.
fn error_now(belief: &mut Input<Belief>, obs: &BlobObservation) -> Option<[f64; 3]> {
    if obs.visible == 1 && obs.r.iter().all(|v| v.is_finite()) {
        return Some(error_of(&obs.r));
    }
    let b = belief.latest()?;
    let mean = [b.mean[0], b.mean[1], b.mean[2]];
    let current = b.dim == 3 && b.header.stamp_ns >= obs.header.stamp_ns;
    (current && mean.iter().all(|v| v.is_finite())).then_some(mean)
}

impl Actor for Policy {
    type Params = PolicyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<BlobObservation>("observation", "camera measurements").optional(),
        PortSpec::latest::<Belief>(
            "belief",
            "the EKF's belief of e, used while the blob is out of view (none: stop instead)",
        )
        .optional(),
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
                gru::engine(&w).map_err(|e| e.to_string())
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
            belief: ports.input("belief")?,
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
        let Some(e) = error_now(&mut self.belief, &obs) else {
            // Blind: stop rather than act on an old error.
            self.command
                .publish(Command::new(mode, &[0.0; MOTORS][..dims]))?;
            return Ok(());
        };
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
            if engine.forward(regressor, o).is_err() {
                // An engine of other sizes than its slot's (refused at load): no action.
                o.fill(f64::NAN);
            }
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
                // The action is out: now the next window's first l − 1 steps, so that the next
                // decision has only its last step left (the same output bits).
                if let Some(engine) = self.models.model(index) {
                    // Sizes are the slot's (checked at load), so this cannot be refused; a
                    // refusal would only leave the next decision a whole window to run.
                    let _ = engine.prepare_next(&slot.regressor[1..]);
                }
                Ok(())
            }
        }
    }

    fn reset(&mut self, _ctx: &mut Context) {
        for s in &mut self.slots {
            s.regressor.clear();
        }
        self.observation.clear();
        self.belief.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h2arm::gru::identity;
    use rand::SeedableRng;
    use runtime_core::actor::RunControl;
    use runtime_core::message::Blob;
    use runtime_core::transport::inproc::InProcess;
    use runtime_core::transport::{InputMode, TopicKey, Transport};
    use runtime_core::{Clock, Context};
    use std::sync::Arc;

    fn key(actor: &str, port: &str) -> TopicKey {
        TopicKey::new("t", actor, port)
    }

    /// A one-model CDL policy (a 1 × 4 GRU) on `t`, with the inputs named linked to the
    /// study's topics (`weights` from the trainer, `setup`, `observation`, `belief`).
    fn small_policy(t: &InProcess, clock: &Clock, inputs: &[&str]) -> (ModelSpec, Policy) {
        let spec = ModelSpec {
            name: "cdl".into(),
            layers: 1,
            hidden: 4,
            regressor: 3,
            output: OutputKind::Cartesian,
        };
        let from = |input: &str| match input {
            "weights" => key("trainer", "weights"),
            "setup" => key("study", "setup"),
            "observation" => key("camera", "observation"),
            "belief" => key("ekf", "belief"),
            other => panic!("no input {other}"),
        };
        let links: Vec<(&str, TopicKey)> = inputs.iter().map(|&i| (i, from(i))).collect();
        let mut ports = Ports::for_test(
            "t",
            "policy",
            Policy::PORTS,
            &links,
            t.clone(),
            clock.clone(),
        );
        let params = PolicyParams {
            models: vec![spec.clone()],
            swap: SwapConfig::default(),
        };
        let policy = Policy::build(params, &mut ports).expect("build");
        (spec, policy)
    }

    #[test]
    fn bad_offers_are_refused_and_the_loaded_model_kept() {
        let (t, clock) = (InProcess::new(), Clock::sim());
        let (spec, mut policy) = small_policy(&t, &clock, &["weights", "setup", "observation"]);
        let mut offers = t.blob_publisher(&key("trainer", "weights")).expect("pub");
        let mut status = t
            .subscriber::<ModelStatus>(&key("policy", "status"), InputMode::Latest, None)
            .expect("sub");
        let mut ctx = Context::new("policy", 1, clock, None, Arc::new(RunControl::default()));
        policy.start(&mut ctx).expect("start");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let net = spec.network(&mut rng, &identity(3)).expect("net");
        let good = |v| {
            spec.weights(&net, v)
                .expect("weights")
                .to_safetensors()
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
        let wrong = other.network(&mut rng, &identity(3)).expect("net");
        assert_eq!(
            offer(
                other
                    .weights(&wrong, 5)
                    .expect("w")
                    .to_safetensors()
                    .expect("b")
            ),
            (1, 3),
            "wrong architecture"
        );
        let mut nan = spec.weights(&net, 6).expect("weights");
        nan.tensors.get_mut("gru.weight_hh_l0").expect("tensor")[3] = f32::NAN;
        assert_eq!(offer(nan.to_safetensors().expect("bytes")), (1, 4), "NaN");
        assert_eq!(offer(b"not a model at all".to_vec()), (1, 5), "garbage");
        assert_eq!(offer(good(2)), (2, 5), "a good newer version is taken");
    }

    #[test]
    fn out_of_view_the_belief_of_the_same_step_stands_in_else_it_stops() {
        let (t, clock) = (InProcess::new(), Clock::sim());
        let inputs = ["weights", "setup", "observation", "belief"];
        let (spec, mut policy) = small_policy(&t, &clock, &inputs);
        let mut offers = t.blob_publisher(&key("trainer", "weights")).expect("pub");
        let mut setups = t
            .publisher::<EpisodeSetup>(&key("study", "setup"))
            .expect("pub");
        let mut observations = t
            .publisher::<BlobObservation>(&key("camera", "observation"))
            .expect("pub");
        let mut beliefs = t.publisher::<Belief>(&key("ekf", "belief")).expect("pub");
        let mut commands = t
            .subscriber::<Command>(&key("policy", "command"), InputMode::Queue(4), None)
            .expect("sub");
        let mut ctx = Context::new("policy", 1, clock, None, Arc::new(RunControl::default()));
        policy.start(&mut ctx).expect("start");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let net = spec.network(&mut rng, &identity(3)).expect("net");
        let bytes = spec
            .weights(&net, 1)
            .expect("w")
            .to_safetensors()
            .expect("b");
        offers
            .send(&Blob::new("safetensors", bytes))
            .expect("offer");
        let setup = EpisodeSetup {
            phase: Phase::Evaluate as u64,
            controller: 1,
            ..Default::default()
        };
        setups.send(&setup).expect("setup");
        let e = [0.05, -0.04, 0.07];
        // One step of an episode: the observation (stamped 1000 ns), perhaps a belief.
        let mut step = |visible: bool, belief: Option<u64>| {
            policy.reset(&mut ctx);
            let mut obs = BlobObservation {
                r: error_at(e, visible),
                visible: u64::from(visible),
                visible_fraction: if visible { 1.0 } else { 0.0 },
                ..Default::default()
            };
            obs.header.stamp_ns = 1000;
            observations.send(&obs).expect("obs");
            if let Some(stamp) = belief {
                let mut b = Belief {
                    dim: 3,
                    ..Default::default()
                };
                b.mean[..3].copy_from_slice(&e);
                b.header.stamp_ns = stamp;
                beliefs.send(&b).expect("belief");
            }
            policy.tick(&mut ctx).expect("tick");
            let c = commands.try_recv().expect("a command every step");
            [c.values[0], c.values[1], c.values[2]]
        };
        let measured = step(true, None);
        assert!(measured.iter().any(|&v| v != 0.0), "the model acts");
        assert_eq!(
            step(false, Some(1000)),
            measured,
            "the belief of this step stands in"
        );
        assert_eq!(
            step(false, Some(999)),
            [0.0; 3],
            "an older belief is not used"
        );
        assert_eq!(step(false, None), [0.0; 3], "no belief: stop");
    }

    /// The camera's `r` for error `e` in view; NaN out of view.
    fn error_at(e: [f64; 3], visible: bool) -> [f64; 3] {
        if visible {
            [e[0], e[1], e[2] + crate::h2arm::task::TARGET_DEPTH]
        } else {
            [f64::NAN; 3]
        }
    }
}
