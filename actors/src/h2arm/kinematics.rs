//! H₂Arm geometry: forward kinematics of the camera, the blob's position in the camera frame,
//! its Jacobian with respect to the joints, inverse kinematics, and the nominal motor model.
//!
//! Joints `q = [q1, q2, q3, q4]`: base yaw, shoulder pitch, elbow pitch (rotational, each driven by
//! two antagonistic tendon motors) and a prismatic extension of the forearm (one direct motor).
//! The camera sits at the forearm tip looking along it: camera frame ⟨c⟩ has `z` on the optical
//! axis, `x` to the right and `y` down. The task is to bring the blob to `r* = [0, 0, d*]`.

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

/// 3-vector.
pub type V3 = [f64; 3];

/// Camera position and axes (columns x, y, z of ⟨c⟩ in the world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// Position of the optical centre, m.
    pub position: V3,
    /// Axes: `axes[0]` = x (right), `axes[1]` = y (down), `axes[2]` = z (optical axis).
    pub axes: [V3; 3],
}

/// The camera pose for joints `q`.
pub fn camera_pose(q: &[f64; 4]) -> CameraPose {
    let (s1, c1) = q[0].sin_cos();
    let phi = q[1] + q[2];
    let (sp, cp) = phi.sin_cos();
    let reach = UPPER_ARM * q[1].cos() + (FOREARM + q[3]) * cp;
    let height = SHOULDER_HEIGHT + UPPER_ARM * q[1].sin() + (FOREARM + q[3]) * sp;
    CameraPose {
        position: [reach * c1, reach * s1, height],
        axes: [
            [s1, -c1, 0.0],
            [sp * c1, sp * s1, -cp],
            [cp * c1, cp * s1, sp],
        ],
    }
}

fn dot(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The blob at world point `blob`, seen from the camera of joints `q`.
pub fn blob_in_camera(q: &[f64; 4], blob: &V3) -> V3 {
    let pose = camera_pose(q);
    let d = [
        blob[0] - pose.position[0],
        blob[1] - pose.position[1],
        blob[2] - pose.position[2],
    ];
    [
        dot(&pose.axes[0], &d),
        dot(&pose.axes[1], &d),
        dot(&pose.axes[2], &d),
    ]
}

/// The world point seen at `r` in the camera of joints `q` (inverse of [`blob_in_camera`]).
pub fn world_point(q: &[f64; 4], r: &V3) -> V3 {
    let pose = camera_pose(q);
    let mut p = pose.position;
    for (axis, ri) in pose.axes.iter().zip(r) {
        for k in 0..3 {
            p[k] += axis[k] * ri;
        }
    }
    p
}

/// `∂r/∂q` (3×4, row-major) at joints `q` for a blob currently seen at `r`, by central
/// differences: how the blob moves in the image when each joint moves.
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

/// Solves the 3×3 system `a x = b` (Cramer's rule); `None` if singular.
pub fn solve3(a: &[[f64; 3]; 3], b: &V3) -> Option<V3> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    if d.abs() < 1e-300 || !d.is_finite() {
        return None;
    }
    let mut x = [0.0; 3];
    for (c, xc) in x.iter_mut().enumerate() {
        let mut m = *a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        *xc = det(&m) / d;
    }
    Some(x)
}

/// Joint velocities that move the blob's image position at `r_dot`: damped least squares
/// `q̇ = W Jᵀ (J W Jᵀ + λ² I)⁻¹ ṙ`. A joint at (or within `LIMIT_MARGIN` of) a limit that the
/// solution would push further is taken out (`W_kk = 0`) and the solve repeated.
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

    fn norm(v: &V3) -> f64 {
        dot(v, v).sqrt()
    }

    #[test]
    fn camera_axes_are_orthonormal_and_right_handed() {
        for q in [
            [0.0, 0.0, 0.0, 0.0],
            HOME,
            [0.7, 1.0, -1.9, 0.08],
            [-1.2, -0.3, 0.3, 0.02],
        ] {
            let p = camera_pose(&q);
            for a in 0..3 {
                assert!((norm(&p.axes[a]) - 1.0).abs() < 1e-12);
                for b in 0..a {
                    assert!(dot(&p.axes[a], &p.axes[b]).abs() < 1e-12);
                }
            }
            let [x, y, z] = p.axes;
            let cross = [
                x[1] * y[2] - x[2] * y[1],
                x[2] * y[0] - x[0] * y[2],
                x[0] * y[1] - x[1] * y[0],
            ];
            for k in 0..3 {
                assert!((cross[k] - z[k]).abs() < 1e-12, "x × y = z");
            }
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
        let j = image_jacobian(&HOME, &r);
        for i in 0..3 {
            let got: f64 = (0..4).map(|k| j[i][k] * qd[k]).sum();
            assert!(
                (got - want[i]).abs() < 1e-4,
                "axis {i}: {got} vs {}",
                want[i]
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
