//! The planner actor: slow, `async`, answers the tracker's plan requests.
//!
//! Each request carries the belief to plan from. The newest request wins (older ones still
//! queued are skipped). In deterministic mode a plan "takes" `base_ms + iterations × per_iteration_ms`
//! of simulated time, so the rest of the system keeps running while it plans; the real compute
//! time is recorded in the run's metrics under `decision.teacher` for the study's table (in a
//! run split over processes, metrics are shared between them; see `runtime_core::exec::lockstep`).

use std::time::{Duration, Instant};

use nalgebra::{Matrix3, Vector3};
use runtime_core::message::Belief;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::belief::{PlannerConfig, plan};
use crate::h2arm::msgs::{EpisodeSetup, MAX_WAYPOINTS, Plan};
use crate::h2arm::noise::spectrum_integral;

/// Parameters of [`Planner`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlannerParams {
    /// The optimiser's tuning.
    #[serde(default)]
    pub config: PlannerConfig,
    /// Wind speed of the camera's sea state, m/s (for the injected noise's variance).
    #[serde(default = "d::wind")]
    pub wind_speed: f64,
    /// Simulated compute time of a plan: fixed part, ms.
    #[serde(default = "d::base")]
    pub base_ms: f64,
    /// Simulated compute time of a plan: per optimiser iteration, ms.
    #[serde(default = "d::per_iteration")]
    pub per_iteration_ms: f64,
}

mod d {
    pub fn wind() -> f64 {
        8.0
    }
    pub fn base() -> f64 {
        100.0
    }
    pub fn per_iteration() -> f64 {
        4.0
    }
}

impl Params for PlannerParams {
    fn validate(&self) -> Result<(), ParamError> {
        let c = &self.config;
        if c.horizon == 0 || c.horizon > MAX_WAYPOINTS {
            return Err(ParamError::new(
                "config.horizon",
                format!("expected 1..={MAX_WAYPOINTS}"),
            ));
        }
        ParamError::positive("config.step_max", c.step_max)?;
        for (f, v) in [
            ("config.control_weight", c.control_weight),
            ("config.error_weight", c.error_weight),
            ("config.terminal_weight", c.terminal_weight),
            ("config.uncertainty_weight", c.uncertainty_weight),
            ("config.process_noise", c.process_noise),
            ("config.motion_noise", c.motion_noise),
        ] {
            ParamError::non_negative(f, v)?;
        }
        ParamError::positive("wind_speed", self.wind_speed)?;
        ParamError::non_negative("base_ms", self.base_ms)?;
        ParamError::non_negative("per_iteration_ms", self.per_iteration_ms)
    }
}

/// The BSP planner; see the module docs.
pub struct Planner {
    p: PlannerParams,
    request: Input<Belief>,
    setup: Input<EpisodeSetup>,
    plan_out: Output<Plan>,
    last_iterations: usize,
}

impl Actor for Planner {
    type Params = PlannerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<Belief>("request", 4, "the belief to plan from"),
        PortSpec::latest::<EpisodeSetup>("setup", "noise scale of the episode"),
        PortSpec::output::<Plan>("plan", "the plan"),
    ];

    fn build(p: PlannerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            request: ports.input("request")?,
            setup: ports.input("setup")?,
            plan_out: ports.output("plan")?,
            last_iterations: 0,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let mut newest = None;
        while let Some(r) = self.request.recv() {
            newest = Some(r);
        }
        let Some(req) = newest else { return Ok(()) };
        let values = req.mean[..3]
            .iter()
            .chain(req.covariance[..3].iter().flat_map(|r| &r[..3]));
        if req.dim != 3 || !values.into_iter().all(|v| v.is_finite()) {
            return Err(ActorError::failed(
                "plan request with a malformed belief refused",
            ));
        }
        let w = self.setup.latest().map_or(0.0, |s| s.noise_scale);
        let injected = w * w * spectrum_integral(self.p.wind_speed);
        let m0 = Vector3::from_column_slice(&req.mean[..3]);
        let cov0 = Matrix3::from_fn(|r, c| req.covariance[r][c]);
        let started = Instant::now();
        let result = plan(&m0, &cov0, &self.p.config, injected);
        let compute_s = started.elapsed().as_secs_f64();
        ctx.metrics().record("decision.teacher", compute_s);
        ctx.metrics().record("bsp.plan_seconds", compute_s);
        self.last_iterations = result.iterations;
        let mut out = Plan {
            episode: ctx.episode(),
            request: req.header.seq,
            len: result.waypoints.len().min(MAX_WAYPOINTS) as u64,
            start: m0.into(),
            cost: result.cost,
            ..Default::default()
        };
        for (k, (w, t)) in result
            .waypoints
            .iter()
            .zip(&result.traces)
            .take(MAX_WAYPOINTS)
            .enumerate()
        {
            out.waypoints[k] = (*w).into();
            out.covariance_trace[k] = *t;
        }
        self.plan_out.publish(out)?;
        Ok(())
    }

    fn compute_time(&self) -> Option<Duration> {
        let ms = self.p.base_ms + self.last_iterations as f64 * self.p.per_iteration_ms;
        Some(Duration::from_secs_f64(ms / 1000.0))
    }
}
