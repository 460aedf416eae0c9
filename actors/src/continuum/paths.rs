//! The experiments' references (paper §3.1 and §4): static targets, the five shapes, the helix
//! with obstacles, and the ablation's seen and unseen eights.
//!
//! Each is a tip position as a function of the time since the episode began. Every episode
//! starts with a lead-in of [`LEAD_IN_S`] during which the reference holds its first point, so
//! the robot can travel there from rest ([`UNSEEN_LEAD_IN_S`] for the unseen eight, whose first
//! point is 21 mm of rod away: 11 s at the controller's speed bound); the lead-in is not scored (static targets are scored
//! from the start: settling is what they measure). Planar shapes lie in the plane
//! `z = PLANE_Z`, centred on the axis.

use std::f64::consts::{PI, TAU};

use nalgebra::{Matrix3, Vector3};

use super::mppi::damped_pinv;
use super::robot::{RobotParams, V3, tip};

/// Unscored lead-in of trajectory episodes, s.
pub const LEAD_IN_S: f64 = 5.0;
/// Unscored lead-in of the unseen eight, s.
pub const UNSEEN_LEAD_IN_S: f64 = 15.0;
/// Height of the planar shapes, m.
pub const PLANE_Z: f64 = 0.095;

/// One of the experiments' references.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Scenario {
    /// A static target (which one: the episode's `target`).
    Static = 0,
    /// Square, side 0.06 m, in 80 s.
    Square = 1,
    /// Circle, radius 0.03 m, in 60 s.
    Circle = 2,
    /// Equilateral triangle, side 0.06 m, in 60 s.
    Triangle = 3,
    /// Eight, a = 0.03, b = 0.05, T = 100 s, for 120 s (the paper's).
    Eight = 4,
    /// Helix along z, radius 0.03 m, pitch 0.02 m, 1.25 turns of 60 s.
    Helix = 5,
    /// The helix near the workspace border, with two obstacles beside it.
    ObstacleHelix = 6,
    /// Ablation, seen: an eight in the x–y plane well inside the demonstration space
    /// (a = 0.015, b = 0.025, T = 100 s).
    SeenEight = 7,
    /// Ablation, unseen: a 3-D eight over the feasible space (a = 0.04, b = 0.05, z ± 0.012).
    UnseenEight = 8,
}

impl Scenario {
    /// Every scenario, by number.
    pub const ALL: [Scenario; 9] = [
        Scenario::Static,
        Scenario::Square,
        Scenario::Circle,
        Scenario::Triangle,
        Scenario::Eight,
        Scenario::Helix,
        Scenario::ObstacleHelix,
        Scenario::SeenEight,
        Scenario::UnseenEight,
    ];

    /// The scenario numbered `n`.
    pub fn from_u32(n: u32) -> Option<Self> {
        Self::ALL.get(n as usize).copied()
    }

    /// Its name in topologies and tables.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Static => "static",
            Scenario::Square => "square",
            Scenario::Circle => "circle",
            Scenario::Triangle => "triangle",
            Scenario::Eight => "eight",
            Scenario::Helix => "helix",
            Scenario::ObstacleHelix => "obstacle_helix",
            Scenario::SeenEight => "seen_eight",
            Scenario::UnseenEight => "unseen_eight",
        }
    }

    /// The scenario named `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Scored duration (after the lead-in for trajectories), s.
    pub fn duration_s(self) -> f64 {
        match self {
            Scenario::Static => 15.0,
            Scenario::Square => 80.0,
            Scenario::Circle | Scenario::Triangle => 60.0,
            Scenario::Eight | Scenario::SeenEight | Scenario::UnseenEight => 120.0,
            Scenario::Helix | Scenario::ObstacleHelix => 75.0,
        }
    }

    /// Unscored lead-in, s.
    pub fn lead_in_s(self) -> f64 {
        match self {
            Scenario::Static => 0.0,
            Scenario::UnseenEight => UNSEEN_LEAD_IN_S,
            _ => LEAD_IN_S,
        }
    }

    /// The obstacles of the scenario.
    pub fn obstacles(self) -> &'static [V3] {
        const HELIX_OBSTACLES: [V3; 2] = obstacle_points();
        if self == Scenario::ObstacleHelix {
            &HELIX_OBSTACLES
        } else {
            &[]
        }
    }

    /// The reference `t` seconds after the episode began (`target` picks the static target).
    pub fn reference(self, target: usize, t: f64) -> V3 {
        let s = (t - self.lead_in_s()).clamp(0.0, self.duration_s());
        match self {
            Scenario::Static => STATIC_TARGETS[target % STATIC_TARGETS.len()],
            Scenario::Square => {
                let c = [[0.03, 0.03], [-0.03, 0.03], [-0.03, -0.03], [0.03, -0.03]];
                polygon(&c, s / 80.0)
            }
            Scenario::Circle => {
                let a = TAU * s / 60.0;
                [0.03 * a.cos(), 0.03 * a.sin(), PLANE_Z]
            }
            Scenario::Triangle => {
                let r = 0.06 / 3f64.sqrt();
                let c: Vec<[f64; 2]> = (0..3)
                    .map(|k| {
                        let a = PI / 2.0 + TAU * k as f64 / 3.0;
                        [r * a.cos(), r * a.sin()]
                    })
                    .collect();
                polygon(&c, s / 60.0)
            }
            Scenario::Eight => eight(0.03, 0.05, 100.0, s, PLANE_Z, 0.0),
            Scenario::SeenEight => eight(0.015, 0.025, 100.0, s, 0.0995, 0.0),
            Scenario::UnseenEight => eight(0.04, 0.05, 100.0, s, 0.10, 0.012),
            Scenario::Helix => helix([0.0, 0.0], s),
            Scenario::ObstacleHelix => helix(OBSTACLE_HELIX_CENTRE, s),
        }
    }
}

/// The ten static targets: inside the workspace, some inside the demonstration space, some
/// beyond it.
pub const STATIC_TARGETS: [V3; 10] = [
    [0.0, 0.0, 0.1],
    [0.015, 0.0, 0.099],
    [0.0, -0.02, 0.098],
    [-0.02, 0.01, 0.097],
    [0.01, 0.02, 0.105],
    [0.025, -0.015, 0.094],
    [-0.03, -0.02, 0.092],
    [0.03, 0.025, 0.11],
    [-0.01, 0.035, 0.096],
    [0.0, 0.0, 0.115],
];

const OBSTACLE_HELIX_CENTRE: [f64; 2] = [0.015, 0.0];

/// Two obstacles 6 mm outside the border helix, a quarter and three quarters into its first
/// turn: passing them needs a detour of 4 mm from the reference.
const fn obstacle_points() -> [V3; 2] {
    let (cx, z0, pitch) = (OBSTACLE_HELIX_CENTRE[0], 0.09, 0.02);
    // At a quarter turn the helix is at (cx, 0.03), at three quarters at (cx, −0.03).
    [
        [cx, 0.036, z0 + 0.25 * pitch],
        [cx, -0.036, z0 + 0.75 * pitch],
    ]
}

fn polygon(corners: &[[f64; 2]], fraction: f64) -> V3 {
    let n = corners.len();
    let f = fraction.clamp(0.0, 1.0) * n as f64;
    let k = (f.floor() as usize).min(n - 1);
    let w = f - k as f64;
    let (a, b) = (corners[k], corners[(k + 1) % n]);
    [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), PLANE_Z]
}

fn eight(a: f64, b: f64, period: f64, s: f64, z: f64, dz: f64) -> V3 {
    let w = TAU * s / period;
    [a * w.cos(), 0.5 * b * (2.0 * w).sin(), z + dz * w.cos()]
}

fn helix(centre: [f64; 2], s: f64) -> V3 {
    let turns = s / 60.0;
    let a = TAU * turns;
    [
        centre[0] + 0.03 * a.cos(),
        centre[1] + 0.03 * a.sin(),
        0.09 + 0.02 * turns,
    ]
}

/// Rod inputs that put the true tip at `x`, by damped Newton steps on the robot model, and the
/// distance left between that tip and `x`, m.
pub fn reach(p: &RobotParams, x: &V3) -> (V3, f64) {
    let target = Vector3::from(*x);
    let mut u = [0.0; 3];
    for _ in 0..60 {
        let now = Vector3::from(tip(p, &u));
        let mut j = Matrix3::zeros();
        for c in 0..3 {
            let mut du = u;
            du[c] += 1e-6;
            j.set_column(c, &((Vector3::from(tip(p, &du)) - now) / 1e-6));
        }
        let Some(inv) = damped_pinv(&j, 1e-3) else {
            break;
        };
        u = p.clamp(&(Vector3::from(u) + inv * (target - now)).into());
    }
    let err = (Vector3::from(tip(p, &u)) - target).norm();
    (u, err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_reference_is_reachable_and_the_seen_eight_is_demonstrated() {
        let p = RobotParams::default();
        let demo = super::super::demos::OperatorParams::default();
        for scenario in Scenario::ALL {
            let targets = if scenario == Scenario::Static { 10 } else { 1 };
            for target in 0..targets {
                let total = scenario.lead_in_s() + scenario.duration_s();
                for k in 0..=40 {
                    let x = scenario.reference(target, total * k as f64 / 40.0);
                    let (u, err) = reach(&p, &x);
                    assert!(err < 1e-5, "{scenario:?} {target} at {x:?}: {err}");
                    if scenario == Scenario::SeenEight {
                        // Well inside: within two thirds of the demonstrated box.
                        for i in 0..3 {
                            let (lo, hi) = (demo.lower_m[i], demo.upper_m[i]);
                            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                            assert!((u[i] - mid).abs() <= 2.0 / 3.0 * half, "{u:?}");
                        }
                    }
                }
            }
        }
        // The unseen eight leaves the demonstration space.
        let (u, _) = reach(&p, &Scenario::UnseenEight.reference(0, 0.0));
        assert!(u[0] > demo.upper_m[0], "{u:?}");
    }

    #[test]
    fn every_lead_in_is_long_enough_to_reach_the_first_point_from_rest() {
        // The controller's rod speed bound (`MppiParams::velocity_bound_m_s`'s default).
        let bound = crate::continuum::mppi::MppiParams::default().velocity_bound_m_s;
        let p = RobotParams::default();
        for scenario in Scenario::ALL {
            let (u, _) = reach(&p, &scenario.reference(0, 0.0));
            let travel = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if scenario != Scenario::Static {
                assert!(
                    travel / bound <= 0.75 * scenario.lead_in_s(),
                    "{scenario:?}: {:.1} mm of rod take {:.1} s at the bound",
                    travel * 1e3,
                    travel / bound
                );
            }
        }
    }

    #[test]
    fn shapes_have_their_sizes() {
        let sq = Scenario::Square;
        let a = sq.reference(0, LEAD_IN_S);
        let b = sq.reference(0, LEAD_IN_S + 20.0);
        assert!(((a[0] - b[0]).hypot(a[1] - b[1]) - 0.06).abs() < 1e-12);
        let tri = Scenario::Triangle;
        let a = tri.reference(0, LEAD_IN_S);
        let b = tri.reference(0, LEAD_IN_S + 20.0);
        assert!(((a[0] - b[0]).hypot(a[1] - b[1]) - 0.06).abs() < 1e-12);
        let h = Scenario::Helix;
        let dz = h.reference(0, LEAD_IN_S + 60.0)[2] - h.reference(0, LEAD_IN_S)[2];
        assert!((dz - 0.02).abs() < 1e-12);
        for o in Scenario::ObstacleHelix.obstacles() {
            let nearest = (0..2000)
                .map(|k| {
                    let r =
                        Scenario::ObstacleHelix.reference(0, LEAD_IN_S + 75.0 * k as f64 / 2000.0);
                    (Vector3::from(r) - Vector3::from(*o)).norm()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((0.004..0.01).contains(&nearest), "{nearest}");
        }
    }
}
