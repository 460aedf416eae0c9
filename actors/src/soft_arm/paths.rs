//! The targets the end-effector follows: the paper's test shapes (§V) and the random training
//! paths the policy learns on (§IV-C), with the task space they must stay in.
//!
//! **Test shapes** (each "performed twice", from the robot's rest position, Fig. 7): a circle
//! of radius 150 mm in 17 s, a lemniscate 300 mm wide in 12 s, a wavy circle of radius 150 mm
//! in 20 s, in the plane z = −440 mm; for the payload runs a circle of radius 100 mm ending in
//! the plane z = −460 mm (Fig. 8). The times are for both laps (two laps of the 150 mm circle in
//! 17 s is 111 mm/s, inside the paper's 85–170 mm/s; one lap would be 55 mm/s). Ours, where the
//! paper is silent: the lemniscate is Bernoulli's, the wavy circle's radius swings ±15 mm eight
//! times per lap, the payload circle takes 12 s (the 150 mm circle's speed), the shapes are
//! centred on the base's axis, and a [`LEAD_IN_S`] approach from rest to the shape's first
//! point precedes them (not scored: it is not part of the shape).
//!
//! **Training paths**: straight segments from the rest position through five points drawn
//! from the task space, each at a speed drawn from [`TRAINING_SPEEDS_M_S`] (the paper:
//! "random velocities"); a path with a sample outside the task space is discarded and drawn
//! again, as in the paper. The task space is the set of voxels the babbling's end-effector
//! visited ([`TaskSpace`]).

use std::collections::HashSet;
use std::f64::consts::TAU;

use nalgebra::Vector3;
use rand::RngExt;

/// Approach from rest to the shape's first point, s (ours).
pub const LEAD_IN_S: f64 = 3.0;
/// Speeds of the training paths' segments, m/s (ours: around the paper's 85–170 mm/s).
pub const TRAINING_SPEEDS_M_S: (f64, f64) = (0.05, 0.17);
/// Points drawn per training path (the paper: 5).
pub const TRAINING_POINTS: usize = 5;

/// A test shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum Shape {
    /// Circle, r 150 mm, z −440 mm, two laps in 17 s.
    Circle = 0,
    /// Lemniscate of Bernoulli, 300 mm wide, z −440 mm, two laps in 12 s.
    Lemniscate = 1,
    /// Wavy circle, r 150 ± 15 mm (8 waves), z −440 mm, two laps in 20 s.
    WavyCircle = 2,
    /// Payload circle, r 100 mm, z −460 mm, two laps in 12 s.
    PayloadCircle = 3,
}

impl Shape {
    /// Every shape, by number.
    pub const ALL: [Shape; 4] = [
        Shape::Circle,
        Shape::Lemniscate,
        Shape::WavyCircle,
        Shape::PayloadCircle,
    ];

    /// The shape numbered `n`.
    pub fn from_u32(n: u32) -> Option<Self> {
        Self::ALL.get(n as usize).copied()
    }

    /// Its name in tables.
    pub fn label(self) -> &'static str {
        match self {
            Shape::Circle => "Circumference",
            Shape::Lemniscate => "Lemniscate",
            Shape::WavyCircle => "Wavy Circle",
            Shape::PayloadCircle => "Circle r 100 mm",
        }
    }

    /// Both laps, s.
    pub fn duration_s(self) -> f64 {
        match self {
            Shape::Circle => 17.0,
            Shape::Lemniscate => 12.0,
            Shape::WavyCircle => 20.0,
            Shape::PayloadCircle => 12.0,
        }
    }

    /// The plane, m.
    pub fn plane_z(self) -> f64 {
        match self {
            Shape::PayloadCircle => -0.460,
            _ => -0.440,
        }
    }

    /// The point `s` seconds into the shape (held at its end after both laps).
    pub fn point(self, s: f64) -> [f64; 3] {
        let phase = TAU * 2.0 * (s / self.duration_s()).clamp(0.0, 1.0);
        let z = self.plane_z();
        match self {
            Shape::Circle => [0.150 * phase.cos(), 0.150 * phase.sin(), z],
            Shape::PayloadCircle => [0.100 * phase.cos(), 0.100 * phase.sin(), z],
            Shape::WavyCircle => {
                let r = 0.150 + 0.015 * (8.0 * phase).sin();
                [r * phase.cos(), r * phase.sin(), z]
            }
            Shape::Lemniscate => {
                let (s, c) = phase.sin_cos();
                let d = 1.0 + s * s;
                [0.150 * c / d, 0.150 * s * c / d, z]
            }
        }
    }

    /// The target `t` seconds into an episode that starts at rest at `rest`: the lead-in from
    /// rest to the first point (smooth in time), then the shape.
    pub fn reference(self, rest: &[f64; 3], t: f64) -> [f64; 3] {
        if t >= LEAD_IN_S {
            return self.point(t - LEAD_IN_S);
        }
        let a = (t / LEAD_IN_S).clamp(0.0, 1.0);
        let a = a * a * (3.0 - 2.0 * a);
        let (p, q) = (Vector3::from(*rest), Vector3::from(self.point(0.0)));
        (p + (q - p) * a).into()
    }

    /// Whether `t` seconds into an episode is scored (after the lead-in, within both laps).
    pub fn scored(self, t: f64) -> bool {
        (LEAD_IN_S..=LEAD_IN_S + self.duration_s()).contains(&t)
    }

    /// Episode length, s.
    pub fn episode_s(self) -> f64 {
        LEAD_IN_S + self.duration_s()
    }
}

/// Where the end-effector has been: the voxels babbling visited, grown by one voxel (their
/// 26 neighbours) so that the gaps a finite babbling leaves inside the space do not count as
/// outside it. Ours: the paper does not say how it decided a point was in the task space.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TaskSpace {
    voxel_m: f64,
    /// The visited voxels.
    visited: HashSet<[i32; 3]>,
    /// The visited voxels and their neighbours.
    cells: HashSet<[i32; 3]>,
    /// The visited points' centres, for drawing targets.
    centres: Vec<[f64; 3]>,
}

impl TaskSpace {
    /// The voxels of side `voxel_m` holding any of `points`.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a [f64; 3]>, voxel_m: f64) -> Self {
        let mut space = Self {
            voxel_m,
            ..Self::default()
        };
        for p in points {
            if p.iter().all(|v| v.is_finite()) {
                let c = space.cell(p);
                if space.visited.insert(c) {
                    space
                        .centres
                        .push(c.map(|k| (f64::from(k) + 0.5) * voxel_m));
                }
            }
        }
        for c in &space.visited {
            for d in 0..27 {
                let off = [d % 3 - 1, d / 3 % 3 - 1, d / 9 - 1];
                space
                    .cells
                    .insert([c[0] + off[0], c[1] + off[1], c[2] + off[2]]);
            }
        }
        space
    }

    fn cell(&self, p: &[f64; 3]) -> [i32; 3] {
        p.map(|v| (v / self.voxel_m).floor() as i32)
    }

    /// Whether `p` lies in a visited voxel or next to one.
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        self.cells.contains(&self.cell(p))
    }

    /// Visited voxels.
    pub fn len(&self) -> usize {
        self.visited.len()
    }

    /// Whether nothing was visited.
    pub fn is_empty(&self) -> bool {
        self.visited.is_empty()
    }

    /// A random visited voxel's centre.
    pub fn draw<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> Option<[f64; 3]> {
        if self.centres.is_empty() {
            return None;
        }
        Some(self.centres[rng.random_range(0..self.centres.len())])
    }
}

/// A training path sampled every `dt` seconds: from `rest` through [`TRAINING_POINTS`] points
/// of `space`, at random speeds, every sample inside `space`; `None` after `tries` discarded
/// draws (a space too small or too ragged for straight segments).
pub fn training_path<R: rand::Rng + ?Sized>(
    rest: &[f64; 3],
    space: &TaskSpace,
    dt: f64,
    tries: usize,
    rng: &mut R,
) -> Option<Vec<[f64; 3]>> {
    'draw: for _ in 0..tries {
        let mut path = vec![*rest];
        let mut from = Vector3::from(*rest);
        for _ in 0..TRAINING_POINTS {
            let to = Vector3::from(space.draw(rng)?);
            let speed = rng.random_range(TRAINING_SPEEDS_M_S.0..TRAINING_SPEEDS_M_S.1);
            let steps = (((to - from).norm() / (speed * dt)).ceil() as usize).max(1);
            for k in 1..=steps {
                let p: [f64; 3] = (from + (to - from) * (k as f64 / steps as f64)).into();
                if !space.contains(&p) && k < steps {
                    continue 'draw;
                }
                path.push(p);
            }
            from = to;
        }
        return Some(path);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::soft_arm::seeded;

    fn speed(shape: Shape, s: f64) -> f64 {
        let (a, b) = (shape.point(s), shape.point(s + 1e-3));
        (Vector3::from(b) - Vector3::from(a)).norm() / 1e-3
    }

    #[test]
    fn shapes_have_the_papers_sizes_and_speeds() {
        let extent = |shape: Shape| {
            let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
            for k in 0..=2000 {
                let p = shape.point(shape.duration_s() * k as f64 / 2000.0);
                for i in 0..2 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
            [hi[0] - lo[0], hi[1] - lo[1]]
        };
        assert!((extent(Shape::Circle)[0] - 0.300).abs() < 1e-4);
        assert!(
            (extent(Shape::Lemniscate)[0] - 0.300).abs() < 1e-4,
            "300 mm wide"
        );
        assert!((extent(Shape::PayloadCircle)[1] - 0.200).abs() < 1e-4);
        // The circle at 111 mm/s; the lemniscate and the wavy circle within 85–170 mm/s on
        // average.
        assert!((speed(Shape::Circle, 1.0) - 0.1109).abs() < 1e-3);
        for shape in [Shape::Lemniscate, Shape::WavyCircle] {
            let n = 400;
            let mean = (0..n)
                .map(|k| speed(shape, shape.duration_s() * k as f64 / n as f64))
                .sum::<f64>()
                / n as f64;
            assert!((0.085..0.17).contains(&mean), "{shape:?}: {mean}");
        }
        // Two laps end where they began.
        for shape in Shape::ALL {
            let (a, b) = (shape.point(0.0), shape.point(shape.duration_s()));
            assert!((Vector3::from(a) - Vector3::from(b)).norm() < 1e-9);
        }
    }

    #[test]
    fn episodes_start_at_rest_and_are_scored_after_the_lead_in() {
        let rest = [0.0, 0.0, -0.42];
        let s = Shape::Circle;
        assert_eq!(s.reference(&rest, 0.0), rest);
        assert_eq!(s.reference(&rest, LEAD_IN_S), s.point(0.0));
        assert!(!s.scored(LEAD_IN_S - 0.05) && s.scored(LEAD_IN_S) && !s.scored(20.5));
        assert_eq!(Shape::from_u32(3), Some(Shape::PayloadCircle));
        assert_eq!(Shape::from_u32(4), None);
    }

    #[test]
    fn training_paths_stay_in_the_task_space_and_move_at_the_drawn_speeds() {
        // A task space: a 200 mm cube of visited points under the rest position.
        let pts: Vec<[f64; 3]> = (0..20)
            .flat_map(|i| (0..20).flat_map(move |j| (0..10).map(move |k| (i, j, k))))
            .map(|(i, j, k)| {
                [
                    -0.095 + 0.01 * f64::from(i),
                    -0.095 + 0.01 * f64::from(j),
                    -0.495 + 0.01 * f64::from(k),
                ]
            })
            .collect();
        let space = TaskSpace::from_points(&pts, 0.02);
        assert_eq!(space.len(), 10 * 10 * 5);
        assert!(
            space.contains(&[0.105, 0.0, -0.45]),
            "one voxel beyond the visited ones"
        );
        assert!(!space.contains(&[0.125, 0.0, -0.45]), "two voxels beyond");
        let rest = [0.0, 0.0, -0.42];
        let mut rng = seeded(1);
        let path = training_path(&rest, &space, 0.1, 50, &mut rng).expect("a path");
        assert_eq!(path[0], rest);
        assert!(path.iter().all(|p| space.contains(p)));
        let fastest = path
            .windows(2)
            .map(|w| (Vector3::from(w[1]) - Vector3::from(w[0])).norm() / 0.1)
            .fold(0.0, f64::max);
        assert!(fastest <= TRAINING_SPEEDS_M_S.1 + 1e-9, "{fastest}");
        assert!(path.len() > 10);
        // Nothing visited: no path.
        let empty = TaskSpace::from_points(&[], 0.02);
        assert!(training_path(&rest, &empty, 0.1, 5, &mut rng).is_none());
    }
}
