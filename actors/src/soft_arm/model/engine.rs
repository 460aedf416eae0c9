//! A forward model's inference: the next positions from a window of raw pressures and
//! positions, allocation-free after construction (the learned-model environment calls it
//! millions of times during TRPO, and a realtime actor ticks it as the simulated arm).

use crate::nn::{LstmInference, MlpInference, ShapeError, WeightsError};

use super::super::dataset::{TAU_DIM, X_DIM};
use super::{FULL_PAYLOAD_G, ModelKind, ModelSpec, Scaling, Weights, input_len, write_input};

enum Net {
    Ann(MlpInference),
    Lstm(LstmInference),
}

/// One forward model, ready to predict.
pub struct ForwardModel {
    spec: ModelSpec,
    scaling: Scaling,
    net: Net,
    tau: Vec<f32>,
    x: Vec<f32>,
    input: Vec<f32>,
    out: [f32; X_DIM],
}

impl ForwardModel {
    /// The engine for checked weights.
    pub fn new(w: &Weights) -> Result<Self, WeightsError> {
        let spec = w.spec.clone();
        spec.check()
            .map_err(|_| WeightsError::Spec("forward model sizes out of range"))?;
        let net = match spec.kind {
            ModelKind::Lstm => Net::Lstm(LstmInference::new(&spec.lstm(), &w.tensors)?),
            _ => Net::Ann(MlpInference::new(&crate::nn::Weights {
                spec: spec.mlp(),
                tensors: w.tensors.clone(),
                version: w.version,
            })?),
        };
        let s = spec.steps();
        Ok(Self {
            scaling: w.scaling()?,
            tau: vec![0.0; s * TAU_DIM],
            x: vec![0.0; s * X_DIM],
            input: vec![0.0; input_len(&spec)],
            out: [0.0; X_DIM],
            net,
            spec,
        })
    }

    /// Reads and checks a weights file for `spec`.
    pub fn from_safetensors(bytes: &[u8], spec: &ModelSpec) -> Result<Self, WeightsError> {
        Self::new(&Weights::from_safetensors(bytes, spec)?)
    }

    /// What it is.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Steps of the window it reads, `T + 1`.
    pub fn steps(&self) -> usize {
        self.spec.steps()
    }

    /// `x_{t+1} = [ee, mid]` (m) after the window of the last `T + 1` commanded pressures
    /// `taus` (kPa) and measured positions `xs` (m), oldest first, with `payload_g` at the tip.
    pub fn predict(
        &mut self,
        payload_g: f64,
        taus: &[[f64; TAU_DIM]],
        xs: &[[f64; X_DIM]],
    ) -> Result<[f64; X_DIM], ShapeError> {
        let s = self.spec.steps();
        for (got, expected) in [(taus.len(), s), (xs.len(), s)] {
            if got != expected {
                return Err(ShapeError::Input { expected, got });
            }
        }
        let sc = &self.scaling;
        for (k, (t, x)) in taus.iter().zip(xs).enumerate() {
            for i in 0..TAU_DIM {
                self.tau[k * TAU_DIM + i] = sc.tau.to_network(i, t[i] as f32);
            }
            for i in 0..X_DIM {
                self.x[k * X_DIM + i] = sc.x.to_network(i, x[i] as f32);
            }
        }
        let w = (payload_g / FULL_PAYLOAD_G) as f32;
        write_input(&self.spec, w, &self.tau, &self.x, &mut self.input);
        match &mut self.net {
            Net::Ann(m) => m.forward(&self.input, &mut self.out)?,
            Net::Lstm(l) => l.forward_sequence(&self.input, &mut self.out)?,
        }
        Ok(std::array::from_fn(|i| {
            f64::from(self.scaling.x.from_network(i, self.out[i]))
        }))
    }
}
