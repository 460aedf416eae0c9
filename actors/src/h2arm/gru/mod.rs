//! The policy network: stacked GRU layers with a linear output, fed the regressor of the last
//! `l` errors (oldest first), as in the paper (eqs. 1–2).
//!
//! Two implementations of the same function:
//! - [`CandleGru`]: candle tensors and autograd, for training (behavioural cloning);
//! - [`GruInference`] (`inference.rs`): plain `f32` loops over preallocated buffers, for the
//!   policy's tick — no allocation after loading.
//!
//! Both read and write the same safetensors with PyTorch's names for `torch.nn.GRU` and
//! `torch.nn.Linear` (`gru.weight_ih_l{k}`, `gru.weight_hh_l{k}`, `gru.bias_ih_l{k}`,
//! `gru.bias_hh_l{k}`, `head.weight`, `head.bias`; gate order r, z, n), plus the normalisation
//! `norm.input_offset`, `norm.input_scale`, `norm.output_scale`, `norm.output_offset` (inputs are
//! standardised per axis: `(e − offset) · scale`). The file's metadata names the
//! model, its architecture and version.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};
use rand::RngExt;

use super::kinematics::MOTORS;

mod inference;

pub use inference::GruInference;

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

    /// Checks sizes (for parameter validation).
    pub fn check(&self) -> Result<(), String> {
        if self.name.is_empty()
            || !self
                .name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_')
        {
            return Err(format!(
                "model name `{}`: use letters, digits and `_`",
                self.name
            ));
        }
        if !(1..=8).contains(&self.layers)
            || !(1..=1024).contains(&self.hidden)
            || !(1..=16).contains(&self.regressor)
        {
            return Err(format!(
                "model `{}`: layers 1..=8, hidden 1..=1024, regressor 1..=16",
                self.name
            ));
        }
        Ok(())
    }

    /// Every tensor name and shape the weights file must hold.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let h = self.hidden;
        let mut v = Vec::new();
        for k in 0..self.layers {
            let input = if k == 0 { 3 } else { h };
            v.push((format!("gru.weight_ih_l{k}"), vec![3 * h, input]));
            v.push((format!("gru.weight_hh_l{k}"), vec![3 * h, h]));
            v.push((format!("gru.bias_ih_l{k}"), vec![3 * h]));
            v.push((format!("gru.bias_hh_l{k}"), vec![3 * h]));
        }
        v.push(("head.weight".into(), vec![self.output_dim(), h]));
        v.push(("head.bias".into(), vec![self.output_dim()]));
        v.push(("norm.input_offset".into(), vec![3]));
        v.push(("norm.input_scale".into(), vec![3]));
        v.push(("norm.output_scale".into(), vec![self.output_dim()]));
        v.push(("norm.output_offset".into(), vec![self.output_dim()]));
        v
    }
}

/// Why weights were refused.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// Not a readable safetensors file.
    #[error("not a safetensors file: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    /// Metadata missing or naming another model or architecture.
    #[error("weights are for {found}, expected {expected}")]
    Architecture {
        /// What the file says.
        found: String,
        /// What the model is.
        expected: String,
    },
    /// A tensor missing, of the wrong type or shape.
    #[error("tensor `{name}`: {problem}")]
    Tensor {
        /// The tensor.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// NaN or infinity in the weights.
    #[error("tensor `{0}` holds non-finite values")]
    NonFinite(String),
    /// The file could not be sealed for offering.
    #[error("sealing the weights: {0}")]
    Seal(String),
}

/// Weights as named `f32` arrays, checked against a spec.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// Name → values (row-major).
    pub tensors: HashMap<String, Vec<f32>>,
    /// The version in the metadata.
    pub version: u64,
}

impl Weights {
    /// Reads and checks a safetensors file for `spec`.
    pub fn from_safetensors(bytes: &[u8], spec: &ModelSpec) -> Result<Self, WeightsError> {
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)?;
        let st = safetensors::SafeTensors::deserialize(bytes)?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let found = format!(
            "model `{}` ({})",
            meta.get("model").map_or("?", String::as_str),
            meta.get("architecture").map_or("?", String::as_str)
        );
        if meta.get("model") != Some(&spec.name)
            || meta.get("architecture") != Some(&spec.architecture())
        {
            return Err(WeightsError::Architecture {
                found,
                expected: format!("model `{}` ({})", spec.name, spec.architecture()),
            });
        }
        let version = meta
            .get("version")
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let mut tensors = HashMap::new();
        for (name, shape) in spec.tensor_shapes() {
            let t = st.tensor(&name).map_err(|_| WeightsError::Tensor {
                name: name.clone(),
                problem: "missing".into(),
            })?;
            if t.dtype() != safetensors::Dtype::F32 {
                return Err(WeightsError::Tensor {
                    name,
                    problem: format!("dtype {:?}, expected F32", t.dtype()),
                });
            }
            if t.shape() != shape.as_slice() {
                return Err(WeightsError::Tensor {
                    name,
                    problem: format!("shape {:?}, expected {shape:?}", t.shape()),
                });
            }
            let values: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if !values.iter().all(|v| v.is_finite()) {
                return Err(WeightsError::NonFinite(name));
            }
            tensors.insert(name, values);
        }
        Ok(Self { tensors, version })
    }

    /// Writes a safetensors file for `spec` at `version`.
    pub fn to_safetensors(&self, spec: &ModelSpec) -> Result<Vec<u8>, WeightsError> {
        let shapes = spec.tensor_shapes();
        let mut views = Vec::new();
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = shapes
            .into_iter()
            .map(|(name, shape)| {
                let data = self
                    .tensors
                    .get(&name)
                    .map(|v| v.iter().flat_map(|f| f.to_le_bytes()).collect())
                    .unwrap_or_default();
                (name, shape, data)
            })
            .collect();
        for (name, shape, data) in &bytes {
            let view =
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)?;
            views.push((name.clone(), view));
        }
        let meta = HashMap::from([
            ("model".to_owned(), spec.name.clone()),
            ("architecture".to_owned(), spec.architecture()),
            ("version".to_owned(), self.version.to_string()),
        ]);
        let bytes = safetensors::serialize(views, Some(meta))?;
        // The digest the hot swap checks; sealing also rewrites the header with sorted keys
        // (`safetensors` writes the metadata in hash order), so equal weights give equal bytes
        // and a deterministic run the same trace digest.
        runtime_core::swap::seal(&bytes, None, None).map_err(|e| WeightsError::Seal(e.to_string()))
    }
}

/// How inputs and outputs are scaled around the network.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalisation {
    /// Subtracted from each input axis.
    pub input_offset: [f32; 3],
    /// Then multiplied with it.
    pub input_scale: [f32; 3],
    /// The network's outputs are multiplied with this...
    pub output_scale: Vec<f32>,
    /// ... and this is added.
    pub output_offset: Vec<f32>,
}

impl Normalisation {
    /// No scaling at all, for `outputs` outputs.
    pub fn identity(outputs: usize) -> Self {
        Self {
            input_offset: [0.0; 3],
            input_scale: [1.0; 3],
            output_scale: vec![1.0; outputs],
            output_offset: vec![0.0; outputs],
        }
    }
}

/// The trainable network in candle.
pub struct CandleGru {
    spec: ModelSpec,
    vars: Vec<(String, Var)>,
    fixed: HashMap<String, Tensor>,
}

fn sigmoid(t: &Tensor) -> candle_core::Result<Tensor> {
    candle_nn::ops::sigmoid(t)
}

impl CandleGru {
    /// Fresh weights, uniform in ±1/√hidden as PyTorch initialises them, from `rng`, with the
    /// given normalisation.
    pub fn new(
        spec: &ModelSpec,
        rng: &mut impl rand::Rng,
        norm: &Normalisation,
    ) -> candle_core::Result<Self> {
        let bound = 1.0 / (spec.hidden as f64).sqrt();
        let mut vars = Vec::new();
        let mut fixed = HashMap::new();
        for (name, shape) in spec.tensor_shapes() {
            let n: usize = shape.iter().product();
            let values: Vec<f32> = if name.starts_with("norm.") {
                match name.as_str() {
                    "norm.input_offset" => norm.input_offset.to_vec(),
                    "norm.input_scale" => norm.input_scale.to_vec(),
                    "norm.output_scale" => norm.output_scale.clone(),
                    _ => norm.output_offset.clone(),
                }
            } else {
                (0..n)
                    .map(|_| ((2.0 * rng.random::<f64>() - 1.0) * bound) as f32)
                    .collect()
            };
            let t = Tensor::from_vec(values, shape.as_slice(), &Device::Cpu)?;
            if name.starts_with("norm.") {
                fixed.insert(name, t);
            } else {
                vars.push((name, Var::from_tensor(&t)?));
            }
        }
        Ok(Self {
            spec: spec.clone(),
            vars,
            fixed,
        })
    }

    fn var(&self, name: &str) -> candle_core::Result<&Tensor> {
        self.vars
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_tensor())
            .ok_or_else(|| candle_core::Error::Msg(format!("no tensor {name}")))
    }

    /// The trainable variables.
    pub fn vars(&self) -> Vec<Var> {
        self.vars.iter().map(|(_, v)| v.clone()).collect()
    }

    /// Normalised outputs for regressors `x` of shape `[batch, l, 3]` (metres).
    pub fn forward_normalised(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let offset = self.fixed["norm.input_offset"].reshape((1, 1, 3))?;
        let scale = self.fixed["norm.input_scale"].reshape((1, 1, 3))?;
        let x = x.broadcast_sub(&offset)?.broadcast_mul(&scale)?;
        let (batch, steps, _) = x.dims3()?;
        let h_dim = self.spec.hidden;
        let mut inputs: Vec<Tensor> = (0..steps)
            .map(|t| x.narrow(1, t, 1)?.squeeze(1))
            .collect::<candle_core::Result<_>>()?;
        let mut h = Tensor::zeros((batch, h_dim), DType::F32, &Device::Cpu)?;
        for k in 0..self.spec.layers {
            let w_ih = self.var(&format!("gru.weight_ih_l{k}"))?.t()?;
            let w_hh = self.var(&format!("gru.weight_hh_l{k}"))?.t()?;
            let b_ih = self.var(&format!("gru.bias_ih_l{k}"))?;
            let b_hh = self.var(&format!("gru.bias_hh_l{k}"))?;
            h = Tensor::zeros((batch, h_dim), DType::F32, &Device::Cpu)?;
            let mut outputs = Vec::with_capacity(steps);
            for input in &inputs {
                let gi = input.matmul(&w_ih)?.broadcast_add(b_ih)?;
                let gh = h.matmul(&w_hh)?.broadcast_add(b_hh)?;
                let (gi, gh) = (gi.chunk(3, 1)?, gh.chunk(3, 1)?);
                let r = sigmoid(&(&gi[0] + &gh[0])?)?;
                let z = sigmoid(&(&gi[1] + &gh[1])?)?;
                let n = (&gi[2] + (r * &gh[2])?)?.tanh()?;
                h = ((&z * &h)? + ((z.ones_like()? - &z)? * n)?)?;
                outputs.push(h.clone());
            }
            inputs = outputs;
        }
        h.matmul(&self.var("head.weight")?.t()?)?
            .broadcast_add(self.var("head.bias")?)
    }

    /// Outputs in physical units for regressors `x` `[batch, l, 3]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let o = self.spec.output_dim();
        let y = self.forward_normalised(x)?;
        y.broadcast_mul(&self.fixed["norm.output_scale"].reshape((1, o))?)?
            .broadcast_add(&self.fixed["norm.output_offset"].reshape((1, o))?)
    }

    /// The current weights as plain arrays.
    pub fn weights(&self, version: u64) -> candle_core::Result<Weights> {
        let mut tensors = HashMap::new();
        for (name, v) in &self.vars {
            tensors.insert(name.clone(), v.as_tensor().flatten_all()?.to_vec1::<f32>()?);
        }
        for (name, t) in &self.fixed {
            tensors.insert(name.clone(), t.flatten_all()?.to_vec1::<f32>()?);
        }
        Ok(Weights { tensors, version })
    }

    /// Overwrites the trainable weights with `w` (to restore the best epoch).
    pub fn set_weights(&self, w: &Weights) -> candle_core::Result<()> {
        for (name, v) in &self.vars {
            if let Some(values) = w.tensors.get(name) {
                v.set(&Tensor::from_vec(values.clone(), v.shape(), &Device::Cpu)?)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A small model of `output` (2 × 8, l = 3), for this module's tests and `inference`'s.
    pub(super) fn spec(output: OutputKind) -> ModelSpec {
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
            input_offset: [0.003, 0.014, 0.064],
            input_scale: [17.7, 22.7, 22.6],
            output_scale: vec![0.032, 0.025, 0.022],
            output_offset: vec![-0.001, -0.009, -0.038],
        };
        let net = CandleGru::new(&spec, &mut rng, &norm).expect("net");
        let w = net.weights(7).expect("weights");
        let bytes = w.to_safetensors(&spec).expect("serialise");
        let read = Weights::from_safetensors(&bytes, &spec).expect("read");
        assert_eq!(read, w);
        assert_eq!(read.tensors["norm.input_scale"], norm.input_scale.to_vec());
        assert_eq!(read.tensors["norm.output_offset"], norm.output_offset);
        // The same weights always give the same bytes (metadata order is canonical).
        for _ in 0..8 {
            assert_eq!(w.to_safetensors(&spec).expect("serialise"), bytes);
        }
        // Truncated.
        assert!(matches!(
            Weights::from_safetensors(&bytes[..bytes.len() / 2], &spec),
            Err(WeightsError::Format(_))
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
        let bytes = bad.to_safetensors(&spec).expect("serialise");
        assert!(matches!(
            Weights::from_safetensors(&bytes, &spec),
            Err(WeightsError::NonFinite(_))
        ));
    }
}
