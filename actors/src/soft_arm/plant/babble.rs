//! Motor babbling (§III-A): a clipped random walk of the six set-points.
//!
//! `τ_{k+1} = clip(τ_k + Δτ, 0, 350 kPa)`, each chamber's `Δτ` uniform in ±`max_delta_kpa`
//! (the paper: ±20 % of the 350 kPa range, ±70 kPa, per 0.1 s step). The walk clips rather than
//! reflects, so it dwells at the bounds now and then — as the paper's does, and what takes the
//! arm to its babbled extremes. The calibration and the system's babbler share this one step.

use rand::RngExt;

use super::USED_KPA;

/// The paper's babbling step, ±20 % of the 0–350 kPa range, kPa.
pub const BABBLE_DELTA_KPA: f64 = 0.2 * USED_KPA;

/// One babbling step of the set-points `tau` (kPa), each moved by a uniform draw in
/// ±`max_delta_kpa` and clipped into 0..=350 kPa; a non-finite or non-positive delta only clips.
pub fn babble_step(tau: &mut [f64; 6], rng: &mut impl rand::Rng, max_delta_kpa: f64) {
    let delta = if max_delta_kpa.is_finite() && max_delta_kpa > 0.0 {
        max_delta_kpa
    } else {
        0.0
    };
    for t in tau.iter_mut() {
        let step = (2.0 * rng.random::<f64>() - 1.0) * delta;
        let next = *t + step;
        // A NaN set-point (not from this walk) goes back to rest rather than through the clip.
        *t = if next.is_nan() {
            0.0
        } else {
            next.clamp(0.0, USED_KPA)
        };
    }
}
