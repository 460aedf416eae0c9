//! The plant: a mass on a spring with viscous damping, `m·ẍ = f − k·x − c·ẋ`.
//!
//! Integrated with semi-implicit Euler over the time actually elapsed since the last tick, in
//! sub-steps of at most 1 ms so that a slow tick rate does not make it unstable.

use runtime_core::message::Scalar;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

/// Parameters of [`MassSpring`].
#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MassSpringParams {
    /// Mass, kg.
    #[serde(default = "defaults::mass")]
    pub mass: f64,
    /// Spring stiffness, N/m.
    #[serde(default = "defaults::stiffness")]
    pub stiffness: f64,
    /// Viscous damping, N·s/m.
    #[serde(default = "defaults::damping")]
    pub damping: f64,
    /// Position at start and after every reset, m.
    #[serde(default)]
    pub initial_position: f64,
}

mod defaults {
    pub fn mass() -> f64 {
        1.0
    }
    pub fn stiffness() -> f64 {
        4.0
    }
    pub fn damping() -> f64 {
        0.4
    }
}

impl Params for MassSpringParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("mass", self.mass)?;
        ParamError::non_negative("stiffness", self.stiffness)?;
        ParamError::non_negative("damping", self.damping)?;
        if !self.initial_position.is_finite() {
            return Err(ParamError::new("initial_position", "must be finite"));
        }
        Ok(())
    }
}

/// The simulated mass–spring–damper.
pub struct MassSpring {
    params: MassSpringParams,
    force: Input<Scalar>,
    position_out: Output<Scalar>,
    position: f64,
    velocity: f64,
    last: Option<Time>,
    /// Force commands refused as non-finite.
    pub rejected: u64,
}

const MAX_STEP: f64 = 1e-3;

impl MassSpring {
    /// Current position, m.
    pub fn position(&self) -> f64 {
        self.position
    }

    fn integrate(&mut self, force: f64, dt: f64) {
        let steps = (dt / MAX_STEP).ceil().max(1.0);
        let h = dt / steps;
        let p = &self.params;
        for _ in 0..steps as usize {
            let accel = (force - p.stiffness * self.position - p.damping * self.velocity) / p.mass;
            self.velocity += h * accel;
            self.position += h * self.velocity;
        }
    }
}

impl Actor for MassSpring {
    type Params = MassSpringParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Scalar>("force", "applied force, N"),
        PortSpec::output::<Scalar>("position", "true position, m"),
    ];

    fn build(params: MassSpringParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            force: ports.input("force")?,
            position_out: ports.output("position")?,
            position: params.initial_position,
            velocity: 0.0,
            last: None,
            rejected: 0,
            params,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let now = ctx.now();
        let force = match self.force.latest().map(|m| m.value) {
            Some(f) if f.is_finite() => f,
            Some(_) => {
                self.rejected += 1;
                0.0
            }
            None => 0.0,
        };
        if let Some(last) = self.last {
            self.integrate(force, now.since(last).as_secs_f64());
        }
        self.last = Some(now);
        self.position_out.publish(Scalar {
            value: self.position,
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.position = self.params.initial_position;
        self.velocity = 0.0;
        self.force.clear();
    }
}
