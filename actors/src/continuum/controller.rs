//! The controller actor: drives the rods with MPPI over a learned model, or open loop.
//!
//! It holds one [`ForwardModel`] per kind (ANODE, MLP, NARX) in the runtime's hot swap
//! ([`runtime_core::swap`]): weights from the trainer (or `runtime swap`) are checked and built
//! off the control thread and swapped in at a tick boundary; a bad file is refused, counted and
//! published on `swaps`, and the old model stays.
//! Each control period of an episode it computes the reference over the horizon from the
//! episode's scenario and its time since the episode began, then
//!
//! - **closed loop**: MPPI from the camera's tip ([`super::mppi`]), Jacobian or full rollouts as
//!   the episode says;
//! - **open loop** (the ablation): no camera. The rods follow the reference's motion through
//!   the damped pseudo-inverse of the model's Jacobian, `Δu = J⁺ Δx_ref` (the paper's
//!   `u̇ = J⁺ ẋ`), within the same velocity bound; during the lead-in they go to the first
//!   reference point by `Δu = J⁺ (x_ref − x̂)`, the model's own prediction `x̂` standing in for
//!   the tip. For the static models `x̂ = model(u)`; for the NARX `x̂` is its own recursion from
//!   the first observation.
//!
//! The rod set-point `u ← clamp(u + v·dt)` goes to the plant as a position command. Decision
//! times are recorded as run metrics (`mppi.jacobian`, `mppi.full`, `open_loop`), never in
//! messages, so the trace stays deterministic.

use runtime_core::message::{Command, CommandMode, Vector3};
use runtime_core::swap::{HotSwap, ModelSlot, SwapConfig, SwapEvent};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::model::{ForwardModel, ModelSpec, Weights};
use super::mppi::{ComputeDevice, Dynamics, Mppi, MppiParams, Task, open_loop_step};
use super::msgs::{EpisodeSetup, MODEL_KINDS, ModelStatus, Phase};
use super::paths::Scenario;
use super::robot::{RobotParams, V3};
use super::trainer::check_models;

/// Parameters of [`Controller`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerParams {
    /// The models it may be given weights for.
    pub models: Vec<ModelSpec>,
    /// MPPI settings (`dynamics` is set per episode).
    #[serde(default)]
    pub mppi: MppiParams,
    /// The robot's actuator limits.
    #[serde(default)]
    pub robot: RobotParams,
    /// Damping μ of the open loop's pseudo-inverse (m/m).
    #[serde(default = "default_damping")]
    pub open_loop_damping: f64,
    /// How weight offers are gated (a trusted signing key); see [`SwapConfig`].
    #[serde(default)]
    pub swap: SwapConfig,
}

/// The model for `w`, with its large batches on the GPU where `cuda` (validation has refused
/// `cuda` where the feature is not built).
fn build_model(w: &Weights, cuda: bool) -> Result<ForwardModel, String> {
    #[cfg(feature = "cuda")]
    if cuda {
        return ForwardModel::with_cuda(w).map_err(|e| e.to_string());
    }
    let _ = cuda;
    ForwardModel::new(w).map_err(|e| e.to_string())
}

/// The open-loop law's default damping μ.
pub const DEFAULT_OPEN_LOOP_DAMPING: f64 = 0.5;

fn default_damping() -> f64 {
    DEFAULT_OPEN_LOOP_DAMPING
}

impl Params for ControllerParams {
    fn validate(&self) -> Result<(), ParamError> {
        check_models(&self.models)?;
        self.mppi.validate("mppi.")?;
        self.robot.validate("robot.")?;
        self.swap.trust().map_err(|e| ParamError::new("swap", e))?;
        ParamError::non_negative("open_loop_damping", self.open_loop_damping)
    }
}

#[derive(Clone, Copy, Debug)]
struct Episode {
    setup: EpisodeSetup,
    start_ns: u64,
    u: V3,
    v: V3,
    estimate: Option<V3>,
}

/// The controller; see the module docs.
pub struct Controller {
    p: ControllerParams,
    observation: Input<Vector3>,
    setup: Input<EpisodeSetup>,
    command: Output<Command>,
    status: Output<ModelStatus>,
    reference_out: Output<Vector3>,
    /// One slot per kind, in [`MODEL_KINDS`] order.
    models: HotSwap<ForwardModel>,
    mppi: [Mppi; 2],
    episode: Option<Episode>,
    reference: Vec<V3>,
}

impl Controller {
    fn publish_status(&mut self) -> Result<(), ActorError> {
        if self.models.take_change() {
            self.status.publish(ModelStatus {
                versions: self.models.versions::<4>(),
                refused: self.models.refused(),
                ..Default::default()
            })?;
        }
        Ok(())
    }
}

impl Actor for Controller {
    type Params = ControllerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Vector3>("observation", "the camera's tip, m"),
        PortSpec::latest::<EpisodeSetup>("setup", "what the episode asks for"),
        PortSpec::blob_input(
            "weights",
            runtime_core::transport::InputMode::Queue(8),
            "weights from the trainer",
        ),
        PortSpec::output::<Command>("command", "rod set-points, m"),
        PortSpec::output::<ModelStatus>("status", "the weights in use"),
        PortSpec::output::<Vector3>("reference", "the reference tip now, m"),
        PortSpec::output::<SwapEvent>("swaps", "each swap and refusal of weights"),
    ];

    fn build(p: ControllerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let jac = MppiParams {
            dynamics: Dynamics::Jacobian,
            ..p.mppi.clone()
        };
        let full = MppiParams {
            dynamics: Dynamics::Full,
            ..p.mppi.clone()
        };
        let cuda = p.mppi.device == ComputeDevice::Cuda;
        #[cfg(feature = "cuda")]
        if cuda {
            let name = crate::continuum::gpu::probe()
                .map_err(|e| BuildError::Invalid(format!("mppi.device cuda: {e}")))?;
            tracing::info!("continuum controller: full rollouts on {name}");
        }
        let specs: Vec<Option<ModelSpec>> = MODEL_KINDS
            .iter()
            .map(|k| p.models.iter().find(|m| m.kind == *k).cloned())
            .collect();
        let slots = MODEL_KINDS
            .iter()
            .zip(&specs)
            .map(|(k, spec)| ModelSlot {
                name: k.name().to_owned(),
                architecture: spec.as_ref().map_or_else(
                    || "(not configured here)".to_owned(),
                    ModelSpec::architecture,
                ),
            })
            .collect();
        let models = HotSwap::new(
            ports,
            "weights",
            Some("swaps"),
            slots,
            &p.swap,
            3,
            Box::new(move |slot, bytes| {
                let spec = specs[slot]
                    .as_ref()
                    .ok_or("this model is not configured here")?;
                let w = Weights::from_safetensors(bytes, spec).map_err(|e| e.to_string())?;
                build_model(&w, cuda)
            }),
        )?;
        Ok(Self {
            observation: ports.input("observation")?,
            setup: ports.input("setup")?,
            command: ports.output("command")?,
            status: ports.output("status")?,
            reference_out: ports.output("reference")?,
            models,
            reference: vec![[0.0; 3]; p.mppi.horizon],
            mppi: [Mppi::new(jac), Mppi::new(full)],
            episode: None,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.models.start(ctx)?;
        self.publish_status()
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
        if Phase::from_u64(setup.phase) != Some(Phase::Run) {
            self.episode = None;
            return Ok(());
        }
        let (Some(scenario), Some(model)) = (
            Scenario::from_u32(setup.scenario),
            self.models.model(setup.model as usize),
        ) else {
            return Ok(());
        };
        let Some(observed) = self.observation.latest().map(|o| o.xyz) else {
            return Ok(());
        };
        let mut ep = match self.episode {
            Some(ep) if ep.setup.episode == setup.episode => ep,
            _ => {
                for m in &mut self.mppi {
                    m.reset();
                }
                Episode {
                    setup,
                    start_ns: setup.header.stamp_ns,
                    u: [0.0; 3],
                    v: [0.0; 3],
                    estimate: None,
                }
            }
        };
        let dt = ctx.period().map_or(1.0 / 15.0, |d| d.as_secs_f64());
        let t = ctx.now().as_nanos().saturating_sub(ep.start_ns) as f64 * 1e-9;
        for (k, r) in self.reference.iter_mut().enumerate() {
            *r = scenario.reference(setup.target as usize, t + (k + 1) as f64 * dt);
        }
        let robot = &self.p.robot;
        let started = std::time::Instant::now();
        let metric;
        if setup.closed_loop == 1 {
            let full = usize::from(setup.dynamics == 1);
            metric = if full == 1 {
                "mppi.full"
            } else {
                "mppi.jacobian"
            };
            let task = Task {
                reference: &self.reference,
                obstacles: scenario.obstacles(),
                affordance: None,
            };
            let v = self.mppi[full].step(
                model,
                &observed,
                &ep.u,
                &ep.v,
                &task,
                (&robot.lower(), &robot.upper()),
                dt,
                ctx.rng(),
            );
            ep.v = v;
            ep.u = robot.clamp(&std::array::from_fn(|i| ep.u[i] + v[i] * dt));
        } else {
            metric = "open_loop";
            let estimate = ep.estimate.unwrap_or(observed);
            let jac = model.jacobian(&estimate, &ep.u, self.p.mppi.jacobian_step_m);
            let bound = self.p.mppi.velocity_bound_m_s * dt;
            // The lead-in reaches the first point through the model; then the reference's own
            // motion is followed, u̇ = J⁺ ẋ_ref, as in the paper.
            let e: V3 = if t < scenario.lead_in_s() {
                std::array::from_fn(|i| self.reference[0][i] - estimate[i])
            } else {
                let now = scenario.reference(setup.target as usize, t);
                std::array::from_fn(|i| self.reference[0][i] - now[i])
            };
            if let Some(du) = open_loop_step(&jac, &e, self.p.open_loop_damping, bound) {
                ep.v = du.map(|d| d / dt);
                ep.u = robot.clamp(&std::array::from_fn(|i| ep.u[i] + du[i]));
            }
            ep.estimate = Some(model.predict_one(&estimate, &ep.u));
        }
        ctx.metrics()
            .record(metric, started.elapsed().as_secs_f64());
        if !ep.u.iter().all(|v| v.is_finite()) {
            return Err(ActorError::failed(
                "controller: non-finite rod set-point; holding",
            ));
        }
        self.episode = Some(ep);
        self.command
            .publish(Command::new(CommandMode::Position, &ep.u))?;
        self.reference_out.publish(Vector3 {
            xyz: self.reference[0],
            ..Default::default()
        })?;
        Ok(())
    }
}
