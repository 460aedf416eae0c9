//! H₂Arm geometry: forward kinematics of the camera, the blob's position in the camera frame,
//! its Jacobian with respect to the joints, inverse kinematics, and the nominal motor model.
//!
//! Joints `q = [q1, q2, q3, q4]`: base yaw, shoulder pitch, elbow pitch (rotational, each driven by
//! two antagonistic tendon motors) and a prismatic extension of the forearm (one direct motor).
//! The camera sits at the forearm tip looking along it: camera frame ⟨c⟩ has `z` on the optical
//! axis, `x` to the right and `y` down. The task is to bring the blob to `r* = [0, 0, d*]`.
//!
//! The algebra is nalgebra's fixed-size types, in the order the arithmetic was first written
//! (the studies' trace digests depend on every bit): products sum their terms left to right,
//! and [`solve3`] is Cramer's rule.

use nalgebra::{Matrix3, SMatrix, Vector3, Vector4};

/// Height of the shoulder above the base, m.
pub const SHOULDER_HEIGHT: f64 = 0.10;
/// Upper arm length, m.
pub const UPPER_ARM: f64 = 0.18;
/// Forearm length (camera at its tip with `q4 = 0`), m.
pub const FOREARM: f64 = 0.14;
/// Joint limits `[min, max]`.
pub const JOINT_LIMITS: [[f64; 2]; 4] = [[-1.6, 1.6], [-0.4, 1.3], [-2.2, 0.4], [0.0, 0.10]];
/// Number of motors: two per rotational joint, one for the prismatic joint.
pub const MOTORS: usize = 7;
/// Joint speed per unit of antagonistic motor speed (pulley radius / joint radius).
pub const TENDON_RATIO: f64 = 1.0 / 3.0;
/// Prismatic speed per unit of motor speed (lead screw), m/rad.
pub const SCREW_LEAD: f64 = 0.02;
/// Largest motor speed, rad/s.
pub const MOTOR_MAX: f64 = 6.0;

/// 3-vector as the messages carry it.
pub type V3 = [f64; 3];

/// The image Jacobian `∂r/∂q`: blob motion in ⟨c⟩ per joint motion.
pub type ImageJacobian = SMatrix<f64, 3, 4>;

/// Camera position and axes in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// Position of the optical centre, m.
    pub position: Vector3<f64>,
    /// Axes as columns: x (right), y (down), z (optical axis) of ⟨c⟩.
    pub axes: Matrix3<f64>,
}

/// The camera pose for joints `q`.
pub fn camera_pose(q: &[f64; 4]) -> CameraPose {
    let (s1, c1) = q[0].sin_cos();
    let phi = q[1] + q[2];
    let (sp, cp) = phi.sin_cos();
    let reach = UPPER_ARM * q[1].cos() + (FOREARM + q[3]) * cp;
    let height = SHOULDER_HEIGHT + UPPER_ARM * q[1].sin() + (FOREARM + q[3]) * sp;
    CameraPose {
        position: Vector3::new(reach * c1, reach * s1, height),
        axes: Matrix3::from_columns(&[
            Vector3::new(s1, -c1, 0.0),
            Vector3::new(sp * c1, sp * s1, -cp),
            Vector3::new(cp * c1, cp * s1, sp),
        ]),
    }
}

/// The blob at world point `blob`, seen from the camera of joints `q`.
pub fn blob_in_camera(q: &[f64; 4], blob: &V3) -> V3 {
    let pose = camera_pose(q);
    (pose.axes.transpose() * (Vector3::from(*blob) - pose.position)).into()
}

/// The world point seen at `r` in the camera of joints `q` (inverse of [`blob_in_camera`]).
pub fn world_point(q: &[f64; 4], r: &V3) -> V3 {
    let pose = camera_pose(q);
    // Axis by axis onto the position (not `position + axes · r`, which rounds differently).
    let p = pose
        .axes
        .column_iter()
        .zip(r)
        .fold(pose.position, |p, (axis, ri)| p + axis * *ri);
    p.into()
}

/// `∂r/∂q` at joints `q` for a blob currently seen at `r`, by central differences: how the blob
/// moves in the image when each joint moves.
pub fn image_jacobian(q: &[f64; 4], r: &V3) -> ImageJacobian {
    let blob = world_point(q, r);
    let mut j = ImageJacobian::zeros();
    for k in 0..4 {
        let h = if k == 3 { 1e-5 } else { 1e-6 };
        let (mut qp, mut qm) = (*q, *q);
        qp[k] += h;
        qm[k] -= h;
        let (rp, rm) = (blob_in_camera(&qp, &blob), blob_in_camera(&qm, &blob));
        j.set_column(k, &((Vector3::from(rp) - Vector3::from(rm)) / (2.0 * h)));
    }
    j
}

/// Solves the 3×3 system `a x = b` by Cramer's rule; `None` if singular (the determinant not
/// finite or below `1e-300` in magnitude).
///
/// Cramer's rule over nalgebra's determinant rather than its LU solve: the H₂Arm runs' bits
/// (and their trace digests) were recorded with Cramer's arithmetic, which LU's pivoting
/// would change.
pub fn solve3(a: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let d = a.determinant();
    if d.abs() < 1e-300 || !d.is_finite() {
        return None;
    }
    Some(Vector3::from_fn(|c, _| {
        let mut m = *a;
        m.set_column(c, b);
        m.determinant() / d
    }))
}

/// Joint velocities that move the blob's image position at `r_dot`: damped least squares
/// `q̇ = W Jᵀ (J W Jᵀ + λ² I)⁻¹ ṙ`. A joint at (or within `LIMIT_MARGIN` of) a limit that the
/// solution would push further is taken out (`W_kk = 0`) and the solve repeated.
pub fn inverse_kinematics(q: &[f64; 4], r: &V3, r_dot: &V3, damping: f64) -> [f64; 4] {
    let j = image_jacobian(q, r);
    let r_dot = Vector3::from(*r_dot);
    let mut w = Vector4::repeat(1.0);
    let mut qd = Vector4::zeros();
    for _ in 0..4 {
        let jw = ImageJacobian::from_fn(|i, k| j[(i, k)] * w[k]);
        let mut a = jw * j.transpose();
        a.set_diagonal(&a.diagonal().add_scalar(damping * damping));
        let Some(y) = solve3(&a, &r_dot) else {
            return [0.0; 4];
        };
        qd = w.component_mul(&(j.transpose() * y));
        let blocked = (0..4).find(|&k| {
            w[k] > 0.0
                && ((qd[k] > 0.0 && q[k] >= JOINT_LIMITS[k][1] - LIMIT_MARGIN[k])
                    || (qd[k] < 0.0 && q[k] <= JOINT_LIMITS[k][0] + LIMIT_MARGIN[k]))
        });
        match blocked {
            Some(k) => w[k] = 0.0,
            None => break,
        }
    }
    qd.into()
}

/// How close to a limit a joint counts as at it (rad, rad, rad, m).
pub const LIMIT_MARGIN: [f64; 4] = [0.02, 0.02, 0.02, 0.003];

/// The nominal low-level motor model: antagonistic pairs turn opposite ways at the joint speed
/// over the tendon ratio; the prismatic motor turns at the joint speed over the screw lead.
pub fn motors_for_joint_rates(qd: &[f64; 4]) -> [f64; MOTORS] {
    let mut u = [0.0; MOTORS];
    for i in 0..3 {
        u[2 * i] = qd[i] / TENDON_RATIO;
        u[2 * i + 1] = -qd[i] / TENDON_RATIO;
    }
    u[6] = qd[3] / SCREW_LEAD;
    u
}

/// The joint speeds the nominal model expects from motor speeds `u` (the inverse of
/// [`motors_for_joint_rates`] for the differential part; common modes produce no motion).
pub fn joint_rates_for_motors(u: &[f64; MOTORS]) -> [f64; 4] {
    [
        TENDON_RATIO * (u[0] - u[1]) / 2.0,
        TENDON_RATIO * (u[2] - u[3]) / 2.0,
        TENDON_RATIO * (u[4] - u[5]) / 2.0,
        SCREW_LEAD * u[6],
    ]
}

/// A comfortable starting posture: camera ahead of the base, forearm slightly down.
pub const HOME: [f64; 4] = [0.0, 0.9, -1.5, 0.03];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::{bits, draw};

    #[test]
    fn camera_axes_are_orthonormal_and_right_handed() {
        for q in [
            [0.0, 0.0, 0.0, 0.0],
            HOME,
            [0.7, 1.0, -1.9, 0.08],
            [-1.2, -0.3, 0.3, 0.02],
        ] {
            let axes = camera_pose(&q).axes;
            assert!((axes.transpose() * axes - Matrix3::identity()).abs().max() < 1e-12);
            let (x, y, z) = (axes.column(0), axes.column(1), axes.column(2));
            assert!((x.cross(&y) - z).abs().max() < 1e-12, "x × y = z");
        }
    }

    #[test]
    fn straight_arm_reaches_its_full_length() {
        let p = camera_pose(&[0.0, 0.0, 0.0, 0.1]);
        assert!((p.position[0] - (UPPER_ARM + FOREARM + 0.1)).abs() < 1e-12);
        assert!((p.position[2] - SHOULDER_HEIGHT).abs() < 1e-12);
        // Yaw turns the arm about the vertical axis.
        let p = camera_pose(&[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0]);
        assert!(
            p.position[0].abs() < 1e-12 && (p.position[1] - (UPPER_ARM + FOREARM)).abs() < 1e-12
        );
    }

    #[test]
    fn world_and_camera_coordinates_are_inverse() {
        let r = [0.03, -0.02, 0.15];
        let blob = world_point(&HOME, &r);
        let back = blob_in_camera(&HOME, &blob);
        assert!((0..3).all(|k| (back[k] - r[k]).abs() < 1e-12));
        // Extending the prismatic joint brings the blob closer along the optical axis.
        let mut q = HOME;
        q[3] += 0.01;
        let closer = blob_in_camera(&q, &blob);
        assert!((closer[2] - (r[2] - 0.01)).abs() < 1e-9 && (closer[0] - r[0]).abs() < 1e-9);
    }

    #[test]
    fn inverse_kinematics_produces_the_requested_image_motion() {
        let r = [0.05, 0.03, 0.2];
        let want = [-0.01, 0.02, -0.03];
        let qd = inverse_kinematics(&HOME, &r, &want, 1e-4);
        let at_limit = inverse_kinematics(
            &[0.0, 0.45, -0.75, 0.10],
            &[0.0, 0.0, 0.3],
            &[0.0, 0.0, -0.05],
            1e-4,
        );
        assert_eq!(
            at_limit[3], 0.0,
            "the prismatic joint at its end is not pushed further"
        );
        let got = image_jacobian(&HOME, &r) * Vector4::from(qd);
        for i in 0..3 {
            assert!(
                (got[i] - want[i]).abs() < 1e-4,
                "axis {i}: {} vs {}",
                got[i],
                want[i]
            );
        }
    }

    /// The hand-written algebra this module replaced, kept as the oracle of its bits.
    mod before {
        use super::super::{FOREARM, JOINT_LIMITS, LIMIT_MARGIN, SHOULDER_HEIGHT, UPPER_ARM, V3};

        type M3 = [[f64; 3]; 3];

        fn dot(a: &V3, b: &V3) -> f64 {
            a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
        }

        fn pose(q: &[f64; 4]) -> (V3, M3) {
            let (s1, c1) = q[0].sin_cos();
            let phi = q[1] + q[2];
            let (sp, cp) = phi.sin_cos();
            let reach = UPPER_ARM * q[1].cos() + (FOREARM + q[3]) * cp;
            let height = SHOULDER_HEIGHT + UPPER_ARM * q[1].sin() + (FOREARM + q[3]) * sp;
            let axes = [
                [s1, -c1, 0.0],
                [sp * c1, sp * s1, -cp],
                [cp * c1, cp * s1, sp],
            ];
            ([reach * c1, reach * s1, height], axes)
        }

        pub fn blob_in_camera(q: &[f64; 4], blob: &V3) -> V3 {
            let (position, axes) = pose(q);
            let d = std::array::from_fn(|k| blob[k] - position[k]);
            std::array::from_fn(|i| dot(&axes[i], &d))
        }

        pub fn world_point(q: &[f64; 4], r: &V3) -> V3 {
            let (mut p, axes) = pose(q);
            for (axis, ri) in axes.iter().zip(r) {
                for k in 0..3 {
                    p[k] += axis[k] * ri;
                }
            }
            p
        }

        pub fn image_jacobian(q: &[f64; 4], r: &V3) -> [[f64; 4]; 3] {
            let blob = world_point(q, r);
            let mut j = [[0.0; 4]; 3];
            for k in 0..4 {
                let h = if k == 3 { 1e-5 } else { 1e-6 };
                let (mut qp, mut qm) = (*q, *q);
                qp[k] += h;
                qm[k] -= h;
                let (rp, rm) = (blob_in_camera(&qp, &blob), blob_in_camera(&qm, &blob));
                for i in 0..3 {
                    j[i][k] = (rp[i] - rm[i]) / (2.0 * h);
                }
            }
            j
        }

        pub fn solve3(a: &M3, b: &V3) -> Option<V3> {
            let det = |m: &M3| {
                m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                    - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                    + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
            };
            let d = det(a);
            if d.abs() < 1e-300 || !d.is_finite() {
                return None;
            }
            Some(std::array::from_fn(|c| {
                let mut m = *a;
                for r in 0..3 {
                    m[r][c] = b[r];
                }
                det(&m) / d
            }))
        }

        pub fn inverse_kinematics(q: &[f64; 4], r: &V3, r_dot: &V3, damping: f64) -> [f64; 4] {
            let j = image_jacobian(q, r);
            let mut w = [1.0; 4];
            let mut qd = [0.0; 4];
            for _ in 0..4 {
                let mut a = [[0.0; 3]; 3];
                for r1 in 0..3 {
                    for r2 in 0..3 {
                        a[r1][r2] = (0..4).map(|k| j[r1][k] * w[k] * j[r2][k]).sum::<f64>();
                    }
                    a[r1][r1] += damping * damping;
                }
                let Some(y) = solve3(&a, r_dot) else {
                    return [0.0; 4];
                };
                for k in 0..4 {
                    qd[k] = w[k] * (0..3).map(|i| j[i][k] * y[i]).sum::<f64>();
                }
                let blocked = (0..4).find(|&k| {
                    w[k] > 0.0
                        && ((qd[k] > 0.0 && q[k] >= JOINT_LIMITS[k][1] - LIMIT_MARGIN[k])
                            || (qd[k] < 0.0 && q[k] <= JOINT_LIMITS[k][0] + LIMIT_MARGIN[k]))
                });
                match blocked {
                    Some(k) => w[k] = 0.0,
                    None => break,
                }
            }
            qd
        }
    }

    #[test]
    fn solve3_keeps_cramers_bits() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut regular = 0;
        for case in 0..1000 {
            let mut a: [[f64; 3]; 3] =
                std::array::from_fn(|_| std::array::from_fn(|_| draw(&mut rng, 1.0)));
            if case % 50 == 0 {
                a[0] = a[2]; // singular
            }
            let b = std::array::from_fn(|_| draw(&mut rng, 0.1));
            let want = before::solve3(&a, &b);
            let got = solve3(
                &Matrix3::from_row_slice(a.as_flattened()),
                &Vector3::from(b),
            );
            assert_eq!(got.map(|x| bits(&x)), want.map(bits), "{a:?} x = {b:?}");
            regular += usize::from(got.is_some());
        }
        assert!(regular > 800, "{regular} regular cases");
    }

    #[test]
    fn the_geometry_and_the_inverse_kinematics_keep_the_hand_written_bits() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for case in 0..300 {
            // Postures within the limits, some at a limit (where joints are taken out).
            let mut q: [f64; 4] =
                std::array::from_fn(|k| rng.random_range(JOINT_LIMITS[k][0]..JOINT_LIMITS[k][1]));
            if case % 5 == 0 {
                q[case % 4] = JOINT_LIMITS[case % 4][case % 2];
            }
            let r = [
                draw(&mut rng, 0.1),
                draw(&mut rng, 0.1),
                0.1 + draw(&mut rng, 0.1).abs(),
            ];
            let r_dot = std::array::from_fn(|_| draw(&mut rng, 0.05));
            let damping = [0.0, 1e-4, 1e-2][case % 3];
            let blob = world_point(&q, &r);
            assert_eq!(bits(blob), bits(before::world_point(&q, &r)));
            assert_eq!(
                bits(blob_in_camera(&q, &blob)),
                bits(before::blob_in_camera(&q, &blob))
            );
            let j = image_jacobian(&q, &r);
            assert_eq!(
                bits(&j.transpose()),
                bits(before::image_jacobian(&q, &r).as_flattened())
            );
            assert_eq!(
                bits(inverse_kinematics(&q, &r, &r_dot, damping)),
                bits(before::inverse_kinematics(&q, &r, &r_dot, damping)),
                "q = {q:?}, r = {r:?}, ṙ = {r_dot:?}, λ = {damping}"
            );
        }
    }

    #[test]
    fn motor_model_round_trips() {
        let qd = [0.3, -0.2, 0.1, 0.01];
        let back = joint_rates_for_motors(&motors_for_joint_rates(&qd));
        assert!((0..4).all(|k| (back[k] - qd[k]).abs() < 1e-12));
    }
}
