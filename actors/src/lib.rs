//! The actor kinds a topology can name, one folder per system.
//!
//! Map of the crate:
//! - [`demo`]: a mass–spring–damper plant under PID control; the generic system the runtime's
//!   own tests and benches use, independent of any paper.
//! - [`h2arm`]: the H₂Arm reaching study (BSP teacher, GRU behavioural cloning).
//! - [`continuum`]: the continuum robot (augmented neural ODE from 25 samples, MPPI control).
//! - [`soft_arm`]: the AM-I-Support soft arm (a calibrated pneumatic plant, forward models
//!   learned from motor babbling, a TRPO policy trained inside the learned model).
//! - [`bimanual`]: two UR5 arms on a torso doing peg-in-hole (Newton–Euler dynamics, rapier
//!   contacts, operational-space control), implicit behavioural cloning with energy models.
//! - [`ground_robot`]: a car-like robot in a maze with a 2-D LIDAR, a ConvNet → LSTM steering
//!   policy cloned from a human-like driver, against five classical learners.
//! - [`fastmath`]: the fast `exp` the networks' activations share.
//! - [`nn`]: the learning library the systems share: layers (MLP, GRU, LSTM) with
//!   allocation-free inference and candle training, one weights-file type, the training glue.
//! - [`rl`]: on-policy reinforcement learning (TRPO of a Gaussian policy over vectorised
//!   environments), for the soft arm's pressure policy.
//!
//! [`registry`] returns every kind, as `runtime kinds` lists them.

pub mod bimanual;
pub mod continuum;
pub mod demo;
pub mod fastmath;
pub mod ground_robot;
pub mod h2arm;
pub mod nn;
#[cfg(test)]
mod oracle;
pub mod rl;
pub mod soft_arm;

use runtime_core::Registry;

/// The report of a recorded run of whichever system the recording holds, if any.
pub fn report(messages: &[runtime_core::record::Recorded]) -> Option<runtime_core::report::Report> {
    h2arm::figures::report(messages)
        .or_else(|| soft_arm::figures::report(messages))
        .or_else(|| ground_robot::figures::report(messages))
}

/// Every actor kind of this crate.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    demo::register(&mut r);
    h2arm::register(&mut r);
    continuum::register(&mut r);
    soft_arm::register(&mut r);
    bimanual::register(&mut r);
    ground_robot::register(&mut r);
    r
}
