//! The AM-I-Support soft arm (Centurelli et al., *Closed-loop Dynamic Control of a Soft
//! Manipulator using Deep Reinforcement Learning*): the physics the learned forward model and
//! the TRPO policy are tested against.
//!
//! The paper's robot is hardware; here it is a [`plant`] calibrated to the figures the paper
//! gives (steady-state extremes, the babbled task space, the payload's shrink of it), with the
//! lag its forward-model study implies, and a [`mocap`] sensor that sees it the way the VICON
//! did (a centroid of three noisy markers per tracked section). `docs/soft_arm.md` prints each
//! figure beside the paper's.

pub mod mocap;
pub mod plant;
