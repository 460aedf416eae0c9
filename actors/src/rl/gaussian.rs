//! The diagonal-Gaussian policy `a ~ N(μ_θ(s), diag(σ²))`: a perceptron for the mean and a
//! state-independent log σ, as SB2's `DiagGaussianProbabilityDistribution` over an MLP.
//!
//! Two forms of one policy, like the layers of [`crate::nn`]: [`GaussianPolicy`] holds the
//! candle variables (log-probabilities, the KL, the flat parameter vector TRPO steps in), and
//! [`PolicySampler`] the batched `f32` engine the rollouts draw actions from, built from the
//! current weights once per batch. [`GaussianPolicySpec`] is the weights file: the mean
//! network's tensors under PyTorch's names plus `log_std`, so a realtime actor reads it with
//! [`crate::nn::MlpInference::from_safetensors`] (which ignores the extra tensor) and acts on
//! the mean.

use std::collections::HashMap;

use candle_core::{D, DType, Device, Tensor, Var};
use nalgebra::DVector;
use rand::{RngExt, SeedableRng};

use super::RlError;
use super::init::orthogonal_mlp;
use crate::nn::dense::{Rows, padded};
use crate::nn::{Architecture, Mlp, MlpNet, MlpSpec, Trainable, Weights};

/// ln(2π).
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The policy's weights file: the mean network `net.*` and `log_std` `[act_dim]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GaussianPolicySpec {
    /// The mean network.
    pub mean: MlpSpec,
}

impl Architecture for GaussianPolicySpec {
    fn model(&self) -> String {
        "gaussian-policy".into()
    }

    fn architecture(&self) -> String {
        format!("gaussian-{}", self.mean.architecture())
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut shapes = self.mean.tensor_shapes_under("net");
        shapes.push(("log_std".into(), vec![self.mean.output()]));
        shapes
    }
}

/// The trainable policy in candle (see the module docs).
pub struct GaussianPolicy {
    mean: MlpNet,
    log_std: Var,
}

impl GaussianPolicy {
    /// A fresh policy for `spec` (observation → action mean) as SB2 starts one: orthogonal
    /// weights, gain √2 in the hidden layers and 0.01 in the mean head, zero biases, log σ 0.
    pub fn new<R: rand::Rng>(spec: &MlpSpec, rng: &mut R) -> Result<Self, RlError> {
        spec.check()?;
        let mean = MlpNet::new(spec, rng, 1.0)?;
        orthogonal_mlp(&mean, std::f64::consts::SQRT_2, 0.01, rng)?;
        let log_std = Var::zeros(spec.output(), DType::F32, &Device::Cpu)?;
        Ok(Self { mean, log_std })
    }

    /// The policy a weights file holds.
    pub fn from_weights(weights: &Weights<GaussianPolicySpec>) -> Result<Self, RlError> {
        let spec = &weights.spec.mean;
        spec.check()?;
        // The draw is overwritten at once: every tensor is in the checked file.
        let mean = MlpNet::new(spec, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0), 1.0)?;
        mean.set_tensors(&weights.tensors)?;
        let log_std = weights.tensor("log_std", spec.output())?;
        let log_std = Var::from_tensor(&Tensor::new(log_std, &Device::Cpu)?)?;
        Ok(Self { mean, log_std })
    }

    /// The weights file of the current policy (version 0; the caller sets one to offer it).
    pub fn to_weights(&self) -> Result<Weights<GaussianPolicySpec>, RlError> {
        let mut tensors = self.mean.tensors()?;
        tensors.insert("log_std".into(), self.log_std.as_tensor().to_vec1::<f32>()?);
        Ok(Weights {
            spec: GaussianPolicySpec {
                mean: self.spec().clone(),
            },
            tensors,
            version: 0,
        })
    }

    /// The mean network's sizes.
    pub fn spec(&self) -> &MlpSpec {
        self.mean.spec()
    }

    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.spec().input()
    }

    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.spec().output()
    }

    /// The mean network.
    pub fn mean_net(&self) -> &MlpNet {
        &self.mean
    }

    /// log σ `[act_dim]`.
    pub fn log_std(&self) -> &Tensor {
        self.log_std.as_tensor()
    }

    /// μ(s) for `obs` `[n, obs_dim]` → `[n, act_dim]`.
    pub fn mean(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        self.mean.forward(obs)
    }

    /// log π(a|s) of `act` `[n, act_dim]` at `obs` `[n, obs_dim]` → `[n]`.
    pub fn log_prob(&self, obs: &Tensor, act: &Tensor) -> candle_core::Result<Tensor> {
        log_prob(&self.mean(obs)?, self.log_std(), act)
    }

    /// The mean over `obs`' rows of KL(π_old ‖ π), π_old given by its means `old_mean`
    /// `[n, act_dim]` and `old_log_std` `[act_dim]` (held constant): a scalar.
    pub fn kl_from(
        &self,
        old_mean: &Tensor,
        old_log_std: &Tensor,
        obs: &Tensor,
    ) -> candle_core::Result<Tensor> {
        // Σⱼ [ln σⱼ − ln σ_oldⱼ + (σ_oldⱼ² + (μ_oldⱼ − μⱼ)²) / (2σⱼ²) − ½].
        let log_std = self.log_std();
        let var2 = ((log_std * 2.0)?.exp()? * 2.0)?;
        let old_var = (old_log_std * 2.0)?.exp()?;
        let quad = (old_mean - self.mean(obs)?)?
            .sqr()?
            .broadcast_add(&old_var)?
            .broadcast_div(&var2)?
            .sum(D::Minus1)?
            .mean_all()?;
        let logs = (log_std - old_log_std)?.sum_all()?;
        (quad + logs)? - 0.5 * self.act_dim() as f64
    }

    /// The entropy of π(·|s) (the same at every state): a scalar.
    pub fn entropy(&self) -> candle_core::Result<Tensor> {
        let per_dim = 0.5 * (LN_2PI + 1.0);
        self.log_std().sum_all()? + per_dim * self.act_dim() as f64
    }

    /// Every trainable variable in the flat vector's order: the mean network's layers
    /// (`net.0.weight`, `net.0.bias`, `net.2.weight`, …), then log σ.
    pub fn vars(&self) -> Vec<Var> {
        let mut vars = self.mean.vars();
        vars.push(self.log_std.clone());
        vars
    }

    /// Parameters in the flat vector.
    pub fn num_params(&self) -> usize {
        self.vars().iter().map(|v| v.elem_count()).sum()
    }

    /// The mean network's parameters, the flat vector's first block.
    pub fn num_mean_params(&self) -> usize {
        self.num_params() - self.act_dim()
    }

    /// All parameters as one vector (see [`vars`](Self::vars) for the order).
    pub fn flat(&self) -> Result<DVector<f64>, RlError> {
        let mut flat = Vec::with_capacity(self.num_params());
        for v in self.vars() {
            let values = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            flat.extend(values.into_iter().map(f64::from));
        }
        Ok(DVector::from_vec(flat))
    }

    /// Overwrites all parameters from one vector; a vector of another length is refused
    /// before anything is written.
    pub fn set_flat(&self, theta: &DVector<f64>) -> Result<(), RlError> {
        let expected = self.num_params();
        if theta.len() != expected {
            return Err(RlError::Length {
                what: "flat policy parameters",
                expected,
                got: theta.len(),
            });
        }
        let mut at = 0;
        for v in self.vars() {
            let n = v.elem_count();
            let values: Vec<f32> = theta.as_slice()[at..at + n]
                .iter()
                .map(|x| *x as f32)
                .collect();
            v.set(&Tensor::from_vec(values, v.shape(), &Device::Cpu)?)?;
            at += n;
        }
        Ok(())
    }

    /// The gradient of the scalar `loss` with respect to all parameters, flat (zeros where
    /// `loss` does not depend on a variable).
    pub fn flat_grad(&self, loss: &Tensor) -> Result<DVector<f64>, RlError> {
        flat_grad(&self.vars(), loss)
    }

    /// The rollout engine for the current weights.
    pub fn sampler(&self) -> Result<PolicySampler, RlError> {
        PolicySampler::new(&self.mean.tensors()?, self.spec(), self.log_std())
    }
}

/// log N(act; mean, diag(exp(log_std)²)) per row: `mean`, `act` `[n, a]`, `log_std` `[a]`.
pub(crate) fn log_prob(
    mean: &Tensor,
    log_std: &Tensor,
    act: &Tensor,
) -> candle_core::Result<Tensor> {
    let a = log_std.elem_count() as f64;
    let z = act.sub(mean)?.broadcast_div(&log_std.exp()?)?;
    let quad = (z.sqr()?.sum(D::Minus1)? * -0.5)?;
    quad.broadcast_sub(&log_std.sum_all()?)? - 0.5 * a * LN_2PI
}

/// The flat gradient of `loss` over `vars`, in their order.
pub(crate) fn flat_grad(vars: &[Var], loss: &Tensor) -> Result<DVector<f64>, RlError> {
    let grads = loss.backward()?;
    let mut flat = Vec::new();
    for v in vars {
        match grads.get(v.as_tensor()) {
            Some(g) => flat.extend(
                g.flatten_all()?
                    .to_vec1::<f32>()?
                    .into_iter()
                    .map(f64::from),
            ),
            None => flat.extend(std::iter::repeat_n(0.0, v.elem_count())),
        }
    }
    Ok(DVector::from_vec(flat))
}

/// Draws actions for a batch of observations: the mean from the batched `f32` perceptron, plus
/// σ times standard normal noise (Box–Muller, in pairs, row-major). Its buffers grow to the
/// largest batch it has seen and are reused, so a rollout step allocates nothing.
pub struct PolicySampler {
    mean: Mlp,
    std: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    out: Vec<f32>,
}

impl PolicySampler {
    /// From the mean network's tensors and log σ.
    fn new(
        tensors: &HashMap<String, Vec<f32>>,
        spec: &MlpSpec,
        log_std: &Tensor,
    ) -> Result<Self, RlError> {
        let std = log_std
            .to_vec1::<f32>()?
            .into_iter()
            .map(f32::exp)
            .collect();
        Ok(Self {
            mean: Mlp::from_tensors(tensors, "net", spec)?,
            std,
            a: Vec::new(),
            b: Vec::new(),
            out: Vec::new(),
        })
    }

    /// Writes μ(s) of each row of `obs` into the matching row of `means`.
    pub fn mean(&mut self, obs: &[f32], means: &mut [f32]) -> Result<(), RlError> {
        let rows = self.forward(obs, means.len())?;
        let (a, stride) = (self.std.len(), padded(self.std.len()));
        for r in 0..rows {
            means[r * a..(r + 1) * a].copy_from_slice(&self.out[r * stride..r * stride + a]);
        }
        Ok(())
    }

    /// Writes an action drawn from π(·|s) for each row of `obs` into the matching row of
    /// `actions` (unclipped).
    pub fn sample<R: rand::Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        actions: &mut [f32],
        rng: &mut R,
    ) -> Result<(), RlError> {
        let rows = self.forward(obs, actions.len())?;
        let (a, stride) = (self.std.len(), padded(self.std.len()));
        fill_standard_normal(actions, rng);
        for r in 0..rows {
            let mean = &self.out[r * stride..r * stride + a];
            for ((x, m), s) in actions[r * a..(r + 1) * a]
                .iter_mut()
                .zip(mean)
                .zip(&self.std)
            {
                *x = m + s * *x;
            }
        }
        Ok(())
    }

    /// Runs the mean network over `obs`, checked against an output of `out_len` values;
    /// returns the rows.
    fn forward(&mut self, obs: &[f32], out_len: usize) -> Result<usize, RlError> {
        let (o, a) = (self.mean.spec.input(), self.std.len());
        let rows = out_len / a;
        if out_len != rows * a {
            return Err(RlError::Length {
                what: "actions (whole rows)",
                expected: rows * a,
                got: out_len,
            });
        }
        if obs.len() != rows * o {
            return Err(RlError::Length {
                what: "observations",
                expected: rows * o,
                got: obs.len(),
            });
        }
        let scratch = rows * self.mean.widest();
        if self.a.len() < scratch {
            self.a.resize(scratch, 0.0);
            self.b.resize(scratch, 0.0);
        }
        let out = rows * padded(a);
        if self.out.len() < out {
            self.out.resize(out, 0.0);
        }
        self.mean.forward(
            Rows::new(rows, obs, o),
            &mut self.a,
            &mut self.b,
            &mut self.out,
        );
        Ok(rows)
    }
}

/// Fills `out` with standard normal draws, two per Box–Muller pair.
fn fill_standard_normal<R: rand::Rng + ?Sized>(out: &mut [f32], rng: &mut R) {
    for pair in out.chunks_mut(2) {
        let u1 = 1.0 - rng.random::<f64>();
        let u2 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        pair[0] = (r * c) as f32;
        if let Some(second) = pair.get_mut(1) {
            *second = (r * s) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(seed: u64) -> GaussianPolicy {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let spec = MlpSpec::new(3, &[8, 8], 2, crate::nn::Activation::Tanh);
        GaussianPolicy::new(&spec, &mut rng).expect("policy")
    }

    #[test]
    fn log_prob_matches_the_closed_form_density() {
        let p = policy(1);
        let mut theta = p.flat().expect("flat");
        let n = theta.len();
        theta[n - 2] = 0.4;
        theta[n - 1] = -0.3;
        p.set_flat(&theta).expect("set");
        let obs = Tensor::new(&[[0.1f32, -0.5, 2.0], [1.0, 0.0, -1.0]], &Device::Cpu).expect("obs");
        let act = Tensor::new(&[[0.3f32, -1.0], [2.0, 0.5]], &Device::Cpu).expect("act");
        let got = p
            .log_prob(&obs, &act)
            .expect("logp")
            .to_vec1::<f32>()
            .expect("v");
        let mean = p.mean(&obs).expect("mean").to_vec2::<f32>().expect("m");
        let acts = act.to_vec2::<f32>().expect("a");
        for r in 0..2 {
            let mut want = 0.0f64;
            for (j, ls) in [0.4f64, -0.3].into_iter().enumerate() {
                let s = ls.exp();
                let z = (f64::from(acts[r][j]) - f64::from(mean[r][j])) / s;
                want += -0.5 * z * z - ls - 0.5 * LN_2PI;
            }
            assert!(
                (f64::from(got[r]) - want).abs() < 1e-5,
                "{} vs {want}",
                got[r]
            );
        }
        // KL of a policy from itself is 0; entropy of σ = (e^0.4, e^-0.3).
        let old = p.mean(&obs).expect("mean");
        let kl = p
            .kl_from(&old, &p.log_std().copy().expect("c"), &obs)
            .expect("kl");
        assert!(kl.to_scalar::<f32>().expect("kl").abs() < 1e-6);
        let h = p.entropy().expect("h").to_scalar::<f32>().expect("h");
        assert!((f64::from(h) - (0.1 + LN_2PI + 1.0)).abs() < 1e-5, "{h}");
    }

    #[test]
    fn kl_matches_the_closed_form_for_a_shifted_policy() {
        let p = policy(2);
        let obs = Tensor::new(&[[0.1f32, -0.5, 2.0]], &Device::Cpu).expect("obs");
        let mean = p.mean(&obs).expect("mean");
        // Old: mean shifted by (1, −2), log σ_old = (0.5, 0); new log σ = 0.
        let old_mean =
            (&mean + Tensor::new(&[[1.0f32, -2.0]], &Device::Cpu).expect("d")).expect("+");
        let old_ls = Tensor::new(&[0.5f32, 0.0], &Device::Cpu).expect("ls");
        let kl = p
            .kl_from(&old_mean, &old_ls, &obs)
            .expect("kl")
            .to_scalar::<f32>()
            .expect("kl");
        let e1: f64 = 1.0f64.exp();
        let want = (-0.5 + (e1 + 1.0) / 2.0 - 0.5) + (0.0 + (1.0 + 4.0) / 2.0 - 0.5);
        assert!((f64::from(kl) - want).abs() < 1e-5, "{kl} vs {want}");
    }

    #[test]
    fn flat_vectors_round_trip_and_a_wrong_length_is_refused() {
        let p = policy(3);
        let theta = p.flat().expect("flat");
        assert_eq!(theta.len(), (3 * 8 + 8) + (8 * 8 + 8) + (8 * 2 + 2) + 2);
        assert_eq!(p.num_mean_params() + 2, theta.len());
        let moved = theta.map(|x| x + 0.25);
        p.set_flat(&moved).expect("set");
        let back = p.flat().expect("flat");
        assert!((back - &moved).amax() < 1e-6);
        let short = DVector::zeros(theta.len() - 1);
        assert!(matches!(
            p.set_flat(&short),
            Err(RlError::Length { expected, got, .. }) if expected == theta.len() && got + 1 == expected
        ));
        assert!(
            (p.flat().expect("flat") - moved).amax() < 1e-6,
            "nothing written"
        );
    }

    #[test]
    fn sampler_draws_around_the_candle_mean_with_sigma() {
        let p = policy(4);
        let mut theta = p.flat().expect("flat");
        let n = theta.len();
        theta[n - 2] = (0.5f64).ln();
        theta[n - 1] = (2.0f64).ln();
        // A larger mean head than the 0.01 initialisation, so the mean is not ~0.
        for x in theta.iter_mut().take(n - 2) {
            *x *= 3.0;
        }
        p.set_flat(&theta).expect("set");
        let mut sampler = p.sampler().expect("sampler");
        let obs = [0.3f32, -0.7, 1.1];
        let candle_mean = p
            .mean(&Tensor::new(&[obs], &Device::Cpu).expect("obs"))
            .expect("mean")
            .to_vec2::<f32>()
            .expect("m")[0]
            .clone();
        let mut mean = [0.0f32; 2];
        sampler.mean(&obs, &mut mean).expect("mean");
        crate::nn::assert_close(&mean, &candle_mean, "sampler mean");
        let rows = 4000;
        let batch: Vec<f32> = obs.iter().copied().cycle().take(3 * rows).collect();
        let mut actions = vec![0.0f32; 2 * rows];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        sampler
            .sample(&batch, &mut actions, &mut rng)
            .expect("sample");
        for (j, sigma) in [0.5f64, 2.0].into_iter().enumerate() {
            let xs: Vec<f64> = actions
                .iter()
                .skip(j)
                .step_by(2)
                .map(|x| f64::from(*x))
                .collect();
            let m = xs.iter().sum::<f64>() / rows as f64;
            let s = (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / rows as f64).sqrt();
            assert!(
                (m - f64::from(mean[j])).abs() < 4.0 * sigma / (rows as f64).sqrt(),
                "{m}"
            );
            assert!((s / sigma - 1.0).abs() < 0.05, "σ {s} vs {sigma}");
        }
        assert!(matches!(
            sampler.sample(&batch[..5], &mut actions[..4], &mut rng),
            Err(RlError::Length {
                what: "observations",
                ..
            })
        ));
    }

    #[test]
    fn weights_file_round_trips_and_loads_into_the_realtime_engine() {
        let p = policy(5);
        let mut theta = p.flat().expect("flat");
        let n = theta.len();
        theta[n - 1] = -0.75;
        theta[0] = 0.9;
        p.set_flat(&theta).expect("set");
        let weights = p.to_weights().expect("weights");
        let bytes = weights.to_safetensors().expect("bytes");
        let read = Weights::from_safetensors(&bytes, &weights.spec).expect("read");
        let q = GaussianPolicy::from_weights(&read).expect("policy");
        assert!((q.flat().expect("flat") - &theta).amax() < 1e-6);
        let mut engine =
            crate::nn::MlpInference::from_safetensors(&bytes, p.spec()).expect("engine");
        let obs = [1.0f32, -2.0, 0.5];
        let (mut got, mut want) = ([0.0f32; 2], [0.0f32; 2]);
        engine.forward(&obs, &mut got).expect("forward");
        p.sampler()
            .expect("sampler")
            .mean(&obs, &mut want)
            .expect("mean");
        assert_eq!(got, want);
    }
}
