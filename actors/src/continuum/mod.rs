//! Continuum: a multi-backbone continuum robot modelled by an augmented neural ODE learned from
//! 25 scattered samples and steered by MPPI (Kasaei et al., `../shared/papers/anode-mppi.txt`).
//!
//! Map: [`robot`] (backbone and actuators), [`solver`] (RK4, ABM4), [`mlp`] (networks),
//! [`model`] (ANODE, MLP, NARX: weights and batched inference), [`train`] (candle training).
//! See `docs/continuum.md` for the models and their parameters.

// Index loops read as the small matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

pub mod demos;
pub mod mlp;
pub mod model;
pub mod mppi;
pub mod robot;
pub mod solver;
pub mod train;

use runtime_core::Registry;

/// Registers the continuum kinds.
pub fn register(_r: &mut Registry) {}

/// A seeded random generator of the kind every function here takes (for tests and benches,
/// which need not depend on `rand` themselves).
pub fn seeded(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(seed)
}
