//! The realtime policy actor (`soft_arm.policy`) and its weights file.
//!
//! **The file** ([`PolicySpec`]) is the TRPO policy as the trainer learned it — the mean
//! network `net.*` and `log_std` ([`GaussianPolicySpec`]'s tensors) — plus the position
//! scaling `norm.x_*` of the forward model it was trained in: the state is built in that
//! model's units ([`env::observe`]), so a policy and its scaling travel together and a policy
//! from another training run cannot be paired with the wrong units.
//!
//! **The actor** acts on the mean of the policy (no exploration noise on the arm, as an SB2
//! policy is run with `deterministic=True`). Each 10 Hz tick of a test episode it reads the
//! newest points of the episode's arm — the motion capture on the plant, the simulated arm on
//! the learned model — builds the state against the episode's reference (the shape after a
//! lead-in from where the arm rested when the episode began, [`Shape::reference`]) and sends the
//! six pressures. Policies arrive through the runtime's hot swap: checked and built off the
//! control thread, swapped in at a tick boundary; a file for another architecture is refused,
//! counted and reported on `swaps`, and the running policy stays.

use runtime_core::message::{Command, CommandMode, Vector3};
use runtime_core::swap::{Acted, HotSwap, ModelSlot, SwapConfig, SwapEvent};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::dataset::{TAU_DIM, X_DIM};
use super::env::{self, ACT_DIM, OBS_DIM};
use super::model::Scaling;
use super::msgs::{Environment, EpisodeSetup, ModelStatus, Phase, Points};
use super::paths::Shape;
use crate::nn::{
    Activation, Affine, Architecture, MlpInference, MlpSpec, ScaleForm, Weights, WeightsError,
};
use crate::rl::GaussianPolicySpec;

/// The policy's weights file; see the module docs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PolicySpec {
    /// The mean network (state → action).
    pub mean: MlpSpec,
}

impl PolicySpec {
    /// The paper's policy (Table III): 13 → hidden (tanh) → 6, linear output.
    pub fn new(hidden: &[usize], activation: Activation) -> Self {
        Self {
            mean: MlpSpec::new(OBS_DIM, hidden, ACT_DIM, activation),
        }
    }

    fn gaussian(&self) -> GaussianPolicySpec {
        GaussianPolicySpec {
            mean: self.mean.clone(),
        }
    }
}

impl Architecture for PolicySpec {
    fn model(&self) -> String {
        "soft_arm.policy".into()
    }

    fn architecture(&self) -> String {
        self.gaussian().architecture()
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = self.gaussian().tensor_shapes();
        v.extend(Affine::tensor_shapes("x", X_DIM));
        v
    }
}

/// The policy file of a trained Gaussian policy and the scaling of the model it trained in.
pub fn policy_file(
    policy: &Weights<GaussianPolicySpec>,
    scaling: &Scaling,
    version: u64,
) -> Weights<PolicySpec> {
    let mut w = Weights {
        spec: PolicySpec {
            mean: policy.spec.mean.clone(),
        },
        tensors: policy.tensors.clone(),
        version,
    };
    w.set_affine("x", &scaling.x);
    w
}

/// A policy ready to act: its mean network and the state's scaling.
pub struct Controller {
    mean: MlpInference,
    scaling: Scaling,
    obs: [f32; OBS_DIM],
    act: [f32; ACT_DIM],
}

impl Controller {
    /// The controller of checked weights.
    pub fn new(w: &Weights<PolicySpec>) -> Result<Self, WeightsError> {
        let mean = MlpInference::new(&Weights {
            spec: w.spec.mean.clone(),
            tensors: w.tensors.clone(),
            version: w.version,
        })?;
        let x = w.affine("x", ScaleForm::Gain, X_DIM)?;
        Ok(Self {
            mean,
            scaling: Scaling::with_x(x),
            obs: [0.0; OBS_DIM],
            act: [0.0; ACT_DIM],
        })
    }

    /// Reads and checks a policy file for `spec`.
    pub fn from_safetensors(bytes: &[u8], spec: &PolicySpec) -> Result<Self, WeightsError> {
        Self::new(&Weights::from_safetensors(bytes, spec)?)
    }

    /// The pressures (kPa, within 0–350) for the arm at `x` with `payload_g`, the target now
    /// and one period ahead.
    pub fn act(
        &mut self,
        payload_g: f64,
        target_next: &[f64; 3],
        target_now: &[f64; 3],
        x: &[f64; X_DIM],
    ) -> [f64; TAU_DIM] {
        env::observe(
            &self.scaling,
            payload_g,
            target_next,
            target_now,
            x,
            &mut self.obs,
        );
        if self.mean.forward(&self.obs, &mut self.act).is_err() {
            // Sizes are checked at load; a mismatch here is a bug, and NaN is refused below.
            return [f64::NAN; TAU_DIM];
        }
        env::pressures(&self.act)
    }
}

/// Parameters of [`PolicyActor`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PolicyParams {
    /// Hidden layers of the mean network (the paper: 2 × 64).
    #[serde(default = "default_hidden")]
    pub hidden: Vec<usize>,
    /// Their activation (the paper: tanh).
    #[serde(default = "default_activation")]
    pub activation: Activation,
    /// How policy offers are gated; see [`SwapConfig`].
    #[serde(default)]
    pub swap: SwapConfig,
}

fn default_hidden() -> Vec<usize> {
    vec![64, 64]
}

fn default_activation() -> Activation {
    Activation::Tanh
}

impl Params for PolicyParams {
    fn validate(&self) -> Result<(), ParamError> {
        PolicySpec::new(&self.hidden, self.activation)
            .mean
            .check()
            .map_err(|e| ParamError::new("hidden", e.to_string()))?;
        self.swap.trust().map_err(|e| ParamError::new("swap", e))?;
        Ok(())
    }
}

#[derive(Clone, Copy, Debug)]
struct Episode {
    episode: u64,
    start_ns: u64,
    rest: [f64; 3],
}

/// The policy actor; see the module docs.
pub struct PolicyActor {
    observation: Input<Points>,
    learned: Input<Points>,
    setup: Input<EpisodeSetup>,
    command: Output<Command>,
    reference: Output<Vector3>,
    status: Output<ModelStatus>,
    policy: HotSwap<Controller>,
    episode: Option<Episode>,
    out: [f64; TAU_DIM],
}

impl PolicyActor {
    fn publish_status(&mut self) -> Result<(), ActorError> {
        if self.policy.take_change() {
            self.status.publish(ModelStatus {
                policy: self.policy.version(0),
                refused: self.policy.refused(),
                ..Default::default()
            })?;
        }
        Ok(())
    }
}

impl Actor for PolicyActor {
    type Params = PolicyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Points>("observation", "the motion capture's points, m"),
        PortSpec::latest::<Points>("learned", "the learned arm's points, m").optional(),
        PortSpec::latest::<EpisodeSetup>("setup", "what the episode asks for"),
        PortSpec::blob_input(
            "weights",
            runtime_core::transport::InputMode::Queue(8),
            "policy files from the trainer",
        ),
        PortSpec::output::<Command>("command", "chamber pressures, kPa"),
        PortSpec::output::<Vector3>("reference", "the reference end-effector now, m"),
        PortSpec::output::<ModelStatus>("status", "the policy in use"),
        PortSpec::output::<SwapEvent>("swaps", "each swap and refusal of a policy"),
    ];

    fn build(p: PolicyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let spec = PolicySpec::new(&p.hidden, p.activation);
        let slots = vec![ModelSlot {
            name: spec.model(),
            architecture: spec.architecture(),
        }];
        let policy = HotSwap::new(
            ports,
            "weights",
            Some("swaps"),
            slots,
            &p.swap,
            TAU_DIM,
            Box::new(move |_, bytes| {
                Controller::from_safetensors(bytes, &spec).map_err(|e| e.to_string())
            }),
        )?;
        Ok(Self {
            observation: ports.input("observation")?,
            learned: ports.input("learned")?,
            setup: ports.input("setup")?,
            command: ports.output("command")?,
            reference: ports.output("reference")?,
            status: ports.output("status")?,
            policy,
            episode: None,
            out: [0.0; TAU_DIM],
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.policy.start(ctx)?;
        self.publish_status()
    }

    fn stop(&mut self, _ctx: &mut Context) {
        self.policy.stop();
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.policy.boundary(ctx)?;
        self.publish_status()?;
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        let (Some(Phase::Run), Some(shape), Some(environment)) = (
            Phase::from_u64(setup.phase),
            Shape::from_u32(setup.shape),
            Environment::from_u32(setup.environment),
        ) else {
            self.episode = None;
            return Ok(());
        };
        let source = match environment {
            Environment::Plant => &mut self.observation,
            Environment::Learned => &mut self.learned,
        };
        let start_ns = setup.header.stamp_ns;
        let Some(points) = source
            .latest()
            .copied()
            .filter(|p| p.header.stamp_ns > start_ns)
        else {
            return Ok(());
        };
        let ep = match self.episode {
            Some(ep) if ep.episode == setup.episode => ep,
            _ => Episode {
                episode: setup.episode,
                start_ns,
                rest: points.ee,
            },
        };
        self.episode = Some(ep);
        let dt = ctx.period().map_or(env::DT_S, |d| d.as_secs_f64());
        let t = ctx.now().as_nanos().saturating_sub(ep.start_ns) as f64 * 1e-9;
        let now = shape.reference(&ep.rest, t);
        let next = shape.reference(&ep.rest, t + dt);
        let x = points.x();
        let acted = self.policy.act(ctx, 0, &mut self.out, |c, out| {
            out.copy_from_slice(&c.act(setup.payload_g, &next, &now, &x));
        })?;
        if matches!(acted, Acted::Fresh | Acted::RolledBack) {
            self.command
                .publish(Command::new(CommandMode::Effort, &self.out))?;
        }
        self.reference.publish(Vector3 {
            xyz: now,
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.episode = None;
    }
}
