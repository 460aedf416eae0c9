//! The learning environment of §IV: the arm simulated by the learned LSTM, a target path to
//! follow, the state and reward of the paper's MDP, for many episodes side by side.
//!
//! **State** `s_t = [w, x_tar(t+1), e_t, x_ee(t), x_mid(t)] ∈ ℝ¹³` with `e_t = x_tar(t) −
//! x_ee(t)`, in the forward model's scaled units (positions through its `[−1, 1]` scaling, the
//! error through the same gains, `w` in `[0, 1]`), the units the paper's environment, built
//! around the normalised LSTM, worked in. **Action** six values in `[−1, 1]`, the scaled
//! 0–350 kPa, clipped here (the policy's samples are not). **Reward** `r_t = −‖x_tar(t+1) −
//! x_ee(t+1)‖₂` in metres: the distance left to the target the state showed, after the step.
//! Episodes start at rest (zero pressure, the rest position of their payload) and end at the
//! end of their path; the payload is drawn per episode from `{0, 0.1, …, 1} × 165 g` (§IV-C).
//!
//! [`observe`] is the one function that builds the state, here and in the realtime policy
//! actor, so that the policy sees on the arm what it saw in training.

use super::dataset::{Recording, TAU_DIM, X_DIM};
use super::model::{FULL_PAYLOAD_G, ForwardModel, Scaling, TAU_RANGE_KPA};
use super::paths::{TaskSpace, training_path};
use crate::nn::ShapeError;
use crate::rl::{RlError, Transition, VecEnv};
use rand::RngExt;

/// Values of the state.
pub const OBS_DIM: usize = 13;
/// Values of an action.
pub const ACT_DIM: usize = TAU_DIM;
/// Control period, s (10 Hz, §III-A and §V).
pub const DT_S: f64 = 0.1;
/// Side of the task space's voxels, m (ours).
pub const VOXEL_M: f64 = 0.02;

/// The state for the policy (see the module docs) into `out`.
pub fn observe(
    scaling: &Scaling,
    payload_g: f64,
    target_next: &[f64; 3],
    target_now: &[f64; 3],
    x: &[f64; X_DIM],
    out: &mut [f32; OBS_DIM],
) {
    let sx = &scaling.x;
    out[0] = (payload_g / FULL_PAYLOAD_G) as f32;
    for i in 0..3 {
        out[1 + i] = sx.to_network(i, target_next[i] as f32);
        out[4 + i] = ((target_now[i] - x[i]) as f32) * sx.scale[i];
    }
    for i in 0..X_DIM {
        out[7 + i] = sx.to_network(i, x[i] as f32);
    }
}

/// An action in policy units to pressures, kPa, clipped to the actuation range.
pub fn pressures(action: &[f32]) -> [f64; TAU_DIM] {
    let half = 0.5 * TAU_RANGE_KPA;
    std::array::from_fn(|i| (half * (f64::from(action[i]) + 1.0)).clamp(0.0, TAU_RANGE_KPA))
}

/// What the environment knows of one babbling payload: where the arm rests and where it went.
#[derive(Clone, Debug)]
pub struct PayloadSpace {
    /// The payload, g.
    pub payload_g: f64,
    /// The visited voxels of the end-effector.
    pub space: TaskSpace,
    /// The first recorded position (babbling starts from rest at zero pressure).
    pub rest: [f64; X_DIM],
}

impl PayloadSpace {
    /// From a babbling recording.
    pub fn of(rec: &Recording) -> Self {
        Self {
            payload_g: rec.payload_g,
            space: TaskSpace::from_points(rec.samples.iter().map(|s| &s.ee), VOXEL_M),
            rest: rec
                .samples
                .iter()
                .find(|s| s.is_finite())
                .map_or([0.0; X_DIM], |s| s.x()),
        }
    }
}

/// One running episode.
#[derive(Clone, Debug, Default)]
struct Episode {
    payload_g: f64,
    path: Vec<[f64; 3]>,
    t: usize,
    taus: Vec<[f64; TAU_DIM]>,
    xs: Vec<[f64; X_DIM]>,
    x: [f64; X_DIM],
    error_sum_m: f64,
    reward: f64,
}

/// A finished episode.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeEnd {
    /// Its payload, g.
    pub payload_g: f64,
    /// Steps.
    pub steps: usize,
    /// Sum of rewards.
    pub reward: f64,
    /// Mean tracking error, m.
    pub mean_error_m: f64,
}

/// Why the environment could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// No babbling recording to take task spaces from.
    #[error("no task space: the environment needs at least one babbling recording")]
    NoSpace,
    /// No training path fits a payload's task space.
    #[error("no training path fits the task space of {0} g")]
    NoPath(f64),
    /// The model refused a window.
    #[error(transparent)]
    Shape(#[from] ShapeError),
}

/// `n` episodes of the learned arm side by side.
pub struct LearnedArm {
    model: ForwardModel,
    scaling: Scaling,
    spaces: Vec<PayloadSpace>,
    /// Rest position per payload grid point (0, 0.1, …, 1 × 165 g).
    rests: Vec<[f64; X_DIM]>,
    episodes: Vec<Episode>,
    /// Episodes finished since [`take_finished`](Self::take_finished) was last called.
    finished: Vec<EpisodeEnd>,
}

/// Payload grid points (0, 0.1, …, 1).
const GRID: usize = 11;

impl LearnedArm {
    /// `n` environments over `model` (its scaling is the state's), task spaces from `spaces`.
    pub fn new(
        model: ForwardModel,
        scaling: Scaling,
        spaces: Vec<PayloadSpace>,
        n: usize,
    ) -> Result<Self, EnvError> {
        if spaces.is_empty() {
            return Err(EnvError::NoSpace);
        }
        let mut arm = Self {
            model,
            scaling,
            spaces,
            rests: Vec::new(),
            episodes: vec![Episode::default(); n.max(1)],
            finished: Vec::new(),
        };
        for k in 0..GRID {
            let r = arm.settle(FULL_PAYLOAD_G * k as f64 / (GRID - 1) as f64)?;
            arm.rests.push(r);
        }
        Ok(arm)
    }

    /// Environments.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether there are none (never: at least one is made).
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The model's rest position at `payload_g`: zero pressure held until it stops moving.
    pub fn settle(&mut self, payload_g: f64) -> Result<[f64; X_DIM], EnvError> {
        let s = self.model.steps();
        let x = self.nearest(payload_g).rest;
        let taus = vec![[0.0; TAU_DIM]; s];
        let mut xs = vec![x; s];
        for _ in 0..60 {
            let next = self.model.predict(payload_g, &taus, &xs)?;
            xs.rotate_left(1);
            xs[s - 1] = next;
        }
        Ok(xs[s - 1])
    }

    fn nearest(&self, payload_g: f64) -> &PayloadSpace {
        let mut best = &self.spaces[0];
        for s in &self.spaces {
            if (s.payload_g - payload_g).abs() < (best.payload_g - payload_g).abs() {
                best = s;
            }
        }
        best
    }

    /// Starts a new episode in environment `i`: a payload of the grid, a path from its rest.
    pub fn reset<R: rand::Rng + ?Sized>(&mut self, i: usize, rng: &mut R) -> Result<(), EnvError> {
        let k = rng.random_range(0..GRID);
        let payload_g = FULL_PAYLOAD_G * k as f64 / (GRID - 1) as f64;
        let rest = self.rests[k];
        let ee: [f64; 3] = [rest[0], rest[1], rest[2]];
        let space = &self.nearest(payload_g).space;
        let path = training_path(&ee, space, DT_S, 1000, rng).ok_or(EnvError::NoPath(payload_g))?;
        let s = self.model.steps();
        self.episodes[i] = Episode {
            payload_g,
            path,
            t: 0,
            taus: vec![[0.0; TAU_DIM]; s],
            xs: vec![rest; s],
            x: rest,
            error_sum_m: 0.0,
            reward: 0.0,
        };
        Ok(())
    }

    /// The state of environment `i`.
    pub fn observe(&self, i: usize, out: &mut [f32; OBS_DIM]) {
        let e = &self.episodes[i];
        let now = e.path[e.t.min(e.path.len() - 1)];
        let next = e.path[(e.t + 1).min(e.path.len() - 1)];
        observe(&self.scaling, e.payload_g, &next, &now, &e.x, out);
    }

    /// Applies `action` (policy units) in environment `i`: the reward, and the episode's end
    /// if this step finished its path (the caller resets it).
    pub fn step(
        &mut self,
        i: usize,
        action: &[f32],
    ) -> Result<(f64, Option<EpisodeEnd>), EnvError> {
        let e = &mut self.episodes[i];
        let s = e.taus.len();
        e.taus.rotate_left(1);
        e.taus[s - 1] = pressures(action);
        e.xs.rotate_left(1);
        e.xs[s - 1] = e.x;
        e.x = self.model.predict(e.payload_g, &e.taus, &e.xs)?;
        e.t += 1;
        let target = e.path[e.t.min(e.path.len() - 1)];
        let err = ((target[0] - e.x[0]).powi(2)
            + (target[1] - e.x[1]).powi(2)
            + (target[2] - e.x[2]).powi(2))
        .sqrt();
        let reward = if err.is_finite() { -err } else { -1.0 };
        e.error_sum_m += err;
        e.reward += reward;
        let end = (e.t + 1 >= e.path.len() || !err.is_finite()).then(|| EpisodeEnd {
            payload_g: e.payload_g,
            steps: e.t,
            reward: e.reward,
            mean_error_m: e.error_sum_m / e.t as f64,
        });
        Ok((reward, end))
    }
}

impl LearnedArm {
    /// The episodes finished since the last call (the training curve's points).
    pub fn take_finished(&mut self) -> Vec<EpisodeEnd> {
        std::mem::take(&mut self.finished)
    }
}

const LOW: [f32; ACT_DIM] = [-1.0; ACT_DIM];
const HIGH: [f32; ACT_DIM] = [1.0; ACT_DIM];

fn env_error(e: EnvError) -> RlError {
    RlError::Env(Box::new(e))
}

impl VecEnv for LearnedArm {
    fn num_envs(&self) -> usize {
        self.episodes.len()
    }

    fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    fn act_dim(&self) -> usize {
        ACT_DIM
    }

    fn action_bounds(&self) -> (&[f32], &[f32]) {
        (&LOW, &HIGH)
    }

    fn reset_all(&mut self, rng: &mut dyn rand::Rng, obs: &mut [f32]) -> Result<(), RlError> {
        for i in 0..self.episodes.len() {
            self.reset(i, rng).map_err(env_error)?;
            let mut o = [0.0; OBS_DIM];
            self.observe(i, &mut o);
            obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&o);
        }
        Ok(())
    }

    fn step(
        &mut self,
        actions: &[f32],
        rng: &mut dyn rand::Rng,
        out: Transition<'_>,
    ) -> Result<(), RlError> {
        let n = self.episodes.len();
        if actions.len() != n * ACT_DIM {
            return Err(RlError::Length {
                what: "actions",
                expected: n * ACT_DIM,
                got: actions.len(),
            });
        }
        for i in 0..n {
            let (reward, end) = LearnedArm::step(self, i, &actions[i * ACT_DIM..(i + 1) * ACT_DIM])
                .map_err(env_error)?;
            out.rewards[i] = reward as f32;
            out.dones[i] = end.is_some();
            if let Some(end) = end {
                self.finished.push(end);
                self.reset(i, rng).map_err(env_error)?;
            }
            let mut o = [0.0; OBS_DIM];
            self.observe(i, &mut o);
            out.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&o);
        }
        Ok(())
    }
}
