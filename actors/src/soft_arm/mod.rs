//! Soft arm: the AM-I-Support two-module pneumatic arm, forward models learned from motor
//! babbling, and a TRPO policy trained only inside the learned model (Centurelli et al.,
//! *Closed-loop Dynamic Control of a Soft Manipulator using Deep Reinforcement Learning*,
//! `../shared/papers/am-i-support-trpo.txt`).
//!
//! The paper's robot is hardware; here it is a [`plant`] calibrated to the figures the paper
//! gives (steady-state extremes, the babbled task space, the payload's shrink of it), with the
//! lag its forward-model study implies, and a [`mocap`] sensor that sees it the way the VICON
//! did (a centroid of three noisy markers per tracked section).
//!
//! Map: [`plant`] and [`mocap`] (the arm and its sensor), [`dataset`] (babbling recordings
//! and the windows over them), [`model`] (Table I's forward models: weights, inference,
//! fitting), [`paths`] (the test shapes, the training paths, the task space), [`env`] (the
//! learned arm as the policy's environment), [`stats`] (the tables' IQRs), [`msgs`]; the
//! actors [`rig`] (plant, motion capture, babbler), [`learned`] (the learned arm), [`policy`]
//! (realtime), [`trainer`] (async, placeable on another host) and [`study`] (+ [`report`]);
//! [`figures`] draws the report of a recorded study.
//! `docs/soft_arm.md` has the parameters, their sources and the measured figures.

// Index loops read as the small vector algebra they implement.
#![allow(clippy::needless_range_loop)]

pub mod dataset;
pub mod env;
pub mod figures;
pub mod learned;
pub mod mocap;
pub mod model;
pub mod msgs;
pub mod paths;
pub mod plant;
pub mod policy;
pub mod report;
pub mod rig;
pub mod stats;
pub mod study;
pub mod trainer;

use runtime_core::Registry;

/// Registers the soft-arm kinds.
pub fn register(r: &mut Registry) {
    r.register::<rig::PlantActor>(
        "soft_arm.plant",
        "two-module pneumatic soft arm: valves, chamber strain, constant curvature, viscoelastic, payload",
    )
    .register::<rig::Mocap>("soft_arm.mocap", "motion capture: end-effector and mid-section marker centroids")
    .register::<rig::Babbler>("soft_arm.babbler", "motor babbling of the six pressures while the study babbles")
    .register::<learned::LearnedArmActor>(
        "soft_arm.learned",
        "the learned forward model (LSTM) run as a 10 Hz arm",
    )
    .register::<policy::PolicyActor>(
        "soft_arm.policy",
        "TRPO policy (13-64-64-6) tracking the test shapes, hot-swapped",
    )
    .register::<trainer::Trainer>(
        "soft_arm.trainer",
        "records babbling, fits Table I's forward models, trains TRPO in the learned arm, async",
    )
    .register::<study::Study>(
        "soft_arm.study",
        "runs the paper's experiments and prints Tables I and IV–VII",
    );
}

/// The random generator every function here takes.
pub type Rng = rand_chacha::ChaCha8Rng;

/// A seeded [`Rng`] (for tests and benches).
pub fn seeded(seed: u64) -> Rng {
    rand::SeedableRng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests;
