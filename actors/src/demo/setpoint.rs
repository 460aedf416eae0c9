//! A square-wave set-point.

use runtime_core::message::Scalar;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

/// Parameters of [`Setpoint`].
#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SetpointParams {
    /// Half the peak-to-peak swing, in metres.
    #[serde(default = "one")]
    pub amplitude: f64,
    /// Period of the square wave, in seconds.
    #[serde(default = "four")]
    pub period_s: f64,
    /// Centre of the swing, in metres.
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}
fn four() -> f64 {
    4.0
}

impl Params for SetpointParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("period_s", self.period_s)?;
        if !self.amplitude.is_finite() || !self.offset.is_finite() {
            return Err(ParamError::new(
                "amplitude",
                "amplitude and offset must be finite",
            ));
        }
        Ok(())
    }
}

/// Publishes `offset ± amplitude`, switching every half period.
pub struct Setpoint {
    params: SetpointParams,
    out: Output<Scalar>,
}

impl Actor for Setpoint {
    type Params = SetpointParams;
    const PORTS: &'static [PortSpec] =
        &[PortSpec::output::<Scalar>("setpoint", "the set-point, m")];

    fn build(params: SetpointParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            out: ports.output("setpoint")?,
            params,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let phase = (ctx.now().as_secs_f64() / self.params.period_s).fract();
        let sign = if phase < 0.5 { 1.0 } else { -1.0 };
        let value = self.params.offset + sign * self.params.amplitude;
        self.out.publish(Scalar {
            value,
            ..Default::default()
        })?;
        Ok(())
    }
}
