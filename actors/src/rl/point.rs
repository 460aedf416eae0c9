//! The small reference task the learner is tested on: a point in the plane that must reach a
//! target drawn at random each episode.
//!
//! Observation `[x, y, target x, target y]`, action a velocity in `[−1, 1]²` moving the point
//! by `0.1 · action` per step, reward `−‖position − target‖`, episodes of a fixed number of
//! steps, start and target uniform in `[−1, 1]²`. A random policy scores about −1 per step; a
//! good one closes any gap within about 14 steps and then holds still. Its value is that the
//! optimum is known and easy (steer towards the target) but the policy must learn to read
//! the target from the observation, so a rising return shows the whole learner works.

use rand::RngExt;

use super::RlError;
use super::env::{Transition, VecEnv};

/// Step length per unit action.
const SPEED: f32 = 0.1;

/// `num_envs` copies of the point-to-target task (see the module docs).
pub struct PointTarget {
    /// Per copy, `[x, y, target x, target y]`.
    state: Vec<[f32; 4]>,
    /// Per copy, steps into the episode.
    steps: Vec<usize>,
    episode_steps: usize,
    low: [f32; 2],
    high: [f32; 2],
}

impl PointTarget {
    /// `num_envs` copies with episodes of `episode_steps` steps.
    pub fn new(num_envs: usize, episode_steps: usize) -> Self {
        Self {
            state: vec![[0.0; 4]; num_envs],
            steps: vec![0; num_envs],
            episode_steps: episode_steps.max(1),
            low: [-1.0; 2],
            high: [1.0; 2],
        }
    }

    fn reset(state: &mut [f32; 4], rng: &mut dyn rand::Rng) {
        for x in state.iter_mut() {
            *x = rng.random_range(-1.0..1.0);
        }
    }

    fn check(&self, what: &'static str, got: usize, per_env: usize) -> Result<(), RlError> {
        let expected = self.state.len() * per_env;
        if got == expected {
            Ok(())
        } else {
            Err(RlError::Length {
                what,
                expected,
                got,
            })
        }
    }
}

impl VecEnv for PointTarget {
    fn num_envs(&self) -> usize {
        self.state.len()
    }

    fn obs_dim(&self) -> usize {
        4
    }

    fn act_dim(&self) -> usize {
        2
    }

    fn action_bounds(&self) -> (&[f32], &[f32]) {
        (&self.low, &self.high)
    }

    fn reset_all(&mut self, rng: &mut dyn rand::Rng, obs: &mut [f32]) -> Result<(), RlError> {
        self.check("observations", obs.len(), 4)?;
        for ((s, steps), o) in self
            .state
            .iter_mut()
            .zip(&mut self.steps)
            .zip(obs.chunks_mut(4))
        {
            Self::reset(s, rng);
            *steps = 0;
            o.copy_from_slice(s);
        }
        Ok(())
    }

    fn step(
        &mut self,
        actions: &[f32],
        rng: &mut dyn rand::Rng,
        out: Transition<'_>,
    ) -> Result<(), RlError> {
        self.check("actions", actions.len(), 2)?;
        self.check("observations", out.obs.len(), 4)?;
        self.check("rewards", out.rewards.len(), 1)?;
        self.check("dones", out.dones.len(), 1)?;
        for (e, s) in self.state.iter_mut().enumerate() {
            s[0] += SPEED * actions[2 * e].clamp(-1.0, 1.0);
            s[1] += SPEED * actions[2 * e + 1].clamp(-1.0, 1.0);
            out.rewards[e] = -((s[0] - s[2]).powi(2) + (s[1] - s[3]).powi(2)).sqrt();
            self.steps[e] += 1;
            let done = self.steps[e] >= self.episode_steps;
            out.dones[e] = done;
            if done {
                Self::reset(s, rng);
                self.steps[e] = 0;
            }
            out.obs[4 * e..4 * e + 4].copy_from_slice(s);
        }
        Ok(())
    }
}
