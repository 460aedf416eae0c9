//! The H₂Arm policy network: a stacked GRU with a linear output ([`crate::nn::gru`]), fed the
//! regressor of the last `l` errors (oldest first, metres), as in the paper (eqs. 1–2), and
//! putting out the Cartesian velocity η* (CDL) or the seven motor speeds u* (MDL).
//!
//! What is the H₂Arm's own here: the models' specs ([`ModelSpec`], the file's `model` and
//! `architecture` metadata), and the normalisation's convention: the errors are standardised
//! per axis with gains (`norm.input_*`: `(e − offset) · scale`), the outputs stored with their
//! spreads (`norm.output_*`: `y · scale + offset`). Training is [`super::bc`]; inference is
//! [`GruInference`].

use candle_core::Result as CandleResult;

use crate::nn::Trainable;
use crate::nn::gru::normalisation_shapes;
use crate::nn::{Affine, Architecture, GruSpec, Normalisation, ScaleForm, WeightsError};
pub use crate::nn::{GruInference, GruNet};

use super::kinematics::MOTORS;

/// Weights of one policy model.
pub type Weights = crate::nn::Weights<ModelSpec>;

/// What the network outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OutputKind {
    /// CDL: the Cartesian velocity η* (3), then IK + LLC.
    Cartesian,
    /// MDL: the 7 motor speeds u* directly.
    Motor,
}

/// One policy model of the study.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Its name (`cdl`, `mdl`, ...).
    pub name: String,
    /// GRU layers.
    pub layers: usize,
    /// Units per layer.
    pub hidden: usize,
    /// Regressor length `l`: how many past errors it sees.
    pub regressor: usize,
    /// What it outputs.
    pub output: OutputKind,
}

impl ModelSpec {
    /// Output dimension.
    pub fn output_dim(&self) -> usize {
        match self.output {
            OutputKind::Cartesian => 3,
            OutputKind::Motor => MOTORS,
        }
    }

    /// The architecture string stored with the weights, e.g. `gru-2x50-l3-cartesian`.
    pub fn architecture(&self) -> String {
        let out = match self.output {
            OutputKind::Cartesian => "cartesian",
            OutputKind::Motor => "motor",
        };
        format!(
            "gru-{}x{}-l{}-{out}",
            self.layers, self.hidden, self.regressor
        )
    }

    /// Checks the name and sizes (for parameter validation).
    pub fn check(&self) -> Result<(), SpecError> {
        if self.name.is_empty()
            || !self
                .name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_')
        {
            return Err(SpecError::Name(self.name.clone()));
        }
        if !(1..=8).contains(&self.layers)
            || !(1..=1024).contains(&self.hidden)
            || !(1..=16).contains(&self.regressor)
        {
            return Err(SpecError::Size(self.name.clone()));
        }
        Ok(())
    }

    /// The network's sizes: three inputs (the error), a window of `regressor` errors.
    pub fn gru(&self) -> GruSpec {
        GruSpec {
            input: 3,
            hidden: self.hidden,
            layers: self.layers,
            output: self.output_dim(),
            window: self.regressor,
        }
    }

    /// A fresh network for this model (uniform in ±1/√hidden, as PyTorch initialises it), with
    /// the given normalisation.
    pub fn network(&self, rng: &mut impl rand::Rng, norm: &Normalisation) -> CandleResult<GruNet> {
        GruNet::new(&self.gru(), rng, norm)
    }

    /// `net`'s current weights as this model's, at `version`.
    pub fn weights(&self, net: &GruNet, version: u64) -> CandleResult<Weights> {
        Ok(Weights {
            spec: self.clone(),
            tensors: net.tensors()?,
            version,
        })
    }
}

/// Why a policy model's name or sizes were refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    /// Empty, or a character outside letters, digits and `_` (the name is part of file names).
    #[error("model name `{0}`: use letters, digits and `_`")]
    Name(String),
    /// A size outside what the engine supports.
    #[error("model `{0}`: layers 1..=8, hidden 1..=1024, regressor 1..=16")]
    Size(String),
}

impl Architecture for ModelSpec {
    fn model(&self) -> String {
        self.name.clone()
    }

    fn architecture(&self) -> String {
        ModelSpec::architecture(self)
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let gru = self.gru();
        let mut v = gru.tensor_shapes();
        v.extend(normalisation_shapes(&gru));
        v
    }
}

/// The policy's engine for checked weights.
pub fn engine(w: &Weights) -> Result<GruInference, WeightsError> {
    let gru = w.spec.gru();
    let norm = Normalisation {
        input: w.affine("input", ScaleForm::Gain, gru.input)?,
        output: w.affine("output", ScaleForm::Spread, gru.output)?,
    };
    GruInference::new(&gru, &w.tensors, norm)
}

/// No scaling at all, for a model of `outputs` outputs.
pub fn identity(outputs: usize) -> Normalisation {
    Normalisation {
        input: Affine::identity(3, ScaleForm::Gain),
        output: Affine::identity(outputs, ScaleForm::Spread),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A small model of `output` (2 × 8, l = 3).
    fn spec(output: OutputKind) -> ModelSpec {
        ModelSpec {
            name: "m".into(),
            layers: 2,
            hidden: 8,
            regressor: 3,
            output,
        }
    }

    #[test]
    fn weights_round_trip_through_safetensors_and_bad_files_are_refused() {
        let spec = spec(OutputKind::Cartesian);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        // The normalisation (fitted on the training set) travels with the weights.
        let norm = Normalisation {
            input: Affine {
                offset: vec![0.003, 0.014, 0.064],
                scale: vec![17.7, 22.7, 22.6],
                form: ScaleForm::Gain,
            },
            output: Affine {
                offset: vec![-0.001, -0.009, -0.038],
                scale: vec![0.032, 0.025, 0.022],
                form: ScaleForm::Spread,
            },
        };
        let net = spec.network(&mut rng, &norm).expect("net");
        let w = spec.weights(&net, 7).expect("weights");
        let bytes = w.to_safetensors().expect("serialise");
        let read = Weights::from_safetensors(&bytes, &spec).expect("read");
        assert_eq!(read, w);
        assert_eq!(read.tensors["norm.input_scale"], norm.input.scale);
        assert_eq!(read.tensors["norm.output_offset"], norm.output.offset);
        assert_eq!(engine(&read).expect("engine").spec(), &spec.gru());
        // The same weights always give the same bytes (metadata order is canonical).
        for _ in 0..8 {
            assert_eq!(w.to_safetensors().expect("serialise"), bytes);
        }
        // Truncated.
        assert!(matches!(
            Weights::from_safetensors(&bytes[..bytes.len() / 2], &spec),
            Err(WeightsError::Tensor(
                crate::nn::TensorError::NotSafetensors(_)
            ))
        ));
        // Another architecture.
        let other = ModelSpec {
            hidden: 9,
            ..spec.clone()
        };
        assert!(matches!(
            Weights::from_safetensors(&bytes, &other),
            Err(WeightsError::Architecture { .. })
        ));
        // NaN inside.
        let mut bad = w.clone();
        bad.tensors.get_mut("head.bias").expect("bias")[0] = f32::NAN;
        let bytes = bad.to_safetensors().expect("serialise");
        assert!(matches!(
            Weights::from_safetensors(&bytes, &spec),
            Err(WeightsError::Tensor(
                crate::nn::TensorError::NonFinite { .. }
            ))
        ));
    }
}
