//! Ground robot: a car-like robot in a maze with a 2-D LIDAR, driven by a human-like driver
//! whose demonstrations train a ConvNet → LSTM steering policy, compared with five classical
//! learners (`../shared/papers/ground-robot-lfd.txt`).

// Index loops read as the small vector algebra they implement.
#![allow(clippy::needless_range_loop)]

pub mod baselines;
pub mod driver;
pub mod figures;
pub mod msgs;
pub mod policy;
pub mod rig;
pub mod steering;
pub mod study;
pub mod trainer;
pub mod world;

#[cfg(test)]
mod tests;

use runtime_core::Registry;

/// Registers the ground robot's kinds.
pub fn register(r: &mut Registry) {
    r.register::<rig::PlantActor>(
        "ground_robot.plant",
        "car-like robot (kinematic bicycle, steering servo, speed controller) on a maze track",
    )
    .register::<rig::LidarActor>("ground_robot.lidar", "2-D scanning LIDAR (270°, 1081 beams) cast against the walls")
    .register::<rig::DriverActor>(
        "ground_robot.driver",
        "human-like driver: reaction delay, joystick levels, commits at forks; records demonstrations",
    )
    .register::<policy::PolicyActor>(
        "ground_robot.policy",
        "ConvNet → LSTM steering policy, one step per scan, realtime, hot-swapped",
    )
    .register::<trainer::Trainer>(
        "ground_robot.trainer",
        "records demonstrations, trains the three networks and five classical learners, async",
    )
    .register::<study::Study>("ground_robot.study", "runs the paper's experiment and prints both tables");
}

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
