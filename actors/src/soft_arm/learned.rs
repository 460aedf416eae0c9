//! The learned arm (`soft_arm.learned`): the forward model TRPO trained in, run as a 10 Hz arm
//! so that the policy can be tested "in simulation" (the paper's Tables IV and VI) through the
//! same ports as on the plant.
//!
//! Each tick of an episode on the learned arm it appends the newest commanded pressures and its
//! current positions to its window and predicts the next positions, exactly as the training
//! environment steps ([`super::env::LearnedArm`]). An episode starts where the real arm rests:
//! the first motion-capture reading after the reset, held at zero pressure until the model
//! settles (as the training environment's rests are found), so that it begins from the
//! model's own rest with the episode's payload. The model comes through the runtime's hot swap
//! (a file for another architecture is refused and counted; the running model stays).

use runtime_core::message::{Command, CommandMode};
use runtime_core::swap::{HotSwap, ModelSlot, SwapConfig, SwapEvent};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::dataset::{TAU_DIM, X_DIM};
use super::model::{ForwardModel, ModelKind, ModelSpec};
use super::msgs::{Environment, EpisodeSetup, ModelStatus, Phase, Points};
use crate::nn::Architecture;

/// Ticks at zero pressure to find the model's rest (as the training environment does).
pub const SETTLE_STEPS: usize = 60;

/// Parameters of [`LearnedArmActor`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LearnedArmParams {
    /// The forward model it runs (the paper: the LSTM with T = 3).
    #[serde(default = "default_model")]
    pub model: ModelSpec,
    /// How model offers are gated; see [`SwapConfig`].
    #[serde(default)]
    pub swap: SwapConfig,
}

fn default_model() -> ModelSpec {
    ModelSpec::paper(ModelKind::Lstm, 3)
}

impl Params for LearnedArmParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.model
            .check()
            .map_err(|e| ParamError::new("model", e.to_string()))?;
        self.swap.trust().map_err(|e| ParamError::new("swap", e))?;
        Ok(())
    }
}

struct Episode {
    episode: u64,
    taus: Vec<[f64; TAU_DIM]>,
    xs: Vec<[f64; X_DIM]>,
    x: [f64; X_DIM],
    tau: [f64; TAU_DIM],
    command_at: u64,
}

/// The learned arm; see the module docs.
pub struct LearnedArmActor {
    command: Input<Command>,
    observation: Input<Points>,
    setup: Input<EpisodeSetup>,
    points: Output<Points>,
    status: Output<ModelStatus>,
    model: HotSwap<ForwardModel>,
    episode: Option<Episode>,
    refused: u64,
}

impl LearnedArmActor {
    fn publish_status(&mut self) -> Result<(), ActorError> {
        if self.model.take_change() {
            self.status.publish(ModelStatus {
                forward: self.model.version(0),
                refused: self.model.refused(),
                ..Default::default()
            })?;
        }
        Ok(())
    }

    /// The newest well-formed pressure command since `after`, if any.
    fn fresh_command(&mut self, after: u64) -> Option<(u64, [f64; TAU_DIM])> {
        let cmd = self.command.latest().copied()?;
        if cmd.header.stamp_ns <= after {
            return None;
        }
        let v = cmd.as_slice();
        let ok = cmd.mode == CommandMode::Effort as u32
            && v.len() == TAU_DIM
            && v.iter().all(|p| p.is_finite());
        if !ok {
            self.refused += 1;
            if self.refused.is_power_of_two() {
                tracing::warn!(
                    "learned arm: refused {} malformed pressure commands",
                    self.refused
                );
            }
            return None;
        }
        Some((cmd.header.stamp_ns, std::array::from_fn(|i| v[i])))
    }
}

impl Actor for LearnedArmActor {
    type Params = LearnedArmParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Command>("command", "pressures from the policy, kPa"),
        PortSpec::latest::<Points>("observation", "the motion capture (where episodes start)"),
        PortSpec::latest::<EpisodeSetup>("setup", "the episode's arm and payload"),
        PortSpec::blob_input(
            "weights",
            runtime_core::transport::InputMode::Queue(4),
            "forward-model weights from the trainer",
        ),
        PortSpec::output::<Points>("points", "the simulated points, m"),
        PortSpec::output::<ModelStatus>("status", "the model in use"),
        PortSpec::output::<SwapEvent>("swaps", "each swap and refusal of a model"),
    ];

    fn build(p: LearnedArmParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let spec = p.model.clone();
        let slots = vec![ModelSlot {
            name: Architecture::model(&spec),
            architecture: spec.architecture(),
        }];
        let model = HotSwap::new(
            ports,
            "weights",
            Some("swaps"),
            slots,
            &p.swap,
            X_DIM,
            Box::new(move |_, bytes| {
                ForwardModel::from_safetensors(bytes, &spec).map_err(|e| e.to_string())
            }),
        )?;
        Ok(Self {
            command: ports.input("command")?,
            observation: ports.input("observation")?,
            setup: ports.input("setup")?,
            points: ports.output("points")?,
            status: ports.output("status")?,
            model,
            episode: None,
            refused: 0,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.model.start(ctx)?;
        self.publish_status()
    }

    fn stop(&mut self, _ctx: &mut Context) {
        self.model.stop();
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.model.boundary(ctx)?;
        self.publish_status()?;
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        let ours = Phase::from_u64(setup.phase) == Some(Phase::Run)
            && Environment::from_u32(setup.environment) == Some(Environment::Learned);
        if !ours {
            self.episode = None;
            return Ok(());
        }
        let start_ns = setup.header.stamp_ns;
        let fresh = self.fresh_command(start_ns);
        let Some(model) = self.model.model(0) else {
            return Ok(());
        };
        let s = model.steps();
        let payload = setup.payload_g;
        let mut ep = match self.episode.take() {
            Some(ep) if ep.episode == setup.episode => ep,
            _ => {
                let Some(seen) = self
                    .observation
                    .latest()
                    .filter(|o| o.header.stamp_ns > start_ns)
                else {
                    return Ok(());
                };
                let taus = vec![[0.0; TAU_DIM]; s];
                let mut xs = vec![seen.x(); s];
                for _ in 0..SETTLE_STEPS {
                    let next = model
                        .predict(payload, &taus, &xs)
                        .map_err(|e| ActorError::failed(format!("learned arm: {e}")))?;
                    xs.rotate_left(1);
                    xs[s - 1] = next;
                }
                let x = xs[s - 1];
                let ep = Episode {
                    episode: setup.episode,
                    taus,
                    xs: vec![x; s],
                    x,
                    tau: [0.0; TAU_DIM],
                    command_at: start_ns,
                };
                self.publish(&ep)?;
                self.episode = Some(ep);
                return Ok(());
            }
        };
        if let Some((at, tau)) = fresh.filter(|(at, _)| *at > ep.command_at) {
            ep.command_at = at;
            ep.tau = tau;
        }
        ep.taus.rotate_left(1);
        ep.taus[s - 1] = ep.tau;
        ep.xs.rotate_left(1);
        ep.xs[s - 1] = ep.x;
        let next = model
            .predict(payload, &ep.taus, &ep.xs)
            .map_err(|e| ActorError::failed(format!("learned arm: {e}")))?;
        if next.iter().all(|v| v.is_finite()) {
            ep.x = next;
        }
        self.publish(&ep)?;
        self.episode = Some(ep);
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.episode = None;
    }
}

impl LearnedArmActor {
    fn publish(&mut self, ep: &Episode) -> Result<(), ActorError> {
        let x = ep.x;
        self.points.publish(Points {
            ee: [x[0], x[1], x[2]],
            mid: [x[3], x[4], x[5]],
            ..Default::default()
        })?;
        Ok(())
    }
}
