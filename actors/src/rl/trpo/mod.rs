//! The TRPO learner: a [`GaussianPolicy`], a value network, and the update of [`crate::rl`]'s
//! module docs (rollout → GAE → natural step → line search → value epochs).

mod config;

use std::ops::ControlFlow;

pub use config::{PAPER_TOTAL_TIMESTEPS, TrpoConfig};

use super::RlError;
use super::cg::conjugate_gradient;
use super::env::{Rollout, RolloutCollector, VecEnv};
use super::fvp::FisherOperator;
use super::gae::gae;
use super::gaussian::GaussianPolicy;
use super::init::orthogonal_mlp;
use super::surrogate::{Surrogate, entropy};
use crate::nn::backprop::{Adam, MlpTrainer, Params};
use crate::nn::train::shuffle;
use crate::nn::{MlpNet, MlpSpec, Trainable};

/// CG stops once `rᵀr` falls below this (SB2's `residual_tol`).
const CG_RESIDUAL_TOL: f64 = 1e-10;

/// What one update did.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateStats {
    /// Updates so far, this one included.
    pub update: usize,
    /// Transitions collected so far, this batch included.
    pub timesteps: usize,
    /// Whether the line search took a step (else the policy is as before).
    pub accepted: bool,
    /// Mean KL(π_old‖π_new) over the batch of the step taken (0 where none was).
    pub mean_kl: f64,
    /// How much the step raised the surrogate (0 where none was taken).
    pub surrogate_improvement: f64,
    /// The improvement the full step's linearisation predicted (`g · step`).
    pub expected_improvement: f64,
    /// Line-search tries (1: the full step was taken; 0: no step was tried).
    pub line_search_steps: usize,
    /// Fisher-vector products conjugate gradient took.
    pub cg_iterations: usize,
    /// The policy's entropy after the update.
    pub entropy: f64,
    /// The value network's mean squared error over its minibatches.
    pub value_loss: f64,
    /// `1 − Var[target − V] / Var[target]` of the values before the update (NaN where the
    /// targets are constant, as SB2's `explained_variance`).
    pub explained_variance: f64,
    /// Episodes that ended in the batch.
    pub episodes: usize,
    /// Their mean undiscounted return, if any ended.
    pub mean_episode_return: Option<f64>,
    /// Their mean length, if any ended.
    pub mean_episode_length: Option<f64>,
}

/// The learner (see the module docs).
pub struct Trpo {
    config: TrpoConfig,
    policy: GaussianPolicy,
    /// The value network, trained without candle (`nn::backprop`): its minibatches are small
    /// enough that candle's per-operation cost was most of their time.
    value: MlpTrainer,
    value_opt: Adam,
    /// A value minibatch's observations and targets.
    batch_obs: Vec<f32>,
    batch_targets: Vec<f32>,
    timesteps: usize,
    updates: usize,
}

impl Trpo {
    /// A fresh learner for observations of `obs_dim` and actions of `act_dim` values: the
    /// policy drawn first, then the value network, both initialised as SB2 does.
    pub fn new<R: rand::Rng>(
        config: TrpoConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut R,
    ) -> Result<Self, RlError> {
        config.check("trpo")?;
        let policy_spec = MlpSpec::new(obs_dim, &config.policy_hidden, act_dim, config.activation);
        let policy = GaussianPolicy::new(&policy_spec, rng)?;
        let value_spec = MlpSpec::new(obs_dim, &config.value_hidden, 1, config.activation);
        value_spec.check()?;
        let value = MlpNet::new(&value_spec, rng, 1.0)?;
        orthogonal_mlp(&value, std::f64::consts::SQRT_2, 1.0, rng)?;
        let capacity = config.timesteps_per_batch.max(config.vf_batch_size);
        let value = MlpTrainer::new(&value_spec, &value.tensors()?, capacity)?;
        let value_opt = Adam::new(value.params().len(), config.vf_stepsize);
        Ok(Self {
            batch_obs: vec![0.0; config.vf_batch_size * obs_dim],
            batch_targets: vec![0.0; config.vf_batch_size],
            config,
            policy,
            value,
            value_opt,
            timesteps: 0,
            updates: 0,
        })
    }

    /// Its settings.
    pub fn config(&self) -> &TrpoConfig {
        &self.config
    }

    /// The policy being learned.
    pub fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }

    /// The value network's parameters (observation → value; tensors `net.*` as
    /// [`MlpNet`] names them).
    pub fn value_params(&self) -> &Params {
        self.value.params()
    }

    /// Transitions learned from so far.
    pub fn timesteps(&self) -> usize {
        self.timesteps
    }

    /// Steps of each of `env`'s copies per batch; refuses an environment whose sizes are not
    /// the policy's or whose copies do not divide the batch.
    pub fn steps_per_env(&self, env: &(impl VecEnv + ?Sized)) -> Result<usize, RlError> {
        for (what, e, l) in [
            ("observation size", env.obs_dim(), self.policy.obs_dim()),
            ("action size", env.act_dim(), self.policy.act_dim()),
        ] {
            if e != l {
                return Err(RlError::Mismatch {
                    what,
                    env: e,
                    learner: l,
                });
            }
        }
        let (n, batch) = (env.num_envs(), self.config.timesteps_per_batch);
        if n == 0 || !batch.is_multiple_of(n) {
            return Err(RlError::Mismatch {
                what: "copies, which must divide timesteps_per_batch",
                env: n,
                learner: batch,
            });
        }
        Ok(batch / n)
    }

    /// Learns for at least `total_steps` transitions (whole batches) in `env`, calling
    /// `on_update` after every update; it stops early when that returns `Break`. Returns the
    /// updates made. The environment is reset first.
    pub fn learn<E: VecEnv + ?Sized, R: rand::Rng>(
        &mut self,
        env: &mut E,
        total_steps: usize,
        rng: &mut R,
        mut on_update: impl FnMut(&UpdateStats) -> ControlFlow<()>,
    ) -> Result<usize, RlError> {
        let mut collector = RolloutCollector::new(env, self.steps_per_env(env)?);
        let (start, mut updates) = (self.timesteps, 0);
        while self.timesteps - start < total_steps {
            let mut sampler = self.policy.sampler()?;
            collector.collect(&mut sampler, env, rng)?;
            let stats = self.update(collector.rollout(), rng)?;
            updates += 1;
            if on_update(&stats).is_break() {
                break;
            }
        }
        Ok(updates)
    }

    /// One TRPO update from a batch collected with the current policy; `rng` shuffles the
    /// value minibatches.
    pub fn update<R: rand::Rng>(
        &mut self,
        rollout: &Rollout,
        rng: &mut R,
    ) -> Result<UpdateStats, RlError> {
        let (o, a) = (self.policy.obs_dim(), self.policy.act_dim());
        let n = rollout.len();
        check_rollout(rollout, o, a)?;
        // Advantages and value targets from the values before this update.
        let values = self.values(&rollout.obs);
        let last_values = self.values(&rollout.last_obs);
        let (mut adv, mut ret) = (vec![0.0; n], vec![0.0; n]);
        let c = &self.config;
        gae(
            &rollout.rewards,
            &values,
            &rollout.dones,
            &last_values,
            c.gamma,
            c.lam,
            &mut adv,
            &mut ret,
        )?;
        let explained_variance = explained_variance(&values, &ret);
        standardise(&mut adv);

        // The surrogate around π_old, its gradient, and the KL of a step, in closed form.
        let spec = self.policy.spec().clone();
        let theta_before = self.policy.flat()?;
        let surrogate = Surrogate::new(
            &spec,
            &theta_before,
            &rollout.obs,
            &rollout.actions,
            &adv,
            c.entcoeff,
        )?;
        let (gain_before, g) = surrogate.gain_and_gradient();
        if !gain_before.is_finite() || !g.iter().all(|x| x.is_finite()) {
            return Err(RlError::NonFinite("the surrogate's gradient"));
        }
        let mut stats = UpdateStats {
            update: self.updates + 1,
            timesteps: self.timesteps + n,
            accepted: false,
            mean_kl: 0.0,
            surrogate_improvement: 0.0,
            expected_improvement: 0.0,
            line_search_steps: 0,
            cg_iterations: 0,
            entropy: 0.0,
            value_loss: 0.0,
            explained_variance,
            episodes: rollout.episodes.len(),
            mean_episode_return: mean(rollout.episodes.iter().map(|e| e.total_reward)),
            mean_episode_length: mean(rollout.episodes.iter().map(|e| e.length as f64)),
        };

        // The natural step, scaled to the trust region, and the line search. A zero gradient
        // (SB2: "Got zero gradient. not updating") leaves the policy as it is.
        let mut theta = theta_before.clone();
        if g.amax() > 0.0 {
            let stride_rows: Vec<f32> = rollout
                .obs
                .chunks_exact(o)
                .step_by(self.config.fvp_stride)
                .flatten()
                .copied()
                .collect();
            let fisher = FisherOperator::at(
                &spec,
                theta_before.as_slice(),
                &stride_rows,
                self.config.cg_damping,
            )?;
            let cg = conjugate_gradient(
                |v| fisher.apply(v),
                &g,
                self.config.cg_iters,
                CG_RESIDUAL_TOL,
            )?;
            stats.cg_iterations = cg.iterations;
            let shs = 0.5 * cg.x.dot(&fisher.apply(&cg.x)?);
            if !shs.is_finite() {
                return Err(RlError::NonFinite("the natural step's curvature sᵀFs"));
            }
            if shs > 0.0 {
                let full_step = &cg.x / (shs / self.config.max_kl).sqrt();
                stats.expected_improvement = g.dot(&full_step);
                let kl_bound = self.config.kl_tolerance * self.config.max_kl;
                let mut fraction = 1.0;
                for tries in 1..=self.config.line_search_steps {
                    stats.line_search_steps = tries;
                    let candidate = &theta_before + &full_step * fraction;
                    let (gain, kl) = surrogate.gain_and_kl(&candidate)?;
                    let improve = gain - gain_before;
                    if improve.is_finite() && kl.is_finite() && kl <= kl_bound && improve >= 0.0 {
                        stats.accepted = true;
                        stats.mean_kl = kl;
                        stats.surrogate_improvement = improve;
                        theta = candidate;
                        break;
                    }
                    fraction *= 0.5;
                }
                // Else "couldn't compute a good step": the old parameters stay.
            }
        }
        if stats.accepted {
            self.policy.set_flat(&theta)?;
        }
        stats.entropy = entropy(&theta.as_slice()[theta.len() - a..]);
        stats.value_loss = self.fit_value(&rollout.obs, &ret, rng)?;
        self.timesteps += n;
        self.updates += 1;
        Ok(stats)
    }

    /// The value of each observation in `obs` (whole rows), in pieces of the trainer's
    /// capacity.
    fn values(&mut self, obs: &[f32]) -> Vec<f32> {
        let o = self.policy.obs_dim();
        let rows = self.value.capacity();
        let mut values = Vec::with_capacity(obs.len() / o);
        for chunk in obs.chunks(rows * o) {
            values.extend_from_slice(self.value.forward(chunk, chunk.len() / o));
        }
        values
    }

    /// `vf_iters` epochs of Adam on the squared error to `targets`, over shuffled minibatches
    /// of `vf_batch_size` (the partial one dropped); returns the mean minibatch loss.
    fn fit_value<R: rand::Rng>(
        &mut self,
        obs: &[f32],
        targets: &[f64],
        rng: &mut R,
    ) -> Result<f64, RlError> {
        let n = targets.len();
        let o = self.policy.obs_dim();
        let batch = self.config.vf_batch_size;
        let mut order: Vec<usize> = (0..n).collect();
        let (mut total, mut count) = (0.0, 0usize);
        for _ in 0..self.config.vf_iters {
            shuffle(&mut order, rng);
            for rows in order.chunks_exact(batch) {
                for (k, &r) in rows.iter().enumerate() {
                    self.batch_obs[k * o..(k + 1) * o].copy_from_slice(&obs[r * o..(r + 1) * o]);
                    self.batch_targets[k] = targets[r] as f32;
                }
                let loss = self
                    .value
                    .loss_and_grad(&self.batch_obs, &self.batch_targets, batch);
                total += f64::from(loss);
                count += 1;
                let (values, grads) = self.value.params_and_grads();
                self.value_opt.step(values, grads);
            }
        }
        if !total.is_finite() {
            return Err(RlError::NonFinite("the value loss"));
        }
        Ok(if count > 0 { total / count as f64 } else { 0.0 })
    }
}

/// Refuses a rollout whose buffers do not hold `steps × num_envs` transitions of these sizes.
fn check_rollout(r: &Rollout, o: usize, a: usize) -> Result<(), RlError> {
    let n = r.steps * r.num_envs;
    if n == 0 {
        return Err(RlError::Length {
            what: "rollout transitions (at least one)",
            expected: 1,
            got: 0,
        });
    }
    for (what, got, expected) in [
        ("rollout rewards", r.rewards.len(), n),
        ("rollout observations", r.obs.len(), n * o),
        ("rollout actions", r.actions.len(), n * a),
        ("rollout episode ends", r.dones.len(), n),
        (
            "rollout observations after the batch",
            r.last_obs.len(),
            r.num_envs * o,
        ),
    ] {
        if got != expected {
            return Err(RlError::Length {
                what,
                expected,
                got,
            });
        }
    }
    Ok(())
}

/// Rescales to mean 0, standard deviation 1 (population), as SB2's `atarg`; a constant batch
/// becomes all zeros.
fn standardise(x: &mut [f64]) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let sd = (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt();
    for v in x.iter_mut() {
        *v = if sd > 0.0 { (*v - m) / sd } else { 0.0 };
    }
}

/// `1 − Var[y − ŷ] / Var[y]`, NaN where `y` is constant.
fn explained_variance(predicted: &[f32], y: &[f64]) -> f64 {
    let var = |it: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = it.collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let var_y = var(&mut y.iter().copied());
    if var_y == 0.0 {
        return f64::NAN;
    }
    let var_res = var(&mut y.iter().zip(predicted).map(|(t, p)| t - f64::from(*p)));
    1.0 - var_res / var_y
}

/// The mean of `values`, `None` for none.
fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, count) = values.fold((0.0, 0usize), |(s, c), v| (s + v, c + 1));
    (count > 0).then(|| sum / count as f64)
}
