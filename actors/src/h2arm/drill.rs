//! A drill for the policy: a synthetic camera that keeps a policy model acting at any rate.
//!
//! It names one model in an evaluation-phase [`EpisodeSetup`] and publishes a blob observation
//! every tick, the blob circling the image centre, so that the policy computes an action every
//! tick. It stands in for the plant and camera where what matters is the policy's timing (the
//! realtime bench, the allocation test), not the arm's motion.

use runtime_core::{
    Actor, ActorError, BuildError, Context, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::msgs::{BlobObservation, EpisodeSetup, Phase};

/// Parameters of [`Drill`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DrillParams {
    /// The policy model to drive (1-based, as the setup's `controller`).
    #[serde(default = "one")]
    pub controller: u64,
    /// Radius of the blob's circle, m.
    #[serde(default = "radius")]
    pub radius_m: f64,
    /// Turns per second.
    #[serde(default = "one_f")]
    pub frequency_hz: f64,
}

fn one() -> u64 {
    1
}
fn one_f() -> f64 {
    1.0
}
fn radius() -> f64 {
    0.05
}

impl Params for DrillParams {
    fn validate(&self) -> Result<(), ParamError> {
        if self.controller == 0 {
            return Err(ParamError::new("controller", "models count from 1"));
        }
        ParamError::positive("radius_m", self.radius_m)?;
        ParamError::positive("frequency_hz", self.frequency_hz)
    }
}

/// The drill; see the module docs.
pub struct Drill {
    p: DrillParams,
    setup: Output<EpisodeSetup>,
    observation: Output<BlobObservation>,
}

impl Actor for Drill {
    type Params = DrillParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::output::<EpisodeSetup>("setup", "evaluation with the chosen model"),
        PortSpec::output::<BlobObservation>("observation", "the circling blob"),
    ];

    fn build(p: DrillParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            setup: ports.output("setup")?,
            observation: ports.output("observation")?,
            p,
        })
    }

    fn start(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        self.setup.publish(EpisodeSetup {
            episode: 1,
            phase: Phase::Evaluate as u64,
            corner: 1,
            controller: self.p.controller,
            ..Default::default()
        })?;
        Ok(())
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let t = ctx.now().as_secs_f64();
        let a = std::f64::consts::TAU * self.p.frequency_hz * t;
        let r = self.p.radius_m;
        self.observation.publish(BlobObservation {
            r: [r * a.cos(), r * a.sin(), 0.25],
            visible_fraction: 1.0,
            visible: 1,
            ..Default::default()
        })?;
        Ok(())
    }
}
