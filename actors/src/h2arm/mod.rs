//! H₂Arm: a low-cost tendon-driven arm with a wrist camera, taught by belief-space planning and
//! cloned into GRU policies (Bonsignorio et al., `../shared/papers/h2arm-dl-bsp.txt`).

pub mod kinematics;
pub mod msgs;
pub mod noise;
pub mod plant;
pub mod task;

use runtime_core::Registry;

/// Registers the H₂Arm kinds.
pub fn register(r: &mut Registry) {
    r.register::<plant::Plant>("h2arm.plant", "tendon-driven 4-DOF arm with slack, dead zone and non-repeatable gain");
}
