//! The Fisher-vector product `F v` of a [`GaussianPolicy`] at its current parameters, in closed
//! form (candle has no second-order autodiff to take the Hessian of the KL).
//!
//! For `π(a|s) = N(μ_θ(s), diag(σ²))` with σ independent of the state, the Fisher matrix (the
//! Hessian of the mean KL(π_old‖π_θ) at θ = θ_old) over `N` states is block-diagonal:
//! - on the mean network's parameters, `(1/N) Σᵢ Jᵢᵀ diag(σ⁻²) Jᵢ` with `Jᵢ = ∂μ(sᵢ)/∂θ`;
//! - on log σ, `2·I` (the KL's `σ_old²/(2σ²)` term, differentiated twice in log σ);
//! - zero between them (their mixed derivative carries a factor `μ − μ_old`, zero at θ_old).
//!
//! `J v` is the tangent of μ along `v`, pushed forward through the layers by hand:
//! `dz = dW h + W dh + db`, `dh' = φ'(z) ⊙ dz` (for tanh `φ' = 1 − h'²`), in `f64` from
//! activations cached when the operator is built. `Jᵀ u` is the gradient of `Σ μ · u` with `u`
//! held constant, pulled back through the same cached layers: `∂W = δᵀ h`, `∂b = Σ δ`,
//! `δ ← (δ W) ⊙ φ'(z)` (candle's backward pass did this first; its per-operation cost was most
//! of an update's training step, see docs/soft_arm.md's TRPO benchmark). SB2 adds `cg_damping · v`, and so does
//! [`FisherOperator::apply`].

use nalgebra::{DMatrix, DVector};

use super::RlError;
use super::gaussian::GaussianPolicy;
use crate::nn::{Activation, Trainable};

/// One layer's part of the tangent pass.
struct Layer {
    /// `[out, in]`.
    weight: DMatrix<f64>,
    /// The layer's input for every state, `[N, in]`.
    input: DMatrix<f64>,
    /// `φ'(z)` for every state, `[N, out]`; `None` for the linear output layer.
    slope: Option<DMatrix<f64>>,
}

/// `v ↦ (F + damping·I) v` at the policy's parameters when built, over a set of states.
pub struct FisherOperator {
    layers: Vec<Layer>,
    /// σ⁻² per action dimension.
    inv_var: Vec<f64>,
    mean_params: usize,
    damping: f64,
}

impl FisherOperator {
    /// The operator of `policy` at its current parameters over the states `obs` (rows of
    /// `obs_dim` values), with `damping` added.
    pub fn new(policy: &GaussianPolicy, obs: &[f32], damping: f64) -> Result<Self, RlError> {
        let spec = policy.spec();
        let o = spec.input();
        let n = obs.len() / o;
        if n == 0 || obs.len() != n * o {
            return Err(RlError::Length {
                what: "Fisher states (whole observations, at least one)",
                expected: n.max(1) * o,
                got: obs.len(),
            });
        }
        let tensors = policy.mean_net().tensors()?;
        let dims = spec.layers();
        let mut h = DMatrix::from_row_iterator(n, o, obs.iter().map(|x| f64::from(*x)));
        let mut layers = Vec::with_capacity(dims.len());
        for (k, (i, out)) in dims.iter().copied().enumerate() {
            let w =
                crate::nn::weights::tensor(&tensors, &format!("net.{}.weight", 2 * k), i * out)?;
            let b = crate::nn::weights::tensor(&tensors, &format!("net.{}.bias", 2 * k), out)?;
            let weight = DMatrix::from_row_iterator(out, i, w.iter().map(|x| f64::from(*x)));
            let mut z = &h * weight.transpose();
            for mut row in z.row_iter_mut() {
                for (zc, bc) in row.iter_mut().zip(b) {
                    *zc += f64::from(*bc);
                }
            }
            let last = k + 1 == dims.len();
            let (next, slope) = if last {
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
        let inv_var = policy
            .log_std()
            .to_vec1::<f32>()?
            .into_iter()
            .map(|ls| (-2.0 * f64::from(ls)).exp())
            .collect();
        Ok(Self {
            layers,
            inv_var,
            mean_params: policy.num_mean_params(),
            damping,
        })
    }

    /// States the product averages over.
    pub fn states(&self) -> usize {
        self.layers.first().map_or(0, |l| l.input.nrows())
    }

    /// `(F + damping·I) v` for a flat vector `v` in the policy's parameter order.
    pub fn apply(&self, v: &DVector<f64>) -> Result<DVector<f64>, RlError> {
        let expected = self.mean_params + self.inv_var.len();
        if v.len() != expected {
            return Err(RlError::Length {
                what: "Fisher-vector product's vector",
                expected,
                got: v.len(),
            });
        }
        let v = v.as_slice();
        // J v: the tangent of μ along v, layer by layer.
        let mut at = 0;
        let mut dh: Option<DMatrix<f64>> = None;
        for layer in &self.layers {
            let (out, i) = layer.weight.shape();
            let dw = DMatrix::from_row_slice(out, i, &v[at..at + out * i]);
            at += out * i;
            let db = &v[at..at + out];
            at += out;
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
        let Some(dmu) = dh else {
            return Err(RlError::Length {
                what: "mean network layers",
                expected: 1,
                got: 0,
            });
        };
        // u = diag(σ⁻²) J v / N; then Jᵀ u, the gradient of Σ μ·u, back through the layers.
        let n = dmu.nrows();
        let mut delta = dmu;
        for mut row in delta.row_iter_mut() {
            for (x, iv) in row.iter_mut().zip(&self.inv_var) {
                *x *= iv / n as f64;
            }
        }
        let mut jtu = vec![0.0; self.mean_params];
        let mut end = self.mean_params;
        for (k, layer) in self.layers.iter().enumerate().rev() {
            let (out, i) = layer.weight.shape();
            let bias = end - out;
            let weight = bias - out * i;
            // ∂/∂W = δᵀ · input (row-major [out, in]), ∂/∂b = Σ rows of δ.
            let dw = delta.transpose() * &layer.input;
            for r in 0..out {
                for c in 0..i {
                    jtu[weight + r * i + c] = dw[(r, c)];
                }
                jtu[bias + r] = delta.column(r).sum();
            }
            end = weight;
            if k > 0 {
                let below = &self.layers[k - 1];
                delta = &delta * &layer.weight;
                if let Some(s) = &below.slope {
                    delta.component_mul_assign(s);
                }
            }
        }
        let mut fv = DVector::zeros(expected);
        fv.rows_mut(0, self.mean_params).copy_from_slice(&jtu);
        for k in self.mean_params..expected {
            fv[k] = 2.0 * v[k];
        }
        fv.axpy(self.damping, &DVector::from_column_slice(v), 1.0);
        Ok(fv)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::MlpSpec;
    use crate::rl::standard_normal;
    use candle_core::{Device, Tensor};
    use rand::SeedableRng;

    /// A small policy with O(1) weights and unequal σ, its states, and a random direction.
    fn setup(act: Activation) -> (GaussianPolicy, Vec<f32>, DVector<f64>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let spec = MlpSpec::new(3, &[5, 4], 2, act);
        let policy = GaussianPolicy::new(&spec, &mut rng).expect("policy");
        let n = policy.num_params();
        let mut theta = DVector::from_fn(n, |_, _| 0.7 * standard_normal(&mut rng));
        theta[n - 2] = 0.3;
        theta[n - 1] = -0.4;
        policy.set_flat(&theta).expect("set");
        let obs: Vec<f32> = (0..7 * 3)
            .map(|_| standard_normal(&mut rng) as f32)
            .collect();
        let v = DVector::from_fn(n, |_, _| standard_normal(&mut rng));
        (policy, obs, v)
    }

    /// The Hessian-vector product of the mean KL(π_old‖π_θ) at θ_old along `v`, by central
    /// differences of candle's gradient of the KL.
    fn kl_hessian_vector(policy: &GaussianPolicy, obs: &[f32], v: &DVector<f64>) -> DVector<f64> {
        let obs = Tensor::from_slice(obs, (obs.len() / 3, 3), &Device::Cpu).expect("obs");
        let theta = policy.flat().expect("flat");
        let old_mean = policy
            .mean(&obs)
            .expect("mean")
            .copy()
            .expect("copy")
            .detach();
        let old_log_std = policy.log_std().copy().expect("copy").detach();
        let grad_at = |eps: f64| {
            policy.set_flat(&(&theta + v * eps)).expect("set");
            let kl = policy.kl_from(&old_mean, &old_log_std, &obs).expect("kl");
            policy.flat_grad(&kl).expect("grad")
        };
        let eps = 1e-2;
        let hv = (grad_at(eps) - grad_at(-eps)) / (2.0 * eps);
        policy.set_flat(&theta).expect("restore");
        hv
    }

    #[test]
    fn fisher_vector_product_is_the_hessian_of_the_kl() {
        for act in [Activation::Tanh, Activation::Elu] {
            let (policy, obs, v) = setup(act);
            let fisher = FisherOperator::new(&policy, &obs, 0.0).expect("fisher");
            assert_eq!(fisher.states(), 7);
            let fv = fisher.apply(&v).expect("fv");
            let hv = kl_hessian_vector(&policy, &obs, &v);
            let m = policy.num_mean_params();
            // Each block separately, so that a wrong factor on either would show.
            let mean_err = (fv.rows(0, m) - hv.rows(0, m)).norm() / hv.rows(0, m).norm();
            assert!(mean_err < 1e-2, "{act:?}: mean block off by {mean_err}");
            assert!(hv.rows(0, m).norm() > 0.1, "a non-trivial mean block");
            let ls_err = (fv.rows(m, 2) - hv.rows(m, 2)).norm() / hv.rows(m, 2).norm();
            assert!(ls_err < 1e-2, "{act:?}: log σ block off by {ls_err}");
            // Fisher is positive semi-definite: vᵀFv ≥ 0, and here strictly.
            assert!(v.dot(&fv) > 0.0);
        }
    }

    #[test]
    fn damping_adds_a_multiple_of_the_vector_and_lengths_are_checked() {
        let (policy, obs, v) = setup(Activation::Tanh);
        let plain = FisherOperator::new(&policy, &obs, 0.0)
            .expect("fisher")
            .apply(&v)
            .expect("fv");
        let damped = FisherOperator::new(&policy, &obs, 0.01)
            .expect("fisher")
            .apply(&v)
            .expect("fv");
        assert!((damped - plain - &v * 0.01).amax() < 1e-9);
        let fisher = FisherOperator::new(&policy, &obs, 0.0).expect("fisher");
        let short = DVector::zeros(v.len() - 1);
        assert!(matches!(fisher.apply(&short), Err(RlError::Length { .. })));
        assert!(matches!(
            FisherOperator::new(&policy, &obs[..4], 0.0),
            Err(RlError::Length { .. })
        ));
    }
}
