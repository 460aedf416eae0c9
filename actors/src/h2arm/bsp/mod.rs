//! Belief-space planning (Platt et al. 2010), the teacher of the study.
//!
//! - [`belief`]: the belief dynamics under the maximum-likelihood-observation assumption and
//!   the direct-transcription optimiser (pure functions, testable alone);
//! - [`planner`]: the slow `async` actor that plans from the current belief on request;
//! - [`tracker`]: the per-step actor that follows the plan with LQR, decides when to replan
//!   (thresholds ξ₁ on the belief, ξ₂ on the Cartesian error) and outputs the Cartesian
//!   velocity η* that the LLC turns into motor speeds.

pub mod belief;
pub mod planner;
pub mod tracker;
