//! A trainer-like load: keeps a core busy with candle matrix products.
//!
//! Each tick multiplies matrices for `busy_ms` (of wall-clock time), the way a training step
//! keeps a core busy; with `busy_ms` close to the period it saturates its core. The realtime
//! bench runs it beside a 1 kHz policy to show that the policy's deadlines hold under load.

use std::time::{Duration, Instant};

use candle_core::{Device, Tensor};
use runtime_core::{Actor, ActorError, BuildError, Context, ParamError, Params, PortSpec, Ports};
use serde::Deserialize;

/// Parameters of [`Load`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LoadParams {
    /// Busy time per tick, ms.
    pub busy_ms: f64,
    /// Side of the square matrices multiplied.
    #[serde(default = "side")]
    pub size: usize,
}

fn side() -> usize {
    128
}

impl Params for LoadParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("busy_ms", self.busy_ms)?;
        if !(8..=2048).contains(&self.size) {
            return Err(ParamError::new("size", "expected 8..=2048"));
        }
        Ok(())
    }
}

/// The load; see the module docs.
pub struct Load {
    busy: Duration,
    a: Tensor,
    b: Tensor,
}

impl Actor for Load {
    type Params = LoadParams;
    const PORTS: &'static [PortSpec] = &[];

    fn build(p: LoadParams, _ports: &mut Ports) -> Result<Self, BuildError> {
        let make = |seed: f32| {
            Tensor::arange(0f32, (p.size * p.size) as f32, &Device::Cpu)
                .and_then(|t| t.affine(1e-6, f64::from(seed)))
                .and_then(|t| t.reshape((p.size, p.size)))
                .map_err(|e| BuildError::Invalid(e.to_string()))
        };
        Ok(Self {
            busy: Duration::from_secs_f64(p.busy_ms / 1000.0),
            a: make(0.5)?,
            b: make(-0.25)?,
        })
    }

    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        let started = Instant::now();
        while started.elapsed() < self.busy {
            let c = self
                .a
                .matmul(&self.b)
                .map_err(|e| ActorError::Source(Box::new(e)))?;
            std::hint::black_box(c);
        }
        Ok(())
    }
}
