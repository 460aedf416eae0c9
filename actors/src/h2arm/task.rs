//! The reaching task shared by the plant, camera, controllers and study.

use super::kinematics::V3;

/// Desired distance of the blob along the optical axis, m: `r* = [0, 0, TARGET_DEPTH]`.
pub const TARGET_DEPTH: f64 = 0.10;
/// Half field of view, horizontal and vertical, as tangents (30° and 22.5°).
pub const HALF_FOV_TAN: [f64; 2] = [0.577_350_269_189_625_8, 0.414_213_562_373_095_1];
/// Radius of the red blob, m.
pub const BLOB_RADIUS: f64 = 0.015;
/// Control step: one measurement, one decision, one motion, s.
pub const STEP_S: f64 = 0.4;

/// `r − r*`.
pub fn error_of(r: &V3) -> V3 {
    [r[0], r[1], r[2] - TARGET_DEPTH]
}

/// Signs `(x, y)` of the image corner `corner` (1..=4): Ref1 top right, Ref2 bottom left,
/// Ref3 top left, Ref4 bottom right (image y points down).
pub fn corner_signs(corner: u64) -> (f64, f64) {
    match corner {
        1 => (1.0, -1.0),
        2 => (-1.0, 1.0),
        3 => (-1.0, -1.0),
        _ => (1.0, 1.0),
    }
}

/// The blob position that starts an episode: in corner `corner` at image fractions `(fx, fy)`
/// of the half field of view, at the depth that makes the error norm `initial_error`.
pub fn start_position(corner: u64, fx: f64, fy: f64, initial_error: f64) -> V3 {
    let (sx, sy) = corner_signs(corner);
    let (a, b) = (sx * fx * HALF_FOV_TAN[0], sy * fy * HALF_FOV_TAN[1]);
    // |[z a, z b, z − d]| = E  ⇒  z²(a²+b²+1) − 2 d z + d² − E² = 0, far root.
    let k = a * a + b * b + 1.0;
    let d = TARGET_DEPTH;
    let disc = (d * d - k * (d * d - initial_error * initial_error)).max(0.0);
    let z = (d + disc.sqrt()) / k;
    [z * a, z * b, z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_positions_lie_in_their_corner_at_the_initial_error() {
        for corner in 1..=4 {
            let r = start_position(corner, 0.8, 0.8, 0.18);
            assert!((nalgebra::Vector3::from(error_of(&r)).norm() - 0.18).abs() < 1e-9);
            let (sx, sy) = corner_signs(corner);
            assert!(r[0] * sx > 0.0 && r[1] * sy > 0.0 && r[2] > TARGET_DEPTH);
            assert!((r[0] / r[2]).abs() < HALF_FOV_TAN[0] && (r[1] / r[2]).abs() < HALF_FOV_TAN[1]);
        }
    }
}
