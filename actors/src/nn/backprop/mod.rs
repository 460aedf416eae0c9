//! First-order training of the small networks without a tensor library: forward and backward
//! passes written out over row-major `f32` batches ([`MlpTrainer`], [`LstmTrainer`]), the
//! products by `matrixmultiply`'s single-threaded GEMM, and [`Adam`].
//!
//! Why not candle here: on networks this small its per-operation cost (tens of µs per op,
//! hundreds of ops per step) is the whole cost — the soft arm's quick study measured 3 ms per
//! optimiser step for a 2 × 64 MLP and 20 ms for a 1 × 32 LSTM over four steps, which put the
//! paper-sized Table I at hours. These trainers start from the tensors the candle networks
//! draw ([`crate::nn::MlpNet`], [`crate::nn::LstmNet`]: the same names, layouts and
//! initialisation), compute the same function and loss, and step with the same Adam as
//! candle's `AdamW` without weight decay; `tests.rs` checks their gradients against candle's
//! autograd and a step against candle's optimiser.

mod lstm;
mod mlp;
#[cfg(test)]
mod tests;

use std::collections::HashMap;
use std::ops::Range;

pub use lstm::LstmTrainer;
pub use mlp::MlpTrainer;

use super::weights::{WeightsError, tensor};

/// Every trainable value of a network in one flat vector, each tensor a named range of it.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    layout: Vec<(String, Vec<usize>, Range<usize>)>,
    /// The values, tensor after tensor in layout order.
    pub values: Vec<f32>,
}

impl Params {
    /// The tensors `shapes` names, read from `tensors` (each of its shape's size).
    pub fn from_tensors(
        shapes: &[(String, Vec<usize>)],
        tensors: &HashMap<String, Vec<f32>>,
    ) -> Result<Self, WeightsError> {
        let mut layout = Vec::with_capacity(shapes.len());
        let mut values = Vec::new();
        for (name, shape) in shapes {
            let len: usize = shape.iter().product();
            let t = tensor(tensors, name, len)?;
            let start = values.len();
            values.extend_from_slice(t);
            layout.push((name.clone(), shape.clone(), start..values.len()));
        }
        Ok(Self { layout, values })
    }

    /// The range of tensor `name`, if it is one of them.
    pub fn range(&self, name: &str) -> Option<Range<usize>> {
        self.layout
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, _, r)| r.clone())
    }

    /// Values in all.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The tensors by name (what a weights file holds).
    pub fn to_tensors(&self) -> HashMap<String, Vec<f32>> {
        self.layout
            .iter()
            .map(|(n, _, r)| (n.clone(), self.values[r.clone()].to_vec()))
            .collect()
    }
}

/// Adam as candle's `AdamW` computes it with weight decay 0: β₁ 0.9, β₂ 0.999, ε 10⁻⁸, bias
/// corrected, `θ ← θ − lr · m̂ / (√v̂ + ε)`.
#[derive(Clone, Debug)]
pub struct Adam {
    lr: f64,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl Adam {
    /// An optimiser for `len` values at step size `lr`.
    pub fn new(len: usize, lr: f64) -> Self {
        Self {
            lr,
            m: vec![0.0; len],
            v: vec![0.0; len],
            t: 0,
        }
    }

    /// The step size.
    pub fn learning_rate(&self) -> f64 {
        self.lr
    }

    /// Changes the step size (a schedule's cut).
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// One step of `values` down `grads` (both of the optimiser's length).
    pub fn step(&mut self, values: &mut [f32], grads: &[f32]) {
        self.t += 1;
        let (c1, c2) = (1.0 - BETA1.powi(self.t), 1.0 - BETA2.powi(self.t));
        let (b1, b2) = (BETA1 as f32, BETA2 as f32);
        let (lr, eps) = (self.lr as f32, EPS as f32);
        let (c1, c2) = (c1 as f32, c2 as f32);
        for (((x, g), m), v) in values
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = *m * b1 + *g * (1.0 - b1);
            *v = *v * b2 + *g * *g * (1.0 - b2);
            let (m_hat, v_hat) = (*m / c1, *v / c2);
            *x -= lr * m_hat / (v_hat.sqrt() + eps);
        }
    }
}

/// `C[m, n] = op(A)[m, k] · op(B)[k, n] + β C`, all row-major; `op(A)` is `A` stored `[m, k]`,
/// or `Aᵀ` of `A` stored `[k, m]` where `a_t` (likewise `B`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    a_t: bool,
    b: &[f32],
    b_t: bool,
    beta: f32,
    c: &mut [f32],
) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    let (rsa, csa) = if a_t {
        (1, m as isize)
    } else {
        (k as isize, 1)
    };
    let (rsb, csb) = if b_t {
        (1, k as isize)
    } else {
        (n as isize, 1)
    };
    // SAFETY: the strides address `m × k`, `k × n` and `m × n` elements within the slices,
    // whose lengths were checked above; `c` does not alias `a` or `b` (a `&mut` borrow).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Adds the column sums of `rows` (`[n, width]`) to `out` (`[width]`).
pub(crate) fn add_column_sums(rows: &[f32], width: usize, out: &mut [f32]) {
    for row in rows.chunks_exact(width) {
        for (o, r) in out.iter_mut().zip(row) {
            *o += r;
        }
    }
}

/// The mean squared error of `y` against `target` (over every value) and its gradient into
/// `grad`.
pub(crate) fn mse_grad(y: &[f32], target: &[f32], grad: &mut [f32]) -> f32 {
    let scale = 2.0 / y.len().max(1) as f32;
    let mut sum = 0.0f64;
    for ((g, p), t) in grad.iter_mut().zip(y).zip(target) {
        let d = p - t;
        sum += f64::from(d * d);
        *g = scale * d;
    }
    (sum / y.len().max(1) as f64) as f32
}
