//! The motion-capture sensor: each tracked point is the centroid of three markers (§II).
//!
//! The VICON tracks a section of the body by three markers on a ring around it and reports
//! their triangle's centroid. On a ring at 120° the centroid is the section's centre, so the
//! markers add nothing but noise — Gaussian per marker and axis, so the tracked point's noise is
//! σ/√3 per axis — yet placing them on the section's frame keeps the sensor honest if the ring
//! or the marker layout changes. The rate (10 Hz) is the actor's business, not this module's.

use nalgebra::{Isometry3, Point3};
use serde::Deserialize;

use runtime_core::ParamError;
use runtime_core::actor::gaussian;

use super::plant::Points;

/// The markers and their noise.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MocapParams {
    /// Radius of the marker ring around the body, m. Ours: a module's outer radius (the
    /// chambers at 28.8 mm from the axis plus their wall).
    #[serde(default = "default_ring_radius")]
    pub ring_radius_m: f64,
    /// Standard deviation of each marker's position per axis, m. Ours: a VICON's order.
    #[serde(default = "default_noise")]
    pub noise_m: f64,
}

fn default_ring_radius() -> f64 {
    0.040
}

fn default_noise() -> f64 {
    0.0003
}

impl Default for MocapParams {
    fn default() -> Self {
        Self {
            ring_radius_m: default_ring_radius(),
            noise_m: default_noise(),
        }
    }
}

impl MocapParams {
    /// Checks that the ring has a size and the noise is a spread; the error names the field.
    pub fn validate(&self, prefix: &str) -> Result<(), ParamError> {
        ParamError::positive(&format!("{prefix}ring_radius_m"), self.ring_radius_m)?;
        ParamError::non_negative(&format!("{prefix}noise_m"), self.noise_m)
    }
}

/// The centroid of three noisy markers on a ring in the section's plane (local z the body's
/// axis).
fn centroid(section: &Isometry3<f64>, p: &MocapParams, rng: &mut impl rand::Rng) -> [f64; 3] {
    let mut sum = [0.0; 3];
    for k in 0..3 {
        let angle = k as f64 * std::f64::consts::TAU / 3.0;
        let (s, c) = angle.sin_cos();
        let marker = section * Point3::new(p.ring_radius_m * c, p.ring_radius_m * s, 0.0);
        for (a, total) in sum.iter_mut().enumerate() {
            *total += marker[a] + p.noise_m * gaussian(rng);
        }
    }
    sum.map(|v| v / 3.0)
}

/// What the cameras report for the sections `[mid-section, tip]` (as
/// [`Plant::sections`](super::plant::Plant::sections) gives them), m.
pub fn observe(
    sections: &[Isometry3<f64>; 2],
    p: &MocapParams,
    rng: &mut impl rand::Rng,
) -> Points {
    let mid = centroid(&sections[0], p, rng);
    let ee = centroid(&sections[1], p, rng);
    Points { ee, mid }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;
    use crate::soft_arm::plant::{Plant, PlantParams};

    fn bent_plant() -> Plant {
        let mut plant = Plant::new(&PlantParams::default(), 0.0).expect("defaults are valid");
        plant
            .command(&[300.0, 0.0, 100.0, 0.0, 320.0, 0.0])
            .expect("in range");
        plant.advance(3.0);
        plant
    }

    #[test]
    fn without_noise_the_centroid_is_the_section_centre() {
        let plant = bent_plant();
        let p = MocapParams {
            noise_m: 0.0,
            ..MocapParams::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let seen = observe(&plant.sections(), &p, &mut rng);
        let truth = plant.points();
        for a in 0..3 {
            assert!((seen.ee[a] - truth.ee[a]).abs() < 1e-12);
            assert!((seen.mid[a] - truth.mid[a]).abs() < 1e-12);
        }
        // The arm is bent, so the rings are tilted: the markers are not in a horizontal plane.
        let tilt = plant.sections()[1].rotation * nalgebra::Vector3::z();
        assert!(tilt.z.abs() < 0.95, "{tilt:?}");
    }

    #[test]
    fn centroid_noise_is_unbiased_with_a_third_of_the_marker_variance() {
        let plant = bent_plant();
        let p = MocapParams::default();
        let sections = plant.sections();
        let truth = plant.points();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let n = 20_000;
        let (mut sum, mut sq) = ([0.0; 6], [0.0; 6]);
        for _ in 0..n {
            let seen = observe(&sections, &p, &mut rng);
            for a in 0..3 {
                let e = [seen.ee[a] - truth.ee[a], seen.mid[a] - truth.mid[a]];
                for (k, e) in e.into_iter().enumerate() {
                    sum[3 * k + a] += e;
                    sq[3 * k + a] += e * e;
                }
            }
        }
        let expected = p.noise_m / 3f64.sqrt();
        for k in 0..6 {
            let mean = sum[k] / n as f64;
            let sd = (sq[k] / n as f64 - mean * mean).sqrt();
            assert!(
                mean.abs() < 4.0 * expected / (n as f64).sqrt(),
                "{k}: mean {mean}"
            );
            assert!(
                (sd / expected - 1.0).abs() < 0.03,
                "{k}: sd {sd} vs {expected}"
            );
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = MocapParams {
            ring_radius_m: 0.0,
            ..MocapParams::default()
        };
        assert_eq!(
            p.validate("mocap.").unwrap_err().field,
            "mocap.ring_radius_m"
        );
        let p = MocapParams {
            noise_m: -1.0,
            ..MocapParams::default()
        };
        assert_eq!(p.validate("mocap.").unwrap_err().field, "mocap.noise_m");
        assert!(MocapParams::default().validate("").is_ok());
    }
}
