//! Multilayer perceptrons: PyTorch's `nn.Sequential` of `Linear` layers with one activation
//! between each two, none after the last (a policy's or a model's output is unbounded).
//!
//! For `sizes = [n₀, n₁, …, n_L]` the network is `L` linear layers `n_k → n_{k+1}`. Tensors are
//! PyTorch's names for a module whose attribute `net` is the `Sequential`: the linear layers sit
//! at the even indices and the activations (no parameters) between them, so layer `k` is
//! `net.{2k}.weight` `[n_{k+1}, n_k]` and `net.{2k}.bias` `[n_{k+1}]`.
//!
//! Three forms of one network:
//! - [`Mlp`]: batched inference over [`Dense`] layers, rows at a time, the caller's scratch
//!   buffers (MPPI evaluates a model tens of thousands of times per control step; an energy
//!   model scores its candidate actions in one batch);
//! - [`MlpInference`]: one input vector at a time over the same layers with buffers of its own,
//!   allocation-free, for a policy's tick;
//! - [`MlpNet`]: candle variables and autograd, for training; it writes the tensors the other
//!   two read.

use std::collections::HashMap;

use candle_core::{Tensor, Var};

use super::ShapeError;
use super::dense::{Dense, Rows, padded};
use super::kernels::Activation;
use super::train::{Trainable, VarStore};
use super::weights::{Architecture, Weights, WeightsError, tensor};

/// The layer sizes and activation of a perceptron.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpSpec {
    /// Input size, the hidden sizes, then the output size.
    pub sizes: Vec<usize>,
    /// The activation after every layer but the last.
    pub activation: Activation,
}

impl MlpSpec {
    /// `input → hidden… → output` with `activation` between layers.
    pub fn new(input: usize, hidden: &[usize], output: usize, activation: Activation) -> Self {
        let mut sizes = vec![input];
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        Self { sizes, activation }
    }

    /// Inputs.
    pub fn input(&self) -> usize {
        self.sizes.first().copied().unwrap_or(0)
    }

    /// Outputs.
    pub fn output(&self) -> usize {
        self.sizes.last().copied().unwrap_or(0)
    }

    /// `(in, out)` of each linear layer.
    pub fn layers(&self) -> Vec<(usize, usize)> {
        self.sizes.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// Every tensor name and shape under `prefix` (`net` for PyTorch's `self.net`).
    pub fn tensor_shapes_under(&self, prefix: &str) -> Vec<(String, Vec<usize>)> {
        self.layers()
            .iter()
            .enumerate()
            .flat_map(|(k, (i, o))| {
                [
                    (format!("{prefix}.{}.weight", 2 * k), vec![*o, *i]),
                    (format!("{prefix}.{}.bias", 2 * k), vec![*o]),
                ]
            })
            .collect()
    }

    /// Multiply–adds of one evaluation.
    pub fn macs(&self) -> usize {
        self.layers().iter().map(|(i, o)| i * o).sum()
    }

    /// Refuses sizes that make no network.
    pub fn check(&self) -> Result<(), WeightsError> {
        WeightsError::require(
            self.sizes.len() >= 2,
            "an MLP needs at least an input and an output size",
        )?;
        WeightsError::require(
            !self.sizes.contains(&0),
            "MLP layer sizes must be at least 1",
        )
    }
}

impl Architecture for MlpSpec {
    fn model(&self) -> String {
        "mlp".into()
    }

    fn architecture(&self) -> String {
        let sizes: Vec<String> = self.sizes.iter().map(usize::to_string).collect();
        format!("mlp-{}-{}", sizes.join("x"), self.activation.name())
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        self.tensor_shapes_under("net")
    }
}

/// A perceptron for batched inference (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// Its sizes and activation.
    pub spec: MlpSpec,
    /// The layers, first to last.
    pub layers: Vec<Dense>,
}

impl Mlp {
    /// From named tensors (`prefix.{2k}.weight|bias`, row-major).
    pub fn from_tensors(
        tensors: &HashMap<String, Vec<f32>>,
        prefix: &str,
        spec: &MlpSpec,
    ) -> Result<Self, WeightsError> {
        spec.check()?;
        let mut layers = Vec::new();
        for (k, (i, o)) in spec.layers().into_iter().enumerate() {
            let w = tensor(tensors, &format!("{prefix}.{}.weight", 2 * k), i * o)?;
            let b = tensor(tensors, &format!("{prefix}.{}.bias", 2 * k), o)?;
            layers.push(Dense::from_torch(w, b, i, o, padded(o)));
        }
        Ok(Self {
            spec: spec.clone(),
            layers,
        })
    }

    /// Widest padded layer output (the scratch each of two ping-pong buffers needs per row).
    pub fn widest(&self) -> usize {
        self.layers.iter().map(|l| l.output).max().unwrap_or(0)
    }

    /// Evaluates `rows` (`input` values each; their bias, where given, replaces the first
    /// layer's) into `out` (`padded(output)` values per row), with `a`, `b` scratch of
    /// `rows.count × widest()` each.
    pub fn forward(&self, rows: Rows<'_>, a: &mut [f32], b: &mut [f32], out: &mut [f32]) {
        let last = self.layers.len() - 1;
        let act = Some(self.spec.activation);
        let count = rows.count;
        // Layer k > 0 reads what layer k − 1 wrote (`a` after even layers, `b` after odd ones),
        // rows of that layer's padded outputs.
        let mut stride = 0;
        for (k, layer) in self.layers.iter().enumerate() {
            let n = layer.output;
            match k {
                0 if k == last => layer.forward(rows, None, &mut out[..count * n]),
                0 => layer.forward(rows, act, &mut a[..count * n]),
                _ if k == last => {
                    let src: &[f32] = if k % 2 == 1 { a } else { b };
                    layer.forward(Rows::new(count, src, stride), None, &mut out[..count * n]);
                }
                _ if k % 2 == 1 => {
                    layer.forward(Rows::new(count, a, stride), act, &mut b[..count * n])
                }
                _ => layer.forward(Rows::new(count, b, stride), act, &mut a[..count * n]),
            }
            stride = n;
        }
    }
}

/// One input vector at a time through an [`Mlp`], with its own buffers: no allocation after
/// construction.
pub struct MlpInference {
    mlp: Mlp,
    a: Vec<f32>,
    b: Vec<f32>,
    out: Vec<f32>,
}

impl MlpInference {
    /// The engine for checked weights.
    pub fn new(weights: &Weights<MlpSpec>) -> Result<Self, WeightsError> {
        let mlp = Mlp::from_tensors(&weights.tensors, "net", &weights.spec)?;
        let widest = mlp.widest();
        let out = padded(weights.spec.output());
        Ok(Self {
            mlp,
            a: vec![0.0; widest],
            b: vec![0.0; widest],
            out: vec![0.0; out],
        })
    }

    /// Reads and checks the weights for `spec` from safetensors `bytes` as PyTorch writes them
    /// (other tensors in the file are ignored).
    pub fn from_safetensors(bytes: &[u8], spec: &MlpSpec) -> Result<Self, WeightsError> {
        spec.check()?;
        Self::new(&Weights::from_pytorch(bytes, spec)?)
    }

    /// The sizes this engine runs.
    pub fn spec(&self) -> &MlpSpec {
        &self.mlp.spec
    }

    /// Writes the network's output for input `x` (`sizes[0]` values) into `out` (the last
    /// size's values).
    pub fn forward(&mut self, x: &[f32], out: &mut [f32]) -> Result<(), ShapeError> {
        let (n_in, n_out) = (self.mlp.spec.input(), self.mlp.spec.output());
        if x.len() != n_in {
            return Err(ShapeError::Input {
                expected: n_in,
                got: x.len(),
            });
        }
        if out.len() != n_out {
            return Err(ShapeError::Output {
                expected: n_out,
                got: out.len(),
            });
        }
        self.mlp.forward(
            Rows::new(1, x, n_in),
            &mut self.a,
            &mut self.b,
            &mut self.out,
        );
        out.copy_from_slice(&self.out[..n_out]);
        Ok(())
    }
}

/// The trainable perceptron in candle: the same function as [`Mlp`], with autograd.
pub struct MlpNet {
    store: VarStore,
    /// `(weight, bias)` per layer, PyTorch layout.
    layers: Vec<(Var, Var)>,
    spec: MlpSpec,
}

impl MlpNet {
    /// Fresh weights, uniform in ±1/√fan_in as PyTorch's `nn.Linear` initialises them (each
    /// layer's weight, then its bias); the last layer's scaled by `last_scale` (a small first
    /// flow for an ODE's field).
    pub fn new(
        spec: &MlpSpec,
        rng: &mut impl rand::Rng,
        last_scale: f64,
    ) -> candle_core::Result<Self> {
        let dims = spec.layers();
        let mut store = VarStore::new();
        let mut layers = Vec::new();
        for (k, (i, o)) in dims.iter().enumerate() {
            let bound =
                1.0 / (*i as f64).sqrt() * if k + 1 == dims.len() { last_scale } else { 1.0 };
            let w = store.add_uniform(&format!("net.{}.weight", 2 * k), &[*o, *i], bound, rng)?;
            let b = store.add_uniform(&format!("net.{}.bias", 2 * k), &[*o], bound, rng)?;
            layers.push((w, b));
        }
        Ok(Self {
            store,
            layers,
            spec: spec.clone(),
        })
    }

    /// `x` `[batch, input]` → `[batch, output]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let last = self.layers.len() - 1;
        let mut h = x.clone();
        for (k, (w, b)) in self.layers.iter().enumerate() {
            h = h
                .matmul(&w.as_tensor().t()?)?
                .broadcast_add(b.as_tensor())?;
            if k < last {
                h = self.spec.activation.candle(&h)?;
            }
        }
        Ok(h)
    }

    /// Its sizes and activation.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }
}

impl Trainable for MlpNet {
    fn store(&self) -> &VarStore {
        &self.store
    }
}

#[cfg(test)]
mod tests;
