//! A PID position controller with an output limit and conditional-integration anti-windup.

use runtime_core::message::Scalar;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

/// Parameters of [`Pid`].
#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PidParams {
    /// Proportional gain, N/m.
    pub kp: f64,
    /// Integral gain, N/(m·s).
    #[serde(default)]
    pub ki: f64,
    /// Derivative gain, N·s/m.
    #[serde(default)]
    pub kd: f64,
    /// Largest force magnitude commanded, N.
    #[serde(default = "default_limit")]
    pub limit: f64,
}

fn default_limit() -> f64 {
    50.0
}

impl Params for PidParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::non_negative("kp", self.kp)?;
        ParamError::non_negative("ki", self.ki)?;
        ParamError::non_negative("kd", self.kd)?;
        ParamError::positive("limit", self.limit)
    }
}

/// Drives the measured position to the set-point.
pub struct Pid {
    p: PidParams,
    setpoint: Input<Scalar>,
    measurement: Input<Scalar>,
    force: Output<Scalar>,
    integral: f64,
    last: Option<(Time, f64)>,
}

impl Actor for Pid {
    type Params = PidParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Scalar>("setpoint", "desired position, m"),
        PortSpec::latest::<Scalar>("measurement", "measured position, m"),
        PortSpec::output::<Scalar>("force", "commanded force, N"),
    ];

    fn build(p: PidParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            setpoint: ports.input("setpoint")?,
            measurement: ports.input("measurement")?,
            force: ports.output("force")?,
            integral: 0.0,
            last: None,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let (Some(sp), Some(y)) = (
            self.setpoint.latest().map(|m| m.value),
            self.measurement.latest().map(|m| m.value),
        ) else {
            return Ok(());
        };
        let now = ctx.now();
        let error = sp - y;
        let (dt, derivative) = match self.last {
            Some((t, e)) => {
                let dt = now.since(t).as_secs_f64();
                (dt, if dt > 0.0 { (error - e) / dt } else { 0.0 })
            }
            None => (0.0, 0.0),
        };
        self.last = Some((now, error));
        let unclamped =
            self.p.kp * error + self.p.ki * (self.integral + error * dt) + self.p.kd * derivative;
        // Integrate only while the output is not saturated (anti-windup).
        if unclamped.abs() < self.p.limit {
            self.integral += error * dt;
        }
        let value = unclamped.clamp(-self.p.limit, self.p.limit);
        self.force.publish(Scalar {
            value,
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.integral = 0.0;
        self.last = None;
        self.measurement.clear();
    }
}
