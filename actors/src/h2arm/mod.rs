//! H₂Arm: a low-cost tendon-driven arm with a wrist camera, taught by belief-space planning and
//! cloned into GRU policies (Bonsignorio et al., `../shared/papers/h2arm-dl-bsp.txt`).
//!
//! Map: [`plant`] (the arm), [`camera`] (+ [`noise`], Pierson–Moskowitz), [`ekf`], [`bsp`]
//! (planner and tracker), [`llc`] (actuator), [`gru`] + [`bc`] (networks and cloning), [`policy`],
//! [`trainer`], [`study`] (+ [`report`]), with [`kinematics`], [`task`] and [`msgs`] shared.
//! See `docs/h2arm.md` for the models and their parameters.

// Index loops read as the small matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

pub mod bc;
pub mod bsp;
pub mod camera;
pub mod drill;
pub mod ekf;
pub mod figures;
pub mod gru;
pub mod kinematics;
pub mod llc;
pub mod msgs;
pub mod noise;
pub mod plant;
pub mod policy;
pub mod report;
pub mod study;
pub mod task;
pub mod trainer;
pub mod weights_source;

use runtime_core::Registry;

/// Registers the H₂Arm kinds.
pub fn register(r: &mut Registry) {
    r.register::<plant::Plant>(
        "h2arm.plant",
        "tendon-driven 4-DOF arm with slack, dead zone and non-repeatable gain",
    )
    .register::<camera::Camera>(
        "h2arm.camera",
        "wrist camera: blob position with estimation error and Pierson–Moskowitz noise",
    )
    .register::<ekf::Estimator>(
        "h2arm.ekf",
        "EKF over the blob error, predicted by dead reckoning",
    )
    .register::<llc::LowLevelControl>(
        "h2arm.llc",
        "low-level control: IK, motor model, saturation, watchdog",
    )
    .register::<bsp::planner::Planner>(
        "bsp.planner",
        "belief-space planner (direct transcription), async",
    )
    .register::<bsp::tracker::Tracker>(
        "bsp.tracker",
        "follows the BSP plan with LQR, requests replans past ξ₁/ξ₂",
    )
    .register::<policy::Policy>(
        "gru.policy",
        "stacked-GRU policy over the regressor of the last l errors",
    )
    .register::<trainer::Trainer>(
        "bc.trainer",
        "behavioural cloning of the teacher's trajectories (candle), async",
    )
    .register::<study::Study>(
        "h2arm.study",
        "runs the paper's episodes and prints its Table 1",
    )
    .register::<drill::Drill>(
        "h2arm.drill",
        "a synthetic camera that keeps a policy model acting every tick",
    )
    .register::<weights_source::WeightsSource>(
        "bc.weights_source",
        "offers freshly initialised, versioned weights for each policy model every tick",
    );
}
