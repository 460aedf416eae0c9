//! The multi-backbone continuum robot: what the rods do to the backbone and where the tip goes.
//!
//! A central flexible backbone carries four rods at distance `d` from its axis, fixed at the end
//! spacer. The three inputs are rod displacements `q = [q₀, q_x, q_y]` (m): `q₀` pushes all rods
//! (the backbone extends, `ℓ = ℓ₀ + q₀`), `q_x` and `q_y` push one rod of the x (y) pair and pull
//! the other. A length difference bends the backbone: a total bending angle `θ = Δ/d`, spread
//! over the length, gives the curvature vector `u = [−q_y, q_x, 0]/(d·ℓ)` (so that `q_x > 0`
//! bends the tip towards +x). The backbone is the Cosserat-rod kinematics of the paper's
//! appendix (eq. 11),
//!
//! `r′(s) = R(s) e₃`,  `R′(s) = R(s) [u(s)]ₓ`,  `r(0) = 0`, `R(0) = I`,
//!
//! integrated exactly over `segments` pieces of constant curvature (Rodrigues), tip `x = r(ℓ)`.
//!
//! Not everything is that clean on the real robot, and the learned models should not get a
//! textbook map for free: friction between rods and spacers makes the curvature larger near
//! the base than at the tip (`taper`), bending shortens the backbone a little (`coupling`),
//! each rod has some play between motor and tip (`backlash`), and the motors follow their
//! set-points with a time constant and a rate limit inside hard position limits.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::Deserialize;

use runtime_core::ParamError;

/// A 3-vector.
pub type V3 = [f64; 3];

/// The robot's build and its actuators.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// Backbone length at `q₀ = 0`, m.
    #[serde(default = "d::length")]
    pub length_m: f64,
    /// Distance of the rods from the backbone axis, m.
    #[serde(default = "d::rod_offset")]
    pub rod_offset_m: f64,
    /// Limits of the extension `q₀`, m.
    #[serde(default = "d::extension")]
    pub extension_limits_m: [f64; 2],
    /// Limit of `|q_x|`, `|q_y|`, m.
    #[serde(default = "d::bend")]
    pub bend_limit_m: f64,
    /// Fastest rod motion, m/s.
    #[serde(default = "d::rate")]
    pub rate_limit_m_s: f64,
    /// Time constant of the motors' position loops, s.
    #[serde(default = "d::tau")]
    pub motor_time_constant_s: f64,
    /// Play of each rod between motor and tip, m.
    #[serde(default = "d::backlash")]
    pub backlash_m: f64,
    /// Curvature is `(1 + taper·(½ − s/ℓ))` times the mean: larger at the base.
    #[serde(default = "d::taper")]
    pub taper: f64,
    /// Backbone shortening per metre of rod difference `|(q_x, q_y)|`.
    #[serde(default = "d::coupling")]
    pub coupling: f64,
    /// Pieces of constant curvature the backbone is integrated over.
    #[serde(default = "d::segments")]
    pub segments: usize,
}

mod d {
    pub fn length() -> f64 {
        0.10
    }
    pub fn rod_offset() -> f64 {
        0.005
    }
    pub fn extension() -> [f64; 2] {
        [-0.008, 0.025]
    }
    pub fn bend() -> f64 {
        0.006
    }
    pub fn rate() -> f64 {
        0.003
    }
    pub fn tau() -> f64 {
        0.05
    }
    pub fn backlash() -> f64 {
        0.000_02
    }
    pub fn taper() -> f64 {
        0.3
    }
    pub fn coupling() -> f64 {
        0.1
    }
    pub fn segments() -> usize {
        16
    }
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            length_m: d::length(),
            rod_offset_m: d::rod_offset(),
            extension_limits_m: d::extension(),
            bend_limit_m: d::bend(),
            rate_limit_m_s: d::rate(),
            motor_time_constant_s: d::tau(),
            backlash_m: d::backlash(),
            taper: d::taper(),
            coupling: d::coupling(),
            segments: d::segments(),
        }
    }
}

impl RobotParams {
    /// Checks that the robot can exist (positive sizes, limits that keep the backbone long).
    pub fn validate(&self, prefix: &str) -> Result<(), ParamError> {
        let f = |name: &str| format!("{prefix}{name}");
        ParamError::positive(&f("length_m"), self.length_m)?;
        ParamError::positive(&f("rod_offset_m"), self.rod_offset_m)?;
        ParamError::positive(&f("bend_limit_m"), self.bend_limit_m)?;
        ParamError::positive(&f("rate_limit_m_s"), self.rate_limit_m_s)?;
        ParamError::positive(&f("motor_time_constant_s"), self.motor_time_constant_s)?;
        ParamError::non_negative(&f("backlash_m"), self.backlash_m)?;
        ParamError::non_negative(&f("coupling"), self.coupling)?;
        let [lo, hi] = self.extension_limits_m;
        if !(lo.is_finite()
            && hi.is_finite()
            && lo < hi
            && self.length_m + lo > 0.2 * self.length_m)
        {
            return Err(ParamError::new(
                f("extension_limits_m"),
                "expected [lo, hi] with lo < hi and a backbone of at least 20 % of its length",
            ));
        }
        if !(self.taper.is_finite() && self.taper.abs() < 1.5) {
            return Err(ParamError::new(f("taper"), "expected |taper| < 1.5"));
        }
        if !(1..=1000).contains(&self.segments) {
            return Err(ParamError::new(f("segments"), "expected 1..=1000"));
        }
        Ok(())
    }

    /// Lowest input of each rod channel.
    pub fn lower(&self) -> V3 {
        [
            self.extension_limits_m[0],
            -self.bend_limit_m,
            -self.bend_limit_m,
        ]
    }

    /// Highest input of each rod channel.
    pub fn upper(&self) -> V3 {
        [
            self.extension_limits_m[1],
            self.bend_limit_m,
            self.bend_limit_m,
        ]
    }

    /// `q` clamped into the actuator limits.
    pub fn clamp(&self, q: &V3) -> V3 {
        let (lo, hi) = (self.lower(), self.upper());
        [
            q[0].clamp(lo[0], hi[0]),
            q[1].clamp(lo[1], hi[1]),
            q[2].clamp(lo[2], hi[2]),
        ]
    }
}

/// The backbone's shape for rod displacements `q` (at the tip, after backlash): the points
/// `r(s)` at the segment ends, base first, tip last.
pub fn backbone(p: &RobotParams, q: &V3, points: &mut Vec<V3>) {
    points.clear();
    let bend = Vector2::new(q[1], q[2]).norm();
    let length = p.length_m + q[0] - p.coupling * bend;
    let mean = [
        -q[2] / (p.rod_offset_m * length),
        q[1] / (p.rod_offset_m * length),
    ];
    let n = p.segments.max(1);
    let h = length / n as f64;
    let (mut r, mut rot) = (Vector3::zeros(), Matrix3::identity());
    points.push(r.into());
    for k in 0..n {
        let s = (k as f64 + 0.5) * h;
        let gain = 1.0 + p.taper * (0.5 - s / length);
        let (wx, wy) = (gain * mean[0], gain * mean[1]);
        let w = Vector2::new(wx, wy).norm();
        // Local frame: rotation by φ = w·h about a = (wx, wy, 0)/w, and the arc's chord
        // ∫₀ʰ exp([w]ₓ σ) e₃ dσ = (sin φ/w) e₃ + ((1 − cos φ)/w) (a × e₃).
        let phi = w * h;
        let (chord, local) = if phi < 1e-9 {
            let chord = Vector3::new(0.5 * wy * h * h, -0.5 * wx * h * h, h);
            #[rustfmt::skip]
            let local = Matrix3::new(
                1.0, 0.0, wy * h,
                0.0, 1.0, -wx * h,
                -wy * h, wx * h, 1.0,
            );
            (chord, local)
        } else {
            let (ax, ay) = (wx / w, wy / w);
            let (s_, c) = (phi.sin(), phi.cos());
            let v = 1.0 - c;
            // a × e₃ = (ay, −ax, 0).
            let chord = Vector3::new(v / w * ay, -v / w * ax, s_ / w);
            // Rodrigues: I + sin φ [a]ₓ + (1 − cos φ) [a]ₓ², a = (ax, ay, 0).
            #[rustfmt::skip]
            let local = Matrix3::new(
                1.0 - v * ay * ay, v * ax * ay, s_ * ay,
                v * ax * ay, 1.0 - v * ax * ax, -s_ * ax,
                -s_ * ay, s_ * ax, c,
            );
            (chord, local)
        };
        r += rot * chord;
        rot *= local;
        points.push(r.into());
    }
}

/// Tip position for rod displacements `q` at the tip.
pub fn tip(p: &RobotParams, q: &V3) -> V3 {
    let mut points = Vec::with_capacity(p.segments + 1);
    backbone(p, q, &mut points);
    points.last().copied().unwrap_or([0.0, 0.0, p.length_m])
}

/// The motors and rods: where each rod is, at the motor (the encoder) and at the tip.
#[derive(Clone, Debug, PartialEq)]
pub struct Actuators {
    /// Motor-side rod displacements (what the encoders read), m.
    pub motor: V3,
    /// Tip-side rod displacements (after the play), m.
    pub rod: V3,
}

impl Actuators {
    /// At rest, all rods at zero.
    pub fn rest() -> Self {
        Self {
            motor: [0.0; 3],
            rod: [0.0; 3],
        }
    }

    /// Advances the motors `dt` seconds towards `set_point` (clamped into the limits): first
    /// order with the rate limit, then the play.
    pub fn step(&mut self, p: &RobotParams, set_point: &V3, dt: f64) {
        let target = p.clamp(set_point);
        let max_step = p.rate_limit_m_s * dt;
        let alpha = 1.0 - (-dt / p.motor_time_constant_s).exp();
        for i in 0..3 {
            let want = alpha * (target[i] - self.motor[i]);
            self.motor[i] += want.clamp(-max_step, max_step);
            let gap = self.motor[i] - self.rod[i];
            if gap > p.backlash_m {
                self.rod[i] = self.motor[i] - p.backlash_m;
            } else if gap < -p.backlash_m {
                self.rod[i] = self.motor[i] + p.backlash_m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_backbone_points_up_and_extends() {
        let p = RobotParams::default();
        let x = tip(&p, &[0.0; 3]);
        assert!((x[2] - p.length_m).abs() < 1e-12 && x[0].abs() < 1e-12 && x[1].abs() < 1e-12);
        let x = tip(&p, &[0.01, 0.0, 0.0]);
        assert!((x[2] - p.length_m - 0.01).abs() < 1e-12);
    }

    #[test]
    fn constant_curvature_gives_the_arc() {
        // No taper, no coupling: a circular arc of angle θ = Δ/d.
        let p = RobotParams {
            taper: 0.0,
            coupling: 0.0,
            segments: 7,
            ..RobotParams::default()
        };
        let q = [0.0, 0.004, 0.0];
        let theta = q[1] / p.rod_offset_m;
        let radius = p.length_m / theta;
        let x = tip(&p, &q);
        let expected = [radius * (1.0 - theta.cos()), 0.0, radius * theta.sin()];
        for i in 0..3 {
            assert!((x[i] - expected[i]).abs() < 1e-12, "{x:?} vs {expected:?}");
        }
        // The y pair bends towards +y, and the backbone keeps its length.
        let y = tip(&p, &[0.0, 0.0, 0.004]);
        assert!((y[1] - expected[0]).abs() < 1e-12 && y[0].abs() < 1e-12);
        let mut pts = Vec::new();
        backbone(&p, &[0.0, 0.003, -0.002], &mut pts);
        let arc: f64 = pts
            .windows(2)
            .map(|w| {
                let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .sum();
        // Chords of 7 arcs are a little shorter than the length.
        assert!(arc < p.length_m && arc > 0.999 * p.length_m, "{arc}");
    }

    /// The hand-written backbone this module replaced, kept as the oracle of its bits.
    fn backbone_before(p: &RobotParams, q: &V3) -> Vec<V3> {
        type M3 = [[f64; 3]; 3];
        let mat_mul = |a: &M3, b: &M3| -> M3 {
            std::array::from_fn(|i| {
                std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum())
            })
        };
        let mat_vec = |a: &M3, v: &V3| -> V3 {
            std::array::from_fn(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
        };
        let mut points = Vec::new();
        let bend = (q[1] * q[1] + q[2] * q[2]).sqrt();
        let length = p.length_m + q[0] - p.coupling * bend;
        let mean = [
            -q[2] / (p.rod_offset_m * length),
            q[1] / (p.rod_offset_m * length),
        ];
        let n = p.segments.max(1);
        let h = length / n as f64;
        let (mut r, mut rot): (V3, M3) = (
            [0.0; 3],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        );
        points.push(r);
        for k in 0..n {
            let s = (k as f64 + 0.5) * h;
            let gain = 1.0 + p.taper * (0.5 - s / length);
            let (wx, wy) = (gain * mean[0], gain * mean[1]);
            let w = (wx * wx + wy * wy).sqrt();
            let phi = w * h;
            let (step, local): (V3, M3) = if phi < 1e-9 {
                ([0.5 * wy * h * h, -0.5 * wx * h * h, h], {
                    let mut m = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
                    m[0][2] = wy * h;
                    m[1][2] = -wx * h;
                    m[2][0] = -wy * h;
                    m[2][1] = wx * h;
                    m
                })
            } else {
                let (ax, ay) = (wx / w, wy / w);
                let (s_, c) = (phi.sin(), phi.cos());
                let v = 1.0 - c;
                let chord = [v / w * ay, -v / w * ax, s_ / w];
                let m = [
                    [1.0 - v * ay * ay, v * ax * ay, s_ * ay],
                    [v * ax * ay, 1.0 - v * ax * ax, -s_ * ax],
                    [-s_ * ay, s_ * ax, c],
                ];
                (chord, m)
            };
            let d = mat_vec(&rot, &step);
            r = [r[0] + d[0], r[1] + d[1], r[2] + d[2]];
            rot = mat_mul(&rot, &local);
            points.push(r);
        }
        points
    }

    #[test]
    fn the_backbone_keeps_the_hand_written_bits() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut points = Vec::new();
        for case in 0..400 {
            let p = RobotParams {
                taper: [0.0, 0.3, -0.7][case % 3],
                segments: [1, 7, 16][case % 3],
                ..RobotParams::default()
            };
            // Rods within the limits, some exactly straight (the small-angle branch).
            let mut q: V3 = std::array::from_fn(|i| rng.random_range(p.lower()[i]..p.upper()[i]));
            if case % 4 == 0 {
                q[1 + case % 2] = 0.0;
            }
            if case % 8 == 0 {
                q = [q[0], 0.0, -0.0];
            }
            backbone(&p, &q, &mut points);
            let bits =
                |pts: &[V3]| -> Vec<u64> { pts.iter().flatten().map(|v| v.to_bits()).collect() };
            assert_eq!(bits(&points), bits(&backbone_before(&p, &q)), "q = {q:?}");
        }
    }

    #[test]
    fn motors_respect_rate_limits_and_bounds() {
        let p = RobotParams::default();
        let mut a = Actuators::rest();
        a.step(&p, &[1.0, -1.0, 0.0], 0.01);
        assert!((a.motor[0] - p.rate_limit_m_s * 0.01).abs() < 1e-15);
        for _ in 0..2000 {
            a.step(&p, &[1.0, -1.0, 0.0], 0.01);
        }
        assert!((a.motor[0] - p.upper()[0]).abs() < 1e-9);
        assert!((a.motor[1] - p.lower()[1]).abs() < 1e-9);
        // The tip side lags by the play.
        assert!((a.motor[0] - a.rod[0] - p.backlash_m).abs() < 1e-12);
    }
}
