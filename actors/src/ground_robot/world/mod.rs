//! The simulated world of the ground robot: a closed-loop maze of wall segments
//! ([`track`]), a car-like robot ([`car`]) and its scanning LIDAR ([`lidar`]).
//!
//! Everything is 2-D and made of line segments, because that is what a planar LIDAR in a
//! corridor maze sees and what a car with a collision circle can hit: one geometric
//! primitive serves the sensor ([`ray_cast`]), the collision test ([`clearance`]) and the
//! figures. The world frame is x east, y north, headings counter-clockwise from +x, metres
//! and radians throughout.
//!
//! The walls have no thickness: a maze is a few closed loops of segments (the outer and the
//! inner boundary of the corridor, and one loop per island at a fork), and a ray that starts
//! inside the corridor always meets one of them before it could leave. Rays that pass
//! exactly through the shared endpoint of two walls hit (the intersection test accepts its
//! parameter a hair outside `[0, 1]`), so the joints of a loop do not leak.

pub use nalgebra::Vector2;

pub mod car;
pub mod lidar;
pub mod track;

#[cfg(test)]
mod tests;

/// Where something is on the floor: position (m) and heading (rad, counter-clockwise from +x).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Counter-clockwise from +x, rad.
    pub heading: f64,
}

impl Pose {
    /// The position as a vector.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// The unit vector along the heading.
    pub fn direction(&self) -> Vector2<f64> {
        let (s, c) = self.heading.sin_cos();
        Vector2::new(c, s)
    }
}

/// A wall: the straight segment from `a` to `b`, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// One end.
    pub a: Vector2<f64>,
    /// The other end.
    pub b: Vector2<f64>,
}

impl Segment {
    /// The segment from `(ax, ay)` to `(bx, by)`.
    pub fn new(ax: f64, ay: f64, bx: f64, by: f64) -> Segment {
        Segment {
            a: Vector2::new(ax, ay),
            b: Vector2::new(bx, by),
        }
    }

    /// Distance from `p` to the nearest point of the segment.
    pub fn distance(&self, p: Vector2<f64>) -> f64 {
        let e = self.b - self.a;
        let len2 = e.norm_squared();
        let t = if len2 > 0.0 {
            ((p - self.a).dot(&e) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.a + e * t - p).norm()
    }

    /// Distance along the ray `origin + t·dir` (t ≥ 0) to where it crosses the segment, if it
    /// does. A ray parallel to the segment never crosses it (grazing along a wall is not a
    /// return a LIDAR sees).
    pub fn hit(&self, origin: Vector2<f64>, dir: Vector2<f64>) -> Option<f64> {
        hit(self.a, self.b - self.a, origin, dir)
    }
}

/// How far outside `[0, 1]` the parameter along a wall may be and still count as a hit: rays
/// through a joint of two walls hit one of them despite rounding.
const JOINT_SLACK: f64 = 1e-9;

/// The ray/segment intersection with the segment as `a + u·e`.
#[inline]
fn hit(a: Vector2<f64>, e: Vector2<f64>, origin: Vector2<f64>, dir: Vector2<f64>) -> Option<f64> {
    let cross = |p: Vector2<f64>, q: Vector2<f64>| p.x * q.y - p.y * q.x;
    let denom = cross(dir, e);
    if denom.abs() < 1e-12 {
        return None;
    }
    let w = a - origin;
    let t = cross(w, e) / denom;
    let u = cross(w, dir) / denom;
    (t >= 0.0 && (-JOINT_SLACK..=1.0 + JOINT_SLACK).contains(&u)).then_some(t)
}

/// Distance from `origin` along the unit vector `dir` to the first wall it hits, or
/// `max_range` when none is nearer.
pub fn ray_cast(walls: &[Segment], origin: Vector2<f64>, dir: Vector2<f64>, max_range: f64) -> f64 {
    walls
        .iter()
        .filter_map(|w| w.hit(origin, dir))
        .fold(max_range, f64::min)
}

/// Distance from `p` to the nearest wall (infinite with no walls).
pub fn clearance(walls: &[Segment], p: Vector2<f64>) -> f64 {
    walls
        .iter()
        .map(|w| w.distance(p))
        .fold(f64::INFINITY, f64::min)
}

/// `a` wrapped into `(-π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI { r + TAU } else { r }
}
