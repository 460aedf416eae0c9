//! Continuum: a multi-backbone continuum robot modelled by an augmented neural ODE learned from
//! 25 scattered samples and steered by MPPI (Kasaei et al., `../shared/papers/anode-mppi.txt`).
//!
//! Map: [`robot`] (backbone and actuators), [`demos`] (the operator's demonstrations),
//! [`solver`] (RK4, ABM4), [`mlp`] (networks), [`model`] (ANODE, NODE, MLP, NARX: weights and
//! batched inference; [`gpu`] runs it on an NVIDIA GPU with the `cuda` feature), [`train`]
//! (candle training), [`mppi`] (the controller's optimiser),
//! [`paths`] (the experiments' references); the actors [`rig`] (plant, camera, operator),
//! [`trainer`], [`controller`] and [`study`] (+ [`report`]), with [`msgs`] shared.
//!
//! Why a second system at all: H₂Arm is a camera-servoing arm cloned from a teacher; this one
//! learns a forward model from a few samples and plans with it. Both run on the same actor,
//! port, topology and executor abstractions without either shaping them.
//! See `docs/continuum.md` for the models and their parameters.

// Index loops read as the small matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

pub mod controller;
pub mod demos;
pub mod gpu;
pub mod model;
pub mod mppi;
pub mod msgs;
pub mod paths;
pub mod report;
pub mod rig;
pub mod robot;
pub mod solver;
pub mod study;
pub mod train;
pub mod trainer;

use runtime_core::Registry;

/// Registers the continuum kinds.
pub fn register(r: &mut Registry) {
    r.register::<rig::Plant>(
        "continuum.plant",
        "multi-backbone continuum robot: Cosserat backbone, rods with play, rate-limited motors",
    )
    .register::<rig::Camera>("continuum.camera", "tip marker camera with Gaussian noise")
    .register::<rig::OperatorActor>(
        "continuum.operator",
        "operator-like rod demonstrations while the study collects",
    )
    .register::<trainer::Trainer>(
        "continuum.trainer",
        "records demonstrations, trains ANODE (25 points), MLP and NARX (candle), async",
    )
    .register::<controller::Controller>(
        "continuum.controller",
        "MPPI over a learned model (Jacobian or full rollouts), or open loop J⁺",
    )
    .register::<study::Study>(
        "continuum.study",
        "runs the paper's experiments and prints its Tables 1–3",
    );
}

/// The random generator every function here takes.
pub type Rng = rand_chacha::ChaCha8Rng;

/// A seeded [`Rng`] (for tests and benches, which need not depend on `rand` themselves).
pub fn seeded(seed: u64) -> Rng {
    rand::SeedableRng::seed_from_u64(seed)
}
