//! On-policy reinforcement learning: trust-region policy optimisation (TRPO, Schulman et al.
//! 2015) of a diagonal-Gaussian policy, generic over vectorised environments ([`VecEnv`]).
//!
//! The soft-arm system trains its pressure policy this way inside a learned LSTM forward
//! model; anything that implements [`VecEnv`] can be learned the same way ([`PointTarget`] is
//! the small reference task the tests learn).
//!
//! # The algorithm, one update
//! 1. Roll the current policy out for `timesteps_per_batch` steps over the environments
//!    ([`RolloutCollector`]; actions sampled from `N(μ(s), σ²)`, clipped to the environment's
//!    bounds only on their way into the environment, stored unclipped for the log-probability).
//! 2. Values of every observation and of the one after the batch; advantages and value targets
//!    by GAE(λ) ([`gae`]); advantages standardised to mean 0, standard deviation 1.
//! 3. Gradient `g` of the surrogate `mean(π(a|s)/π_old(a|s) · Â)` (plus `entcoeff` × entropy),
//!    natural direction `s = CG(F, g)` ([`conjugate_gradient`]) with the damped Fisher matrix
//!    `F + cg_damping·I` ([`FisherOperator`]), step `s · √(2δ / sᵀFs)`.
//! 4. Backtracking line search: at most 10 tries, halving the step each time; the first with
//!    finite losses, mean KL(π_old‖π_new) ≤ 1.5 δ over the batch and a surrogate no worse than
//!    before (SB2 rejects only `improve < 0`) is taken, else the old parameters stay ("could
//!    not improve").
//! 5. The value network: `vf_iters` epochs of Adam over shuffled minibatches of 128 on the
//!    squared error to the GAE targets.
//!
//! # Defaults and where they come from
//! The paper's Table II: γ = 0.99, max KL δ = 0.005, GAE λ = 0.98, 1024 timesteps per batch,
//! 3 M timesteps in all ([`PAPER_TOTAL_TIMESTEPS`]), policy 2 × 64 tanh with a linear output,
//! a separate value network 2 × 64 tanh. The paper names no library, but those are the names
//! of Stable-Baselines v2's `TRPO`, so everything else is SB2's default (`trpo_mpi.py`):
//! `cg_iters` 10, `cg_damping` 0.01, `entcoeff` 0, value Adam step `vf_stepsize` 3e-4 (β 0.9 /
//! 0.999, ε 1e-8), `vf_iters` 3 epochs of minibatches of 128, where SB2's `iterbatches` drops
//! the final partial minibatch (so do we: 1024 samples are exactly 8); CG residual tolerance
//! 1e-10; the Fisher-vector product on every 5th sample of the batch (SB2's `fvp` on
//! `seg["ob"][::5]`); 10 line-search steps halving the step; the KL tolerance 1.5 δ; log σ
//! state-independent, initialised to 0; orthogonal initialisation with gain √2 for the
//! hidden layers, 0.01 for the policy's mean head and 1 for the value head, biases 0
//! ([`orthogonal`]). As in SB2, an episode's end (`done`) cuts the return whatever ended it
//! (a time limit included); the bootstrap at the batch's end uses the value of the
//! observation after it unless the last step ended an episode.
//!
//! # Why the Fisher-vector product is derived by hand
//! TRPO's reference implementations get `F v` as the Hessian-vector product of the mean KL,
//! differentiating the gradient a second time. candle has no second-order autodiff, so
//! [`FisherOperator`] uses the closed form of a Gaussian with state-independent σ instead:
//! `F = (1/N) Σᵢ Jᵢᵀ diag(σ⁻²) Jᵢ` on the mean network's parameters (`Jᵢ = ∂μ(sᵢ)/∂θ`),
//! `2·I` on log σ, no cross terms. `J v` runs forward-mode tangents through the perceptron in
//! `f64`; `Jᵀ u` is the backward pass of `Σ μ·u` with `u` held constant, by hand too. Its test
//! checks it against finite differences of candle's KL gradient.
//!
//! # Determinism and speed
//! Every draw takes the caller's generator in a fixed order, so a seed gives the same bits.
//! Rollouts run the policy's mean in the batched `f32` engine ([`crate::nn::Mlp`]) with
//! buffers allocated once ([`PolicySampler`], [`RolloutCollector`]). The update itself runs
//! without candle, whose per-operation cost (and scalar `tanhf`) was most of its time on
//! networks this small: the surrogate's gradient, the Fisher products and the line search in
//! closed form over the mean network in `f64` (nalgebra; `surrogate.rs`, `linearised.rs`,
//! each checked against candle's autograd in its tests), the value network's minibatches by
//! [`crate::nn::backprop`]. The policy is still a candle network: it is what the weights file
//! and the other learners' code use.

mod cg;
mod env;
mod fvp;
mod gae;
mod gaussian;
mod init;
mod linearised;
mod point;
mod surrogate;
mod trpo;

#[cfg(test)]
mod tests;

pub use cg::{CgSolution, conjugate_gradient};
pub use env::{Episode, Rollout, RolloutCollector, Transition, VecEnv};
pub use fvp::FisherOperator;
pub use gae::gae;
pub use gaussian::{GaussianPolicy, GaussianPolicySpec, PolicySampler};
pub use init::{orthogonal, orthogonal_mlp, standard_normal};
pub use point::PointTarget;
pub use trpo::{PAPER_TOTAL_TIMESTEPS, Trpo, TrpoConfig, UpdateStats};

/// Why a learning step could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// candle refused an operation.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// The policy's weights could not be read or written.
    #[error(transparent)]
    Weights(#[from] crate::nn::WeightsError),
    /// A setting is out of range.
    #[error(transparent)]
    Config(#[from] runtime_core::ParamError),
    /// A slice or vector of the wrong length.
    #[error("{what}: {got} values, expected {expected}")]
    Length {
        /// What was passed.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// The environment's sizes do not fit the learner's, or the batch is not a whole number
    /// of steps of every environment.
    #[error("{what}: the environment has {env}, the learner {learner}")]
    Mismatch {
        /// Which size.
        what: &'static str,
        /// The environment's.
        env: usize,
        /// The learner's.
        learner: usize,
    },
    /// A quantity that must be finite was not (a diverged value, a degenerate Fisher step).
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// The environment failed.
    #[error("environment: {0}")]
    Env(#[source] Box<dyn std::error::Error + Send + Sync>),
}
