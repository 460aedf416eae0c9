//! Belief dynamics and direct transcription.
//!
//! The belief is `b = (m, Σ)`, mean and covariance of the error `e = r − r*`. One step moves the
//! mean by the control `u` (the planned change of the error over a step) and, under the
//! maximum-likelihood-observation assumption (the next observation equals its prediction, so
//! the mean follows the plan exactly), the covariance follows the Kalman recursion:
//! `Γ = Σ + Q(u)`, `Σ' = Γ − Γ (Γ + R(m'))⁻¹ Γ`, with `R` the camera's state-dependent noise
//! (worse far away and near the image border, where the blob is partly cut off). Planning is
//! therefore also information gathering: paths through well-observed states pay less.
//!
//! Direct transcription: the decision variables are the waypoints `m₁..m_S` (the mean after each
//! step); controls follow as `u_k = m_{k+1} − m_k`, the dynamics of the mean are satisfied by
//! construction and the covariance is propagated along. The cost
//! `Σ c_u|u_k|² + Σ c_m|m_k|² + c_T|m_S|² + c_Σ Σ tr Σ_k + barrier(|u_k| > u_max)` is minimised
//! by gradient descent with central-difference gradients and Armijo backtracking.

use nalgebra::{Matrix3, Vector3};

use crate::h2arm::camera::{measurement_sigma, visible_fraction};
use crate::h2arm::kinematics::solve3;
use crate::h2arm::task::TARGET_DEPTH;

/// Tuning of the planner.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Steps planned ahead (waypoints).
    #[serde(default = "d::horizon")]
    pub horizon: usize,
    /// Largest change of the error per step, m.
    #[serde(default = "d::step_max")]
    pub step_max: f64,
    /// Weight of control effort.
    #[serde(default = "d::c_u")]
    pub control_weight: f64,
    /// Weight of the error along the way.
    #[serde(default = "d::c_m")]
    pub error_weight: f64,
    /// Weight of the final error.
    #[serde(default = "d::c_t")]
    pub terminal_weight: f64,
    /// Weight of uncertainty (trace of the covariance) along the way.
    #[serde(default = "d::c_s")]
    pub uncertainty_weight: f64,
    /// Process noise floor per step, m.
    #[serde(default = "d::q0")]
    pub process_noise: f64,
    /// Process noise per metre of motion.
    #[serde(default = "d::kappa")]
    pub motion_noise: f64,
    /// Optimiser iterations at most.
    #[serde(default = "d::iterations")]
    pub iterations: usize,
}

mod d {
    pub fn horizon() -> usize {
        8
    }
    pub fn step_max() -> f64 {
        0.03
    }
    pub fn c_u() -> f64 {
        1.0
    }
    pub fn c_m() -> f64 {
        2.0
    }
    pub fn c_t() -> f64 {
        10.0
    }
    pub fn c_s() -> f64 {
        200.0
    }
    pub fn q0() -> f64 {
        0.003
    }
    pub fn kappa() -> f64 {
        0.3
    }
    pub fn iterations() -> usize {
        60
    }
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            horizon: d::horizon(),
            step_max: d::step_max(),
            control_weight: d::c_u(),
            error_weight: d::c_m(),
            terminal_weight: d::c_t(),
            uncertainty_weight: d::c_s(),
            process_noise: d::q0(),
            motion_noise: d::kappa(),
            iterations: d::iterations(),
        }
    }
}

/// The camera noise (variances) the planner expects at error `e`, plus `injected` variance.
pub fn measurement_variance(e: &Vector3<f64>, injected: f64) -> Vector3<f64> {
    let r = [e[0], e[1], e[2] + TARGET_DEPTH];
    // A blob the camera cannot see tells almost nothing: treat it as very noisy, smoothly.
    let visible = visible_fraction(&r).max(0.02);
    Vector3::from(measurement_sigma(&r, visible)).map(|s| s * s + injected)
}

/// The trace of a covariance, summed like `Σ₀₀ + Σ₁₁ + Σ₂₂` (nalgebra's `trace` starts from
/// `+0`, which differs for a diagonal of `−0`s).
fn trace(m: &Matrix3<f64>) -> f64 {
    m.diagonal().iter().sum()
}

/// One step of the belief covariance under control `u`, arriving at mean `next`.
pub fn propagate(
    cov: &Matrix3<f64>,
    u: &Vector3<f64>,
    next: &Vector3<f64>,
    cfg: &PlannerConfig,
    injected: f64,
) -> Matrix3<f64> {
    let q = u.map(|uk| cfg.process_noise.powi(2) + (cfg.motion_noise * uk).powi(2));
    let mut gamma = *cov;
    gamma.set_diagonal(&(cov.diagonal() + q));
    let mut s = gamma;
    s.set_diagonal(&(gamma.diagonal() + measurement_variance(next, injected)));
    // Σ' = Γ − Γ S⁻¹ Γ, column by column.
    let mut out = gamma;
    for c in 0..3 {
        let Some(x) = solve3(&s, &gamma.column(c).into_owned()) else {
            return gamma;
        };
        out.set_column(c, &(out.column(c) - gamma * x));
    }
    out
}

/// The cost of waypoints `w` (flattened, 3 per step) from belief `(m0, cov0)`, and the
/// covariance traces along the way.
pub fn cost(
    m0: &Vector3<f64>,
    cov0: &Matrix3<f64>,
    w: &[f64],
    cfg: &PlannerConfig,
    injected: f64,
) -> (f64, Vec<f64>) {
    let mut total = 0.0;
    let (mut prev, mut cov) = (*m0, *cov0);
    let mut traces = Vec::with_capacity(w.len() / 3);
    for chunk in w.chunks_exact(3) {
        let m = Vector3::from_column_slice(chunk);
        let u = m - prev;
        let u2 = u.norm_squared();
        total += cfg.control_weight * u2;
        let excess = (u2.sqrt() - cfg.step_max).max(0.0);
        total += 1e4 * excess * excess;
        total += cfg.error_weight * m.norm_squared();
        cov = propagate(&cov, &u, &m, cfg, injected);
        let tr = trace(&cov);
        total += cfg.uncertainty_weight * tr;
        traces.push(tr);
        prev = m;
    }
    total += cfg.terminal_weight * prev.norm_squared();
    (total, traces)
}

/// A plan: waypoints, their covariance traces, its cost and the optimiser's iterations.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanResult {
    /// The mean after each step.
    pub waypoints: Vec<Vector3<f64>>,
    /// Covariance trace after each step.
    pub traces: Vec<f64>,
    /// Final cost.
    pub cost: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Plans from belief `(m0, cov0)`: straight-line initial guess at the largest step, then
/// gradient descent on the transcribed problem.
pub fn plan(
    m0: &Vector3<f64>,
    cov0: &Matrix3<f64>,
    cfg: &PlannerConfig,
    injected: f64,
) -> PlanResult {
    let n = cfg.horizon.max(1);
    let dist = m0.norm();
    let mut w = Vec::with_capacity(3 * n);
    for k in 1..=n {
        let travelled = (k as f64 * cfg.step_max * 0.9).min(dist);
        let f = if dist > 0.0 {
            1.0 - travelled / dist
        } else {
            0.0
        };
        w.extend(m0.iter().map(|x| x * f));
    }
    let eval = |w: &[f64]| cost(m0, cov0, w, cfg, injected).0;
    let mut value = eval(&w);
    let mut step = 1e-3;
    let mut iterations = 0;
    let h = 1e-6;
    let mut grad = vec![0.0; w.len()];
    for _ in 0..cfg.iterations {
        iterations += 1;
        for i in 0..w.len() {
            let orig = w[i];
            w[i] = orig + h;
            let up = eval(&w);
            w[i] = orig - h;
            let down = eval(&w);
            w[i] = orig;
            grad[i] = (up - down) / (2.0 * h);
        }
        let g2: f64 = grad.iter().map(|g| g * g).sum();
        if g2 < 1e-14 {
            break;
        }
        // Armijo backtracking; stop when no step improves or the improvement is negligible.
        let mut improvement = None;
        for _ in 0..20 {
            let trial: Vec<f64> = w.iter().zip(&grad).map(|(x, g)| x - step * g).collect();
            let v = eval(&trial);
            if v <= value - 1e-4 * step * g2 {
                w = trial;
                improvement = Some(value - v);
                value = v;
                step *= 2.0;
                break;
            }
            step *= 0.5;
        }
        if improvement.is_none_or(|i| i < 1e-10) {
            break;
        }
    }
    let (value, traces) = cost(m0, cov0, &w, cfg, injected);
    PlanResult {
        waypoints: w.chunks_exact(3).map(Vector3::from_column_slice).collect(),
        traces,
        cost: value,
        iterations,
    }
}

/// Gain of the infinite-horizon LQR for `x' = x + u` with weights `q` (state) and `r` (control),
/// per axis: `P = (q + √(q² + 4qr))/2`, `K = P / (P + r)`.
pub fn lqr_gain(q: f64, r: f64) -> f64 {
    let p = (q + (q * q + 4.0 * q * r).sqrt()) / 2.0;
    p / (p + r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cov(v: f64) -> Matrix3<f64> {
        Matrix3::from_diagonal_element(v)
    }

    #[test]
    fn plans_reach_the_goal_within_the_step_limit() {
        let cfg = PlannerConfig::default();
        let m0 = Vector3::new(0.09, -0.07, 0.13);
        let p = plan(&m0, &cov(1e-4), &cfg, 0.0);
        let last = p.waypoints.last().expect("waypoints");
        assert!(last.norm() < 0.01, "ends near the goal: {last:?}");
        let mut prev = m0;
        for w in &p.waypoints {
            let step = (w - prev).norm();
            assert!(step <= cfg.step_max * 1.05, "step {step}");
            prev = *w;
        }
        let straight = cost(
            &m0,
            &cov(1e-4),
            &{
                let mut w = Vec::new();
                for k in 1..=cfg.horizon {
                    let f = (1.0 - k as f64 * 0.045 / 0.18).max(0.0);
                    w.extend(m0.iter().map(|x| x * f));
                }
                w
            },
            &cfg,
            0.0,
        );
        assert!(
            p.cost <= straight.0,
            "optimised cost {} vs straight line {}",
            p.cost,
            straight.0
        );
    }

    #[test]
    fn observing_reduces_uncertainty_and_noise_raises_it() {
        let cfg = PlannerConfig::default();
        let still = Vector3::zeros();
        let c = propagate(&cov(1e-2), &still, &still, &cfg, 0.0);
        assert!(
            trace(&c) < 3e-2,
            "a good observation shrinks the covariance"
        );
        let noisy = propagate(&cov(1e-2), &still, &still, &cfg, 1e-3);
        assert!(trace(&noisy) > trace(&c));
    }

    /// The hand-written propagation this module replaced, kept as the oracle of its bits
    /// (with the separately checked [`solve3`]).
    fn propagate_before(
        cov: &[[f64; 3]; 3],
        u: &[f64; 3],
        next: &[f64; 3],
        cfg: &PlannerConfig,
        injected: f64,
    ) -> [[f64; 3]; 3] {
        let mut gamma = *cov;
        for k in 0..3 {
            gamma[k][k] += cfg.process_noise.powi(2) + (cfg.motion_noise * u[k]).powi(2);
        }
        let r = measurement_variance(&Vector3::from(*next), injected);
        let mut s = gamma;
        for k in 0..3 {
            s[k][k] += r[k];
        }
        let mut out = gamma;
        for c in 0..3 {
            let col = Vector3::new(gamma[0][c], gamma[1][c], gamma[2][c]);
            let Some(x) = solve3(&Matrix3::from_row_slice(s.as_flattened()), &col) else {
                return gamma;
            };
            for row in 0..3 {
                out[row][c] -= (0..3).map(|k| gamma[row][k] * x[k]).sum::<f64>();
            }
        }
        out
    }

    #[test]
    fn the_belief_propagation_keeps_the_hand_written_bits() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let cfg = PlannerConfig::default();
        for case in 0..500 {
            let mut cov: [[f64; 3]; 3] =
                std::array::from_fn(|_| std::array::from_fn(|_| 1e-3 * rng.random::<f64>()));
            if case % 3 == 0 {
                cov[0][1] = 0.0;
                cov[2][0] = -0.0;
            }
            let u: [f64; 3] = std::array::from_fn(|_| 0.03 * (2.0 * rng.random::<f64>() - 1.0));
            let next: [f64; 3] = std::array::from_fn(|_| 0.2 * (2.0 * rng.random::<f64>() - 1.0));
            let injected = [0.0, 1e-4][case % 2];
            let want = propagate_before(&cov, &u, &next, &cfg, injected);
            let got = propagate(
                &Matrix3::from_row_slice(cov.as_flattened()),
                &u.into(),
                &next.into(),
                &cfg,
                injected,
            );
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(got.transpose().as_slice()),
                bits(want.as_flattened()),
                "{cov:?} {u:?} {next:?}"
            );
            let diagonal = [want[0][0], want[1][1], want[2][2]];
            assert_eq!(
                trace(&got).to_bits(),
                (diagonal[0] + diagonal[1] + diagonal[2]).to_bits()
            );
        }
    }

    #[test]
    fn lqr_gain_is_between_zero_and_one() {
        assert!((lqr_gain(1.0, 1.0) - 0.618_033_988_7).abs() < 1e-9);
        assert!(lqr_gain(1.0, 1e-6) > 0.99 && lqr_gain(1e-6, 1.0) < 0.01);
    }
}
