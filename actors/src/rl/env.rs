//! The environments a policy learns in, and the rollout buffer it fills.
//!
//! [`VecEnv`] is the contract: `num_envs` copies of one task stepped together, actions in
//! and observations, rewards and episode ends out, written into the caller's slices so that
//! a vectorised model (an LSTM forward model over all its environments at once) fills the
//! rollout without allocating. An environment resets a copy whose episode ended inside
//! `step` and writes the reset observation, so a rollout runs on across episodes; the
//! learner never calls `reset_all` mid-batch.
//!
//! [`RolloutCollector`] runs a [`PolicySampler`] over a [`VecEnv`] for one batch, keeping what
//! SB2's `traj_segment_generator` keeps (observations, unclipped actions, rewards, episode
//! ends) and, like SB2's `Monitor`, the return and length of every episode that ends in the
//! batch (counted from the rewards, so an environment reports nothing itself).

use super::RlError;
use super::gaussian::PolicySampler;

/// `num_envs` copies of one task, stepped together (see the module docs for the contract).
pub trait VecEnv {
    /// Copies stepped together.
    fn num_envs(&self) -> usize;
    /// Values per observation.
    fn obs_dim(&self) -> usize;
    /// Values per action.
    fn act_dim(&self) -> usize;
    /// Per action value, the lowest and the highest the environment accepts; the collector
    /// clips each action into them before [`step`](Self::step).
    fn action_bounds(&self) -> (&[f32], &[f32]);
    /// Starts a fresh episode in every copy and writes their observations (`num_envs ×
    /// obs_dim`, copy-major) into `obs`.
    fn reset_all(&mut self, rng: &mut dyn rand::Rng, obs: &mut [f32]) -> Result<(), RlError>;
    /// Applies `actions` (`num_envs × act_dim`, within the bounds) and writes the outcome of
    /// the step into `out`; a copy whose episode ended is reset and its `obs` is the reset
    /// observation.
    fn step(
        &mut self,
        actions: &[f32],
        rng: &mut dyn rand::Rng,
        out: Transition<'_>,
    ) -> Result<(), RlError>;
}

/// Where [`VecEnv::step`] writes one step of every copy.
pub struct Transition<'a> {
    /// The next observations, `num_envs × obs_dim`.
    pub obs: &'a mut [f32],
    /// The rewards, one per copy.
    pub rewards: &'a mut [f32],
    /// Whether the step ended the copy's episode, one per copy.
    pub dones: &'a mut [bool],
}

/// An episode that ended in a batch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Episode {
    /// The sum of its rewards (undiscounted).
    pub total_reward: f64,
    /// Its steps.
    pub length: usize,
}

/// One batch of transitions, `steps × num_envs`, step-major (index `t · num_envs + e`).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Copies stepped together.
    pub num_envs: usize,
    /// Steps of each copy.
    pub steps: usize,
    /// The observation each action was taken at, `obs_dim` values each.
    pub obs: Vec<f32>,
    /// The actions as drawn (before clipping), `act_dim` values each.
    pub actions: Vec<f32>,
    /// The rewards.
    pub rewards: Vec<f32>,
    /// Whether each step ended its episode.
    pub dones: Vec<bool>,
    /// The observations after the batch's last step, one per copy (the bootstrap).
    pub last_obs: Vec<f32>,
    /// The episodes that ended in the batch, in the order they ended.
    pub episodes: Vec<Episode>,
}

impl Rollout {
    /// Transitions in the batch.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the batch holds none.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// Rolls a policy out over a [`VecEnv`], one batch at a time, with every buffer allocated at
/// construction.
pub struct RolloutCollector {
    rollout: Rollout,
    obs_dim: usize,
    act_dim: usize,
    /// The copies' current observations.
    obs: Vec<f32>,
    /// The actions clipped into the bounds, as the environment receives them.
    clipped: Vec<f32>,
    episode_reward: Vec<f64>,
    episode_length: Vec<usize>,
    started: bool,
}

impl RolloutCollector {
    /// A collector of `steps` steps of each of `env`'s copies per batch.
    pub fn new(env: &(impl VecEnv + ?Sized), steps: usize) -> Self {
        let (n, o, a) = (env.num_envs(), env.obs_dim(), env.act_dim());
        Self {
            rollout: Rollout {
                num_envs: n,
                steps,
                obs: vec![0.0; steps * n * o],
                actions: vec![0.0; steps * n * a],
                rewards: vec![0.0; steps * n],
                dones: vec![false; steps * n],
                last_obs: vec![0.0; n * o],
                episodes: Vec::with_capacity(n),
            },
            obs_dim: o,
            act_dim: a,
            obs: vec![0.0; n * o],
            clipped: vec![0.0; n * a],
            episode_reward: vec![0.0; n],
            episode_length: vec![0; n],
            started: false,
        }
    }

    /// The last batch collected.
    pub fn rollout(&self) -> &Rollout {
        &self.rollout
    }

    /// Collects one batch with `sampler` (resetting every copy before the first), and returns
    /// it. Episodes carry on from one batch to the next.
    pub fn collect(
        &mut self,
        sampler: &mut PolicySampler,
        env: &mut (impl VecEnv + ?Sized),
        rng: &mut impl rand::Rng,
    ) -> Result<&Rollout, RlError> {
        let n = self.rollout.num_envs;
        if env.num_envs() != n || env.obs_dim() != self.obs_dim || env.act_dim() != self.act_dim {
            return Err(RlError::Mismatch {
                what: "environment sizes (copies, observation, action)",
                env: env.num_envs(),
                learner: n,
            });
        }
        if !self.started {
            env.reset_all(rng, &mut self.obs)?;
            self.started = true;
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        self.rollout.episodes.clear();
        for t in 0..self.rollout.steps {
            let step = t * n..(t + 1) * n;
            self.rollout.obs[t * n * o..(t + 1) * n * o].copy_from_slice(&self.obs);
            let actions = &mut self.rollout.actions[t * n * a..(t + 1) * n * a];
            sampler.sample(&self.obs, actions, rng)?;
            let (low, high) = env.action_bounds();
            if low.len() != a || high.len() != a {
                return Err(RlError::Mismatch {
                    what: "action bounds (lowest, highest)",
                    env: low.len().min(high.len()),
                    learner: a,
                });
            }
            for (k, (c, x)) in self.clipped.iter_mut().zip(actions.iter()).enumerate() {
                let j = k % a;
                *c = x.clamp(low[j], high[j]);
            }
            env.step(
                &self.clipped,
                rng,
                Transition {
                    obs: &mut self.obs,
                    rewards: &mut self.rollout.rewards[step.clone()],
                    dones: &mut self.rollout.dones[step.clone()],
                },
            )?;
            for e in 0..n {
                self.episode_reward[e] += f64::from(self.rollout.rewards[step.start + e]);
                self.episode_length[e] += 1;
                if self.rollout.dones[step.start + e] {
                    self.rollout.episodes.push(Episode {
                        total_reward: self.episode_reward[e],
                        length: self.episode_length[e],
                    });
                    self.episode_reward[e] = 0.0;
                    self.episode_length[e] = 0;
                }
            }
        }
        self.rollout.last_obs.copy_from_slice(&self.obs);
        Ok(&self.rollout)
    }
}
