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
//! activations cached when the operator is built; `Jᵀ u` is the gradient of `Σ μ · u` with `u`
//! held constant, pulled back through the same layers: `∂W = δᵀ h`, `∂b = Σ δ`,
//! `δ ← (δ W) ⊙ φ'(z)` ([`super::linearised`]). SB2 adds `cg_damping · v`, and so does
//! [`FisherOperator::apply`].

use nalgebra::DVector;

use super::RlError;
use super::gaussian::GaussianPolicy;
use super::linearised::Linearised;
use crate::nn::MlpSpec;

/// `v ↦ (F + damping·I) v` at the policy's parameters when built, over a set of states.
pub struct FisherOperator {
    net: Linearised,
    /// σ⁻² per action dimension.
    inv_var: Vec<f64>,
    damping: f64,
}

impl FisherOperator {
    /// The operator of `policy` at its current parameters over the states `obs` (rows of
    /// `obs_dim` values), with `damping` added.
    pub fn new(policy: &GaussianPolicy, obs: &[f32], damping: f64) -> Result<Self, RlError> {
        Self::at(policy.spec(), policy.flat()?.as_slice(), obs, damping)
    }

    /// The operator of the policy `spec` at the flat parameters `theta` (the mean network's,
    /// then log σ) over the states `obs`, with `damping` added.
    pub fn at(spec: &MlpSpec, theta: &[f64], obs: &[f32], damping: f64) -> Result<Self, RlError> {
        let net = Linearised::at(spec, theta, obs)?;
        let expected = net.params() + spec.output();
        if theta.len() != expected {
            return Err(RlError::Length {
                what: "flat policy parameters",
                expected,
                got: theta.len(),
            });
        }
        let inv_var = theta[net.params()..]
            .iter()
            .map(|ls| (-2.0 * ls).exp())
            .collect();
        Ok(Self {
            net,
            inv_var,
            damping,
        })
    }

    /// States the product averages over.
    pub fn states(&self) -> usize {
        self.net.states()
    }

    /// `(F + damping·I) v` for a flat vector `v` in the policy's parameter order.
    pub fn apply(&self, v: &DVector<f64>) -> Result<DVector<f64>, RlError> {
        let m = self.net.params();
        let expected = m + self.inv_var.len();
        if v.len() != expected {
            return Err(RlError::Length {
                what: "Fisher-vector product's vector",
                expected,
                got: v.len(),
            });
        }
        let v = v.as_slice();
        // u = diag(σ⁻²) J v / N; then Jᵀ u.
        let mut u = self.net.tangent(&v[..m]);
        let n = u.nrows() as f64;
        for mut row in u.row_iter_mut() {
            for (x, iv) in row.iter_mut().zip(&self.inv_var) {
                *x *= iv / n;
            }
        }
        let jtu = self.net.adjoint(u);
        let mut out = DVector::zeros(expected);
        out.rows_mut(0, m).copy_from_slice(&jtu);
        for k in m..expected {
            out[k] = 2.0 * v[k];
        }
        out.axpy(self.damping, &DVector::from_column_slice(v), 1.0);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Activation;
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
