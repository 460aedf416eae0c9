//! Operator-like demonstrations: how the training data of the paper (§2.1) came about.
//!
//! An experienced operator moves the rods to move the tip in various directions, inside a
//! demonstration space smaller than what the actuators allow (the paper: rods pushed or pulled
//! up to 3 mm). The [`Operator`] picks a waypoint in that box, drives the rods towards it at a
//! speed of its choosing along a smoothed path, dwells a little, and picks the next one; its
//! set-points go to the motors, and what is recorded is the encoders and the camera's tip at
//! 15 Hz. [`record`] does the same without the actor system (tests, benches).

use nalgebra::Vector3;
use rand::RngExt;
use serde::Deserialize;

use runtime_core::ParamError;
use runtime_core::actor::gaussian;

use super::robot::{Actuators, RobotParams, V3, tip};
use super::train::Sample;

/// Where and how the operator moves.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OperatorParams {
    /// Lowest rod displacements of the demonstration space, m.
    #[serde(default = "d::lower")]
    pub lower_m: [f64; 3],
    /// Highest rod displacements of the demonstration space, m.
    #[serde(default = "d::upper")]
    pub upper_m: [f64; 3],
    /// Slowest and fastest rod speed towards a waypoint, m/s.
    #[serde(default = "d::speed")]
    pub speed_m_s: [f64; 2],
    /// Longest dwell at a waypoint, s.
    #[serde(default = "d::dwell")]
    pub max_dwell_s: f64,
}

mod d {
    pub fn lower() -> [f64; 3] {
        [-0.003, -0.003, -0.003]
    }
    pub fn upper() -> [f64; 3] {
        [0.003, 0.003, 0.003]
    }
    pub fn speed() -> [f64; 2] {
        [0.0005, 0.002]
    }
    pub fn dwell() -> f64 {
        1.0
    }
}

impl Default for OperatorParams {
    fn default() -> Self {
        Self {
            lower_m: d::lower(),
            upper_m: d::upper(),
            speed_m_s: d::speed(),
            max_dwell_s: d::dwell(),
        }
    }
}

impl OperatorParams {
    /// Checks the box and speeds.
    pub fn validate(&self, prefix: &str) -> Result<(), ParamError> {
        for i in 0..3 {
            let (lo, hi) = (self.lower_m[i], self.upper_m[i]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(ParamError::new(
                    format!("{prefix}lower_m/upper_m"),
                    format!("axis {i}: expected lower < upper, found {lo} and {hi}"),
                ));
            }
        }
        let [a, b] = self.speed_m_s;
        if !(a.is_finite() && a > 0.0 && b >= a && b.is_finite()) {
            return Err(ParamError::new(
                format!("{prefix}speed_m_s"),
                "expected 0 < slowest ≤ fastest",
            ));
        }
        ParamError::non_negative(&format!("{prefix}max_dwell_s"), self.max_dwell_s)
    }
}

/// The operator's state: where it is heading and how fast.
#[derive(Clone, Debug, PartialEq)]
pub struct Operator {
    p: OperatorParams,
    set_point: V3,
    waypoint: V3,
    speed: f64,
    dwell_left: f64,
}

impl Operator {
    /// An operator starting with the rods at rest.
    pub fn new(p: OperatorParams) -> Self {
        Self {
            p,
            set_point: [0.0; 3],
            waypoint: [0.0; 3],
            speed: 0.0,
            dwell_left: 0.0,
        }
    }

    /// The next set-point, `dt` seconds after the last.
    pub fn step(&mut self, dt: f64, rng: &mut impl rand::Rng) -> V3 {
        let gap = Vector3::from(self.waypoint) - Vector3::from(self.set_point);
        let dist = gap.norm();
        if dist < 1e-9 {
            if self.dwell_left > 0.0 {
                self.dwell_left -= dt;
            } else {
                self.waypoint =
                    std::array::from_fn(|i| rng.random_range(self.p.lower_m[i]..self.p.upper_m[i]));
                let [lo, hi] = self.p.speed_m_s;
                self.speed = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
                self.dwell_left = rng.random::<f64>() * self.p.max_dwell_s;
            }
        } else {
            // Ease in and out: slow down over the last millimetre.
            let v = self.speed * (dist / 0.001).clamp(0.2, 1.0);
            let s = (v * dt / dist).min(1.0);
            self.set_point = (Vector3::from(self.set_point) + gap * s).into();
        }
        self.set_point
    }
}

/// Records `samples` demonstration samples at `rate_hz` without the actor system: the operator
/// drives the motors (`substeps` motor steps per sample), the encoders and a camera with
/// Gaussian noise of `noise_m` per axis are sampled.
pub fn record(
    robot: &RobotParams,
    operator: &OperatorParams,
    samples: usize,
    rate_hz: f64,
    noise_m: f64,
    rng: &mut impl rand::Rng,
) -> Vec<Sample> {
    let mut op = Operator::new(operator.clone());
    let mut act = Actuators::rest();
    let dt = 1.0 / rate_hz;
    let substeps = 10;
    let mut out = Vec::with_capacity(samples);
    for _ in 0..samples {
        let set_point = op.step(dt, rng);
        for _ in 0..substeps {
            act.step(robot, &set_point, dt / substeps as f64);
        }
        let x = tip(robot, &act.rod);
        let noise: V3 = std::array::from_fn(|_| noise_m * gaussian(rng));
        out.push(Sample {
            u: act.motor,
            x: [x[0] + noise[0], x[1] + noise[1], x[2] + noise[2]],
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn demonstrations_stay_in_the_demonstration_space_and_cover_it() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let op = OperatorParams::default();
        let s = record(&RobotParams::default(), &op, 9100, 15.0, 1e-4, &mut rng);
        assert_eq!(s.len(), 9100);
        for i in 0..3 {
            let lo = s.iter().map(|s| s.u[i]).fold(f64::INFINITY, f64::min);
            let hi = s.iter().map(|s| s.u[i]).fold(f64::NEG_INFINITY, f64::max);
            assert!(lo >= op.lower_m[i].min(0.0) - 1e-9 && hi <= op.upper_m[i] + 1e-9);
            assert!(
                hi - lo > 0.7 * (op.upper_m[i] - op.lower_m[i]),
                "axis {i}: {lo}..{hi}"
            );
        }
    }
}
