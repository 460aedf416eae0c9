//! A stacked GRU with a linear head, fed a window of the last `l` observations (oldest first)
//! from zero state, PyTorch's `nn.GRU` semantics (gate order r, z, n; both biases):
//! `r = σ(W_ir x + b_ir + W_hr h + b_hr)`, `z = σ(W_iz x + b_iz + W_hz h + b_hz)`,
//! `n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))`, `h′ = (1 − z) ⊙ n + z ⊙ h`.
//!
//! Two forms of one network, reading and writing the same tensors (PyTorch's names for
//! `torch.nn.GRU` and `torch.nn.Linear`: `gru.weight_ih_l{k}` `[3h, in]`, `gru.weight_hh_l{k}`
//! `[3h, h]`, `gru.bias_ih_l{k}`, `gru.bias_hh_l{k}` `[3h]`, `head.weight` `[out, h]`,
//! `head.bias`), plus the [`Normalisation`] of inputs and outputs:
//! - [`GruNet`]: candle tensors and autograd, for training (behavioural cloning);
//! - [`GruInference`] (`inference.rs`): plain `f32` loops over preallocated buffers, for a
//!   policy's tick — no allocation after loading; a window's first `l − 1` steps can be
//!   computed ahead, so that a decision runs only its last step.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};

use super::train::{Trainable, VarStore};
use super::weights::{Affine, Normalisation, ScaleForm};

mod inference;

pub use inference::GruInference;

/// The sizes of a stacked GRU with a linear head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GruSpec {
    /// Values per input vector.
    pub input: usize,
    /// Units per layer.
    pub hidden: usize,
    /// Stacked layers.
    pub layers: usize,
    /// Values the head outputs.
    pub output: usize,
    /// Input vectors per window (the regressor length `l`).
    pub window: usize,
}

impl GruSpec {
    /// The network's tensor names and shapes (the normalisation's not included), in the order
    /// [`GruNet::new`] draws them.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let (i, h, l, o) = (self.input, self.hidden, self.layers, self.output);
        super::recurrent_shapes("gru", 3, [i, h, l, o])
    }
}

/// Where a value of one of the real types a robot uses goes into and comes out of a network
/// (`f32` inside).
pub trait Real: Copy {
    /// As the network's `f32`.
    fn to_f32(self) -> f32;
    /// From the network's `f32`.
    fn from_f32(v: f32) -> Self;
}

impl Real for f32 {
    fn to_f32(self) -> f32 {
        self
    }
    fn from_f32(v: f32) -> Self {
        v
    }
}

impl Real for f64 {
    fn to_f32(self) -> f32 {
        self as f32
    }
    fn from_f32(v: f32) -> Self {
        f64::from(v)
    }
}

/// The trainable network in candle.
pub struct GruNet {
    spec: GruSpec,
    store: VarStore,
    norm: Normalisation,
    /// `norm`'s offsets and scales as `[1, 1, in]` and `[1, out]` tensors.
    norm_tensors: [Tensor; 4],
}

/// `v` as a `shape` tensor.
fn tensor(v: &[f32], shape: &[usize]) -> candle_core::Result<Tensor> {
    Tensor::from_vec(v.to_vec(), shape, &Device::Cpu)
}

impl GruNet {
    /// Fresh weights, uniform in ±1/√hidden as PyTorch initialises them (in
    /// [`GruSpec::tensor_shapes`]' order), from `rng`, with the given normalisation.
    pub fn new(
        spec: &GruSpec,
        rng: &mut impl rand::Rng,
        norm: &Normalisation,
    ) -> candle_core::Result<Self> {
        let bound = 1.0 / (spec.hidden as f64).sqrt();
        let mut store = VarStore::new();
        for (name, shape) in spec.tensor_shapes() {
            store.add_uniform(&name, &shape, bound, rng)?;
        }
        let (i, o) = (spec.input, spec.output);
        let norm_tensors = [
            tensor(&norm.input.offset, &[1, 1, i])?,
            tensor(&norm.input.scale, &[1, 1, i])?,
            tensor(&norm.output.offset, &[1, o])?,
            tensor(&norm.output.scale, &[1, o])?,
        ];
        Ok(Self {
            spec: *spec,
            store,
            norm: norm.clone(),
            norm_tensors,
        })
    }

    /// The sizes.
    pub fn spec(&self) -> &GruSpec {
        &self.spec
    }

    /// The normalisation it was built with.
    pub fn normalisation(&self) -> &Normalisation {
        &self.norm
    }

    /// Normalised outputs for raw windows `x` of shape `[batch, l, input]`.
    pub fn forward_normalised(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let [offset, scale, ..] = &self.norm_tensors;
        let x = x.broadcast_sub(offset)?;
        let x = match self.norm.input.form {
            ScaleForm::Gain => x.broadcast_mul(scale)?,
            ScaleForm::Spread => x.broadcast_div(scale)?,
        };
        let (batch, steps, _) = x.dims3()?;
        let h_dim = self.spec.hidden;
        let mut inputs: Vec<Tensor> = (0..steps)
            .map(|t| x.narrow(1, t, 1)?.squeeze(1))
            .collect::<candle_core::Result<_>>()?;
        let mut h = Tensor::zeros((batch, h_dim), DType::F32, &Device::Cpu)?;
        for k in 0..self.spec.layers {
            let w_ih = self.store.get(&format!("gru.weight_ih_l{k}"))?.t()?;
            let w_hh = self.store.get(&format!("gru.weight_hh_l{k}"))?.t()?;
            let b_ih = self.store.get(&format!("gru.bias_ih_l{k}"))?;
            let b_hh = self.store.get(&format!("gru.bias_hh_l{k}"))?;
            h = Tensor::zeros((batch, h_dim), DType::F32, &Device::Cpu)?;
            let mut outputs = Vec::with_capacity(steps);
            for input in &inputs {
                let gi = input.matmul(&w_ih)?.broadcast_add(b_ih)?;
                let gh = h.matmul(&w_hh)?.broadcast_add(b_hh)?;
                let (gi, gh) = (gi.chunk(3, 1)?, gh.chunk(3, 1)?);
                let r = candle_nn::ops::sigmoid(&(&gi[0] + &gh[0])?)?;
                let z = candle_nn::ops::sigmoid(&(&gi[1] + &gh[1])?)?;
                let n = (&gi[2] + (r * &gh[2])?)?.tanh()?;
                h = ((&z * &h)? + ((z.ones_like()? - &z)? * n)?)?;
                outputs.push(h.clone());
            }
            inputs = outputs;
        }
        h.matmul(&self.store.get("head.weight")?.t()?)?
            .broadcast_add(self.store.get("head.bias")?)
    }

    /// Outputs in raw units for raw windows `x` `[batch, l, input]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let [.., offset, scale] = &self.norm_tensors;
        let y = self.forward_normalised(x)?;
        let y = match self.norm.output.form {
            ScaleForm::Gain => y.broadcast_div(scale)?,
            ScaleForm::Spread => y.broadcast_mul(scale)?,
        };
        y.broadcast_add(offset)
    }
}

impl Trainable for GruNet {
    fn store(&self) -> &VarStore {
        &self.store
    }

    /// The current weights and the normalisation (`norm.input_*`, `norm.output_*`) as named
    /// arrays.
    fn tensors(&self) -> candle_core::Result<HashMap<String, Vec<f32>>> {
        let mut t = self.store.snapshot()?;
        for (name, affine) in [("input", &self.norm.input), ("output", &self.norm.output)] {
            t.insert(format!("norm.{name}_offset"), affine.offset.clone());
            t.insert(format!("norm.{name}_scale"), affine.scale.clone());
        }
        Ok(t)
    }
}

/// The normalisation's tensor names and shapes for a GRU of `spec`: `norm.input_*` and
/// `norm.output_*`.
pub fn normalisation_shapes(spec: &GruSpec) -> Vec<(String, Vec<usize>)> {
    let mut v = Affine::tensor_shapes("input", spec.input).to_vec();
    v.extend(Affine::tensor_shapes("output", spec.output));
    v
}
