//! TRPO's surrogate objective and the KL of a step, in closed form over a batch, in `f64`.
//!
//! For `π(a|s) = N(μ_θ(s), diag(σ²))` with log σ a free vector, over `N` transitions with
//! standardised advantages `Âᵢ`:
//! - the gain `L(θ) = (1/N) Σᵢ exp(log π_θ(aᵢ|sᵢ) − log π_old(aᵢ|sᵢ)) Âᵢ + c·H(θ)`, with the
//!   entropy `H = Σⱼ (log σⱼ + ½ (1 + ln 2π))` and `c` = `entcoeff`;
//! - its gradient at θ_old, where every ratio is 1: on the mean network
//!   `Jᵀ u` with `uᵢⱼ = Âᵢ (aᵢⱼ − μᵢⱼ) / (N σⱼ²)`, on log σⱼ `(1/N) Σᵢ Âᵢ ((aᵢⱼ − μᵢⱼ)²/σⱼ² − 1)
//!   + c`;
//! - the mean KL(π_old ‖ π_θ) = `(1/N) Σᵢ Σⱼ [log σⱼ − log σ_oldⱼ + (σ_oldⱼ² + (μ_oldᵢⱼ −
//!   μᵢⱼ)²) / (2σⱼ²) − ½]`.
//!
//! The tests check each against candle's autograd of the same expressions
//! ([`super::GaussianPolicy::log_prob`], [`super::GaussianPolicy::kl_from`]).

use nalgebra::{DMatrix, DVector};

use super::RlError;
use super::linearised::Linearised;
use crate::nn::MlpSpec;

/// `ln 2π`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The entropy of the diagonal Gaussian with `log_std`.
pub(crate) fn entropy(log_std: &[f64]) -> f64 {
    log_std.iter().map(|ls| ls + 0.5 * (1.0 + LN_2PI)).sum()
}

/// The surrogate of one batch, around the parameters it was collected with.
pub(crate) struct Surrogate<'a> {
    spec: &'a MlpSpec,
    obs: &'a [f32],
    act: &'a [f32],
    adv: &'a [f64],
    entcoeff: f64,
    old: Linearised,
    old_log_std: Vec<f64>,
}

impl<'a> Surrogate<'a> {
    /// The surrogate of `spec`'s policy at `theta_old` over `obs`, `act` (rows) and `adv`.
    pub(crate) fn new(
        spec: &'a MlpSpec,
        theta_old: &DVector<f64>,
        obs: &'a [f32],
        act: &'a [f32],
        adv: &'a [f64],
        entcoeff: f64,
    ) -> Result<Self, RlError> {
        let old = Linearised::at(spec, theta_old.as_slice(), obs)?;
        let a = spec.output();
        let expected = old.params() + a;
        if theta_old.len() != expected {
            return Err(RlError::Length {
                what: "flat policy parameters",
                expected,
                got: theta_old.len(),
            });
        }
        if act.len() != old.states() * a || adv.len() != old.states() {
            return Err(RlError::Length {
                what: "actions and advantages of the batch's states",
                expected: old.states() * (a + 1),
                got: act.len() + adv.len(),
            });
        }
        Ok(Self {
            spec,
            obs,
            act,
            adv,
            entcoeff,
            old_log_std: theta_old.as_slice()[old.params()..].to_vec(),
            old,
        })
    }

    /// The gain at θ_old and its gradient there, flat.
    pub(crate) fn gain_and_gradient(&self) -> (f64, DVector<f64>) {
        let (n, a) = (self.old.states(), self.spec.output());
        let inv_var: Vec<f64> = self
            .old_log_std
            .iter()
            .map(|ls| (-2.0 * ls).exp())
            .collect();
        let mu = self.old.mean();
        let mut u = DMatrix::zeros(n, a);
        let mut g_log_std = vec![self.entcoeff; a];
        for i in 0..n {
            let adv = self.adv[i] / n as f64;
            for j in 0..a {
                let d = f64::from(self.act[i * a + j]) - mu[(i, j)];
                u[(i, j)] = adv * d * inv_var[j];
                g_log_std[j] += adv * (d * d * inv_var[j] - 1.0);
            }
        }
        let mut g = self.old.adjoint(u);
        g.extend(g_log_std);
        let gain =
            self.adv.iter().sum::<f64>() / n as f64 + self.entcoeff * entropy(&self.old_log_std);
        (gain, DVector::from_vec(g))
    }

    /// The gain and the mean KL(π_old ‖ π_θ) at `theta`.
    pub(crate) fn gain_and_kl(&self, theta: &DVector<f64>) -> Result<(f64, f64), RlError> {
        let new = Linearised::at(self.spec, theta.as_slice(), self.obs)?;
        let log_std = &theta.as_slice()[new.params()..];
        let (n, a) = (new.states(), self.spec.output());
        let (mu_old, mu) = (self.old.mean(), new.mean());
        let var_old: Vec<f64> = self.old_log_std.iter().map(|ls| (2.0 * ls).exp()).collect();
        let var: Vec<f64> = log_std.iter().map(|ls| (2.0 * ls).exp()).collect();
        let log_ratio_std: f64 = log_std
            .iter()
            .zip(&self.old_log_std)
            .map(|(l, o)| l - o)
            .sum();
        let (mut gain, mut kl) = (0.0, 0.0);
        for i in 0..n {
            let mut log_ratio = -log_ratio_std;
            for j in 0..a {
                let act = f64::from(self.act[i * a + j]);
                let (d, d_old) = (act - mu[(i, j)], act - mu_old[(i, j)]);
                log_ratio += 0.5 * (d_old * d_old / var_old[j] - d * d / var[j]);
                let shift = mu_old[(i, j)] - mu[(i, j)];
                kl += (var_old[j] + shift * shift) / (2.0 * var[j]) - 0.5;
            }
            gain += log_ratio.exp() * self.adv[i];
        }
        let gain = gain / n as f64 + self.entcoeff * entropy(log_std);
        Ok((gain, kl / n as f64 + log_ratio_std))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Activation;
    use crate::rl::{GaussianPolicy, standard_normal};
    use candle_core::{Device, Tensor};
    use rand::SeedableRng;

    #[test]
    fn gain_gradient_and_kl_match_candles_autograd() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let spec = MlpSpec::new(3, &[6, 5], 2, Activation::Tanh);
        let policy = GaussianPolicy::new(&spec, &mut rng).expect("policy");
        let k = policy.num_params();
        let theta = DVector::from_fn(k, |_, _| 0.6 * standard_normal(&mut rng));
        policy.set_flat(&theta).expect("set");
        let theta = policy.flat().expect("flat (as f32 holds it)");
        let n = 9;
        let obs: Vec<f32> = (0..n * 3)
            .map(|_| standard_normal(&mut rng) as f32)
            .collect();
        let act: Vec<f32> = (0..n * 2)
            .map(|_| standard_normal(&mut rng) as f32)
            .collect();
        let adv: Vec<f64> = (0..n).map(|_| standard_normal(&mut rng)).collect();
        let entcoeff = 0.01;
        let s = Surrogate::new(&spec, &theta, &obs, &act, &adv, entcoeff).expect("surrogate");

        // candle: the same gain, differentiated by autograd.
        let dev = Device::Cpu;
        let obs_t = Tensor::from_slice(&obs, (n, 3), &dev).expect("obs");
        let act_t = Tensor::from_slice(&act, (n, 2), &dev).expect("act");
        let adv_t =
            Tensor::from_vec(adv.iter().map(|x| *x as f32).collect(), n, &dev).expect("adv");
        let old_mean = policy.mean(&obs_t).expect("mean").detach();
        let old_log_std = policy.log_std().copy().expect("copy").detach();
        let old_logp = crate::rl::gaussian::log_prob(&old_mean, &old_log_std, &act_t)
            .expect("logp")
            .detach();
        let candle_gain = |p: &GaussianPolicy| {
            let ratio = (p.log_prob(&obs_t, &act_t).expect("lp") - &old_logp)
                .expect("sub")
                .exp()
                .expect("exp");
            ((ratio * &adv_t).expect("mul").mean_all().expect("mean")
                + (p.entropy().expect("h") * entcoeff).expect("c"))
            .expect("gain")
        };
        let gain_t = candle_gain(&policy);
        let want_g = policy.flat_grad(&gain_t).expect("grad");
        let want_gain = f64::from(gain_t.to_scalar::<f32>().expect("scalar"));
        let (gain, g) = s.gain_and_gradient();
        assert!((gain - want_gain).abs() < 1e-5, "{gain} vs {want_gain}");
        let err = (&g - &want_g).amax() / want_g.amax();
        assert!(err < 1e-4, "gradient off by {err} of its largest value");
        assert!(want_g.amax() > 0.01, "a non-trivial gradient");

        // A step away: the gain and the KL against candle's at the same parameters.
        let step = DVector::from_fn(k, |_, _| 0.05 * standard_normal(&mut rng));
        let theta2 = &theta + step;
        policy.set_flat(&theta2).expect("set");
        let theta2 = policy.flat().expect("flat");
        let (gain2, kl2) = s.gain_and_kl(&theta2).expect("at θ");
        let want_gain2 = f64::from(candle_gain(&policy).to_scalar::<f32>().expect("gain"));
        let want_kl2 = f64::from(
            policy
                .kl_from(&old_mean, &old_log_std, &obs_t)
                .expect("kl")
                .to_scalar::<f32>()
                .expect("kl"),
        );
        assert!((gain2 - want_gain2).abs() < 1e-5, "{gain2} vs {want_gain2}");
        assert!(
            (kl2 - want_kl2).abs() < 1e-5 * (1.0 + want_kl2),
            "{kl2} vs {want_kl2}"
        );
        assert!(kl2 > 1e-4, "a step that moves the policy");
        // At θ_old the KL is zero and the gain the one the gradient was taken at.
        let (gain0, kl0) = s.gain_and_kl(&theta).expect("at θ_old");
        assert!((gain0 - gain).abs() < 1e-12 && kl0.abs() < 1e-12);
        // Batches whose sizes disagree are refused.
        assert!(Surrogate::new(&spec, &theta, &obs, &act[..4], &adv, 0.0).is_err());
    }
}
