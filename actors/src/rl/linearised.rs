//! The policy's mean network `μ_θ(s)` evaluated in `f64` at a flat parameter vector over a
//! batch of states, keeping what its tangent (`J v`) and adjoint (`Jᵀ u`) passes need.
//!
//! TRPO's update is built on it: the surrogate's gradient is one adjoint pass at θ_old, each
//! Fisher-vector product a tangent and an adjoint pass, each line-search try a forward pass.
//! candle did these first; on a 13-64-64-6 network its per-operation cost, and libm's scalar
//! `tanhf` inside it, were most of an update's training step (docs/soft_arm.md's TRPO
//! benchmark). Written out over nalgebra matrices they are a few GEMMs each.
//!
//! The flat order is [`super::GaussianPolicy::flat`]'s: per layer its weight (`[out, in]`,
//! row-major) then its bias; log σ after the mean network, not read here.

use nalgebra::DMatrix;

use super::RlError;
use crate::nn::{Activation, MlpSpec};

/// One layer at θ over the states.
struct Layer {
    /// `[out, in]`.
    weight: DMatrix<f64>,
    /// The layer's input for every state, `[N, in]`.
    input: DMatrix<f64>,
    /// `φ'(z)` for every state, `[N, out]`; `None` for the linear output layer.
    slope: Option<DMatrix<f64>>,
}

/// `μ_θ` over a batch of states, linearised at θ (see the module docs).
pub(crate) struct Linearised {
    layers: Vec<Layer>,
    /// `μ_θ(sᵢ)`, `[N, act]`.
    mean: DMatrix<f64>,
    params: usize,
}

impl Linearised {
    /// The network `spec` at the flat parameters `theta` (the mean network's block first; any
    /// values after it are ignored) over `obs` (rows of `spec.input()` values, at least one).
    pub(crate) fn at(spec: &MlpSpec, theta: &[f64], obs: &[f32]) -> Result<Self, RlError> {
        let o = spec.input();
        let n = obs.len() / o;
        if n == 0 || obs.len() != n * o {
            return Err(RlError::Length {
                what: "states (whole observations, at least one)",
                expected: n.max(1) * o,
                got: obs.len(),
            });
        }
        let dims = spec.layers();
        let params: usize = dims.iter().map(|(i, out)| (i + 1) * out).sum();
        if theta.len() < params {
            return Err(RlError::Length {
                what: "the mean network's flat parameters",
                expected: params,
                got: theta.len(),
            });
        }
        let mut h = DMatrix::from_row_iterator(n, o, obs.iter().map(|x| f64::from(*x)));
        let mut layers = Vec::with_capacity(dims.len());
        let mut at = 0;
        for (k, (i, out)) in dims.iter().copied().enumerate() {
            let weight = DMatrix::from_row_slice(out, i, &theta[at..at + out * i]);
            at += out * i;
            let bias = &theta[at..at + out];
            at += out;
            let mut z = &h * weight.transpose();
            for mut row in z.row_iter_mut() {
                for (zc, b) in row.iter_mut().zip(bias) {
                    *zc += b;
                }
            }
            let (next, slope) = if k + 1 == dims.len() {
                (z, None)
            } else {
                let act = spec.activation;
                let hn = z.map(|x| activate(act, x));
                let slope = z.zip_map(&hn, |x, y| derivative(act, x, y));
                (hn, Some(slope))
            };
            layers.push(Layer {
                weight,
                input: std::mem::replace(&mut h, next),
                slope,
            });
        }
        Ok(Self {
            layers,
            mean: h,
            params,
        })
    }

    /// `μ_θ(sᵢ)` for every state, `[N, act]`.
    pub(crate) fn mean(&self) -> &DMatrix<f64> {
        &self.mean
    }

    /// States.
    pub(crate) fn states(&self) -> usize {
        self.mean.nrows()
    }

    /// The mean network's parameters.
    pub(crate) fn params(&self) -> usize {
        self.params
    }

    /// `J v`: the tangent of μ along `v` (the mean network's block of a flat vector; checked
    /// by the caller to be [`params`](Self::params) long), `[N, act]`.
    pub(crate) fn tangent(&self, v: &[f64]) -> DMatrix<f64> {
        let mut at = 0;
        let mut dh: Option<DMatrix<f64>> = None;
        for layer in &self.layers {
            let (out, i) = layer.weight.shape();
            let dw = DMatrix::from_row_slice(out, i, &v[at..at + out * i]);
            at += out * i;
            let db = &v[at..at + out];
            at += out;
            // dz = dW h + W dh + db, dh' = φ'(z) ⊙ dz.
            let mut dz = &layer.input * dw.transpose();
            if let Some(dh) = &dh {
                dz += dh * layer.weight.transpose();
            }
            for mut row in dz.row_iter_mut() {
                for (x, b) in row.iter_mut().zip(db) {
                    *x += b;
                }
            }
            dh = Some(match &layer.slope {
                Some(s) => dz.component_mul(s),
                None => dz,
            });
        }
        dh.unwrap_or_else(|| DMatrix::zeros(self.states(), 0))
    }

    /// `Jᵀ u`: the gradient of `Σᵢ μ(sᵢ) · uᵢ` over the mean network's parameters, for `u`
    /// `[N, act]` held constant.
    pub(crate) fn adjoint(&self, u: DMatrix<f64>) -> Vec<f64> {
        let mut grad = vec![0.0; self.params];
        let mut delta = u;
        let mut end = self.params;
        for (k, layer) in self.layers.iter().enumerate().rev() {
            let (out, i) = layer.weight.shape();
            let bias = end - out;
            let weight = bias - out * i;
            // ∂/∂W = δᵀ · input (row-major [out, in]), ∂/∂b = Σ rows of δ.
            let dw = delta.transpose() * &layer.input;
            for r in 0..out {
                for c in 0..i {
                    grad[weight + r * i + c] = dw[(r, c)];
                }
                grad[bias + r] = delta.column(r).sum();
            }
            end = weight;
            if k > 0 {
                delta = &delta * &layer.weight;
                if let Some(s) = &self.layers[k - 1].slope {
                    delta.component_mul_assign(s);
                }
            }
        }
        grad
    }
}

/// φ(x) in `f64`.
fn activate(act: Activation, x: f64) -> f64 {
    match act {
        Activation::Tanh => x.tanh(),
        Activation::Relu => x.max(0.0),
        Activation::Elu => {
            if x > 0.0 {
                x
            } else {
                x.exp_m1()
            }
        }
        Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
    }
}

/// φ'(x), given `y = φ(x)`.
fn derivative(act: Activation, x: f64, y: f64) -> f64 {
    match act {
        Activation::Tanh => 1.0 - y * y,
        Activation::Relu => f64::from(u8::from(x > 0.0)),
        Activation::Elu => {
            if x > 0.0 {
                1.0
            } else {
                y + 1.0
            }
        }
        Activation::Sigmoid => y * (1.0 - y),
    }
}
