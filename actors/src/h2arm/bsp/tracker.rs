//! The tracker: follows the current plan step by step with LQR and decides when to replan.
//!
//! At step `k` of a plan with waypoints `m̂₀ (start), m̂₁, …`, the control is the planned step plus
//! LQR feedback on the deviation: `u = (m̂_{k+1} − m̂_k) + K (m̂_k − m)`, sent as the Cartesian
//! velocity `η* = u / step` (norm capped at `eta_max`). A replan is requested when the belief
//! mean leaves the plan by more than ξ₁, the measured error leaves it by more than ξ₂, or the
//! plan runs out; the tracker keeps following the old plan meanwhile (the planner is slow).
//! Before the first plan of an episode it holds the arm still (a zero command).

use std::time::{Duration, Instant};

use nalgebra::Vector3;
use runtime_core::message::{Belief, Command, CommandMode};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::belief::lqr_gain;
use crate::h2arm::msgs::{BlobObservation, EpisodeSetup, Phase, Plan};
use crate::h2arm::task::{STEP_S, error_of};

/// Parameters of [`Tracker`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrackerParams {
    /// ξ₁: largest distance of the belief mean from the plan before replanning, m.
    #[serde(default = "d::xi1")]
    pub xi_belief: f64,
    /// ξ₂: largest distance of the measured error from the plan before replanning, m.
    #[serde(default = "d::xi2")]
    pub xi_error: f64,
    /// LQR state weight.
    #[serde(default = "d::one")]
    pub lqr_q: f64,
    /// LQR control weight.
    #[serde(default = "d::lqr_r")]
    pub lqr_r: f64,
    /// Largest Cartesian speed commanded, m/s.
    #[serde(default = "d::eta_max")]
    pub eta_max: f64,
    /// Re-send a plan request that got no answer after this long, s.
    #[serde(default = "d::retry")]
    pub request_retry_s: f64,
}

mod d {
    pub fn xi1() -> f64 {
        0.03
    }
    pub fn xi2() -> f64 {
        0.05
    }
    pub fn one() -> f64 {
        1.0
    }
    pub fn lqr_r() -> f64 {
        0.5
    }
    pub fn eta_max() -> f64 {
        0.075
    }
    pub fn retry() -> f64 {
        3.0
    }
}

impl Params for TrackerParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("xi_belief", self.xi_belief)?;
        ParamError::positive("xi_error", self.xi_error)?;
        ParamError::positive("lqr_q", self.lqr_q)?;
        ParamError::positive("lqr_r", self.lqr_r)?;
        ParamError::positive("eta_max", self.eta_max)?;
        ParamError::positive("request_retry_s", self.request_retry_s)
    }
}

/// The BSP tracker; see the module docs.
pub struct Tracker {
    p: TrackerParams,
    belief: Input<Belief>,
    plan: Input<Plan>,
    observation: Input<BlobObservation>,
    setup: Input<EpisodeSetup>,
    command: Output<Command>,
    request: Output<Belief>,
    active: Option<(Plan, usize)>,
    requested: Option<(u64, Time)>,
    /// Replans requested, by cause: belief, error, plan exhausted.
    pub replans: [u64; 3],
}

impl Tracker {
    fn ask(&mut self, ctx: &Context, belief: &Belief) -> Result<(), ActorError> {
        self.request.publish(*belief)?;
        self.requested = Some((self.request.published(), ctx.now()));
        Ok(())
    }

    fn hold(&mut self) -> Result<(), ActorError> {
        self.command
            .publish(Command::new(CommandMode::Cartesian, &[0.0; 3]))?;
        Ok(())
    }
}

impl Actor for Tracker {
    type Params = TrackerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Belief>("belief", "the EKF's belief"),
        PortSpec::latest::<Plan>("plan", "the planner's latest plan"),
        PortSpec::latest::<BlobObservation>("observation", "the latest measurement"),
        PortSpec::latest::<EpisodeSetup>("setup", "who drives"),
        PortSpec::output::<Command>("command", "η*: Cartesian velocity of the error in ⟨c⟩, m/s"),
        PortSpec::output::<Belief>("request", "plan requests, with the belief to plan from"),
    ];

    fn build(p: TrackerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            belief: ports.input("belief")?,
            plan: ports.input("plan")?,
            observation: ports.input("observation")?,
            setup: ports.input("setup")?,
            command: ports.output("command")?,
            request: ports.output("request")?,
            active: None,
            requested: None,
            replans: [0; 3],
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let started = Instant::now();
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        let driving = setup.controller == 0
            && matches!(
                Phase::from_u64(setup.phase),
                Some(Phase::Collect | Phase::Evaluate)
            );
        let Some(belief) = self.belief.latest().copied() else {
            return Ok(());
        };
        if !driving || belief.dim != 3 {
            return Ok(());
        }
        // Adopt a plan that answers our latest request in this episode.
        if let Some(plan) = self.plan.latest().copied()
            && plan.episode == ctx.episode()
            && self.requested.is_some_and(|(seq, _)| seq == plan.request)
            && plan.len > 0
        {
            self.active = Some((plan, 0));
            self.requested = None;
        }
        let retry = Duration::from_secs_f64(self.p.request_retry_s);
        let stale = self
            .requested
            .is_some_and(|(_, at)| ctx.now().since(at) > retry);
        let Some((plan, k)) = self.active else {
            if self.requested.is_none() || stale {
                self.ask(ctx, &belief)?;
            }
            return self.hold();
        };
        let m = Vector3::from_column_slice(&belief.mean[..3]);
        let len = plan.len as usize;
        let here = Vector3::from(if k == 0 {
            plan.start
        } else {
            plan.waypoints[(k - 1).min(len - 1)]
        });
        let next = Vector3::from(plan.waypoints[k.min(len - 1)]);
        let measured = self
            .observation
            .latest()
            .filter(|o| o.visible == 1)
            .map(|o| Vector3::from(error_of(&o.r)));
        let cause = if (m - here).norm() > self.p.xi_belief {
            Some(0)
        } else if measured.is_some_and(|e| (e - here).norm() > self.p.xi_error) {
            Some(1)
        } else if k + 1 >= len {
            Some(2)
        } else {
            None
        };
        if let Some(c) = cause
            && (self.requested.is_none() || stale)
        {
            self.replans[c] += 1;
            self.ask(ctx, &belief)?;
        }
        let gain = lqr_gain(self.p.lqr_q, self.p.lqr_r);
        let mut eta = ((next - here) + (here - m) * gain) / STEP_S;
        let speed = eta.norm();
        if speed > self.p.eta_max {
            eta *= self.p.eta_max / speed;
        }
        self.active = Some((plan, k + 1));
        self.command
            .publish(Command::new(CommandMode::Cartesian, eta.as_slice()))?;
        ctx.metrics()
            .record("decision.teacher", started.elapsed().as_secs_f64());
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.active = None;
        self.requested = None;
        self.belief.clear();
    }
}
