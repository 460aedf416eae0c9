//! Ground robot: a car-like robot in a maze with a 2-D LIDAR, driven by a human-like driver
//! whose demonstrations train a ConvNet → LSTM steering policy, compared with five classical
//! learners (`../shared/papers/ground-robot-lfd.txt`).

// Index loops read as the small vector algebra they implement.
#![allow(clippy::needless_range_loop)]

pub mod baselines;

use runtime_core::Registry;

/// Registers the ground robot's kinds.
pub fn register(_r: &mut Registry) {}

/// The random generator every function here takes.
pub type Rng = rand_chacha::ChaCha8Rng;

/// A seeded [`Rng`].
pub fn seeded(seed: u64) -> Rng {
    rand::SeedableRng::seed_from_u64(seed)
}

/// A standard normal draw (the runtime's own, for one definition of noise across the system).
pub fn gaussian(rng: &mut Rng) -> f64 {
    runtime_core::actor::gaussian(rng)
}
