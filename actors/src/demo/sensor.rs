//! A position sensor: the true position plus seeded Gaussian noise.

use runtime_core::message::Scalar;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

/// Parameters of [`PositionSensor`].
#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PositionSensorParams {
    /// Standard deviation of the noise, m.
    #[serde(default = "default_noise")]
    pub noise_std: f64,
}

fn default_noise() -> f64 {
    0.005
}

impl Params for PositionSensorParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::non_negative("noise_std", self.noise_std)
    }
}

/// Measures the plant's position.
pub struct PositionSensor {
    noise_std: f64,
    truth: Input<Scalar>,
    out: Output<Scalar>,
}

impl Actor for PositionSensor {
    type Params = PositionSensorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Scalar>("truth", "true position, m"),
        PortSpec::output::<Scalar>("measurement", "measured position, m"),
    ];

    fn build(params: PositionSensorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            noise_std: params.noise_std,
            truth: ports.input("truth")?,
            out: ports.output("measurement")?,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Some(truth) = self.truth.recv() else {
            return Ok(());
        };
        if !truth.value.is_finite() {
            return Err(ActorError::failed("non-finite position refused"));
        }
        let value = truth.value + self.noise_std * ctx.gaussian();
        self.out.publish(Scalar {
            value,
            ..Default::default()
        })?;
        Ok(())
    }
}
