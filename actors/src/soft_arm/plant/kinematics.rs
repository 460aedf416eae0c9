//! Constant-curvature kinematics of one module, in its own base frame.
//!
//! A module's configuration is `[ℓ, b_x, b_y]`: its length along the axis and its *bending
//! vector* `b = θ·(cos φ, sin φ)` — the bending angle θ = κℓ in the direction φ towards which the
//! tip moves. The bending vector, unlike (κ, φ), is smooth through the straight pose, so the
//! material dynamics and the finite-difference gravity act on it without a singularity.
//!
//! Chambers sit at distance `d` from the axis at base-frame angles 0°, −120°, +120° (chamber 1,
//! 2, 3): the layout under which Webster and Jones' `φ = atan2(√3(l₂ − l₃), l₂ + l₃ − 2l₁)` holds.
//! Their lengths `lᵢ` give `ℓ = mean(lᵢ)` and `b = −(2/3d) Σ lᵢ (cos ψᵢ, sin ψᵢ)`, whose norm is
//! Webster–Jones' `κℓ = 2√(Σlᵢ² − Σlᵢlⱼ)/(3d)`: linear in the lengths, so in the strains.

use nalgebra::{Matrix3, Vector3};

/// Base-frame angles of chambers 1, 2, 3 (rad).
pub const CHAMBER_ANGLES: [f64; 3] = [
    0.0,
    -2.0 * std::f64::consts::FRAC_PI_3,
    2.0 * std::f64::consts::FRAC_PI_3,
];

/// The configuration `[ℓ, b_x, b_y]` of a module whose chambers have lengths `lengths`.
pub fn configuration(lengths: &[f64; 3], chamber_offset_m: f64) -> [f64; 3] {
    let mean = (lengths[0] + lengths[1] + lengths[2]) / 3.0;
    let (mut bx, mut by) = (0.0, 0.0);
    for (l, psi) in lengths.iter().zip(CHAMBER_ANGLES) {
        bx += l * psi.cos();
        by += l * psi.sin();
    }
    let g = -2.0 / (3.0 * chamber_offset_m);
    [mean, g * bx, g * by]
}

/// A module's end frame and centroid in its base frame.
pub struct Local {
    /// Rotation from the end frame to the base frame.
    pub rotation: Matrix3<f64>,
    /// The end (the centre of the module's far terminal).
    pub end: Vector3<f64>,
    /// The centroid of the arc, where the module's weight acts.
    pub centroid: Vector3<f64>,
}

/// `(1 − cos θ)/θ²`, `sin θ/θ`, `(θ − sin θ)/θ³` from θ², by series near 0.
fn arc_coefficients(theta2: f64) -> (f64, f64, f64) {
    if theta2 < 1e-8 {
        (
            0.5 - theta2 / 24.0,
            1.0 - theta2 / 6.0,
            1.0 / 6.0 - theta2 / 120.0,
        )
    } else {
        let theta = theta2.sqrt();
        let (s, c) = theta.sin_cos();
        (
            (1.0 - c) / theta2,
            s / theta,
            (theta - s) / (theta2 * theta),
        )
    }
}

/// End frame and centroid of a module in configuration `q = [ℓ, b_x, b_y]`.
pub fn local(q: &[f64]) -> Local {
    let (length, bx, by) = (q[0], q[1], q[2]);
    let (c1, s1, c2) = arc_coefficients(bx * bx + by * by);
    // Rotation by θ about (−sin φ, cos φ, 0), Rodrigues with w = θ·axis = (−b_y, b_x, 0):
    // R = I + (sin θ/θ)[w]ₓ + ((1 − cos θ)/θ²)[w]ₓ².
    #[rustfmt::skip]
    let w = Matrix3::new(
        0.0, 0.0, bx,
        0.0, 0.0, by,
        -bx, -by, 0.0,
    );
    let rotation = Matrix3::identity() + w * s1 + w * w * c1;
    let end = Vector3::new(length * c1 * bx, length * c1 * by, length * s1);
    let centroid = Vector3::new(length * c2 * bx, length * c2 * by, length * c1);
    Local {
        rotation,
        end,
        centroid,
    }
}
