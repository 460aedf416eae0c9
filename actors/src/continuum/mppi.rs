//! Model Predictive Path Integral control (paper §2.3 and appendix 3) over a learned model.
//!
//! The control is the rod velocity `v = u̇` (m/s), held for one control period `dt`. Each step,
//! `K` perturbed copies of the nominal sequence (`v = clamp(V + ε)`, `ε ~ N(0, Σ_u)`) are rolled
//! out over the horizon `H` and scored with the running cost (tracking, obstacles, jerk,
//! affordance), the terminal cost and the sampling cost `λ Vᵀ Σ⁻¹ ε`; the nominal moves by the
//! cost-weighted mean of the perturbations, weights `exp(−(S − S_min)/λ)` (eq. 10). Its first
//! element is applied and the sequence shifted.
//!
//! Two ways to roll out:
//! - **Jacobian** (the paper, eq. 8): `x_{t+1} = x_t + J v_t dt`, `J` the learned model's
//!   `∂x/∂u` by central differences at the current input, once per control step. Cheap: the
//!   whole batch is a few multiply–adds per sample and step.
//! - **Full**: every sample and step through the learned model itself
//!   (`x_{t+1} = model(x_t, u_{t+1}) + b`, `b` the model's offset from the measured tip now),
//!   batched `K` rows per horizon step.
//!
//! Distances in the cost are in units of `cost_unit_m` (mm by default): with the paper's weights
//! (tracking 200, jerk 0.1) and λ = 1, squared metres would make every sample look alike.
//!
//! All buffers are allocated when the controller is built; a control step allocates nothing.

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use runtime_core::ParamError;

use super::model::ForwardModel;
use super::robot::V3;

/// How the rollouts predict the tip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Dynamics {
    /// `x + J v dt` with the model's finite-difference Jacobian (the paper).
    Jacobian,
    /// The learned model at every sample and step.
    Full,
}

/// Where the full rollouts' model evaluations run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ComputeDevice {
    /// Batched on the CPU (one thread).
    #[default]
    Cpu,
    /// On NVIDIA GPU 0, one thread per sample (needs the `cuda` feature and a CUDA driver);
    /// batches smaller than [`super::gpu::MIN_ROWS`] (the Jacobian's) stay on the CPU.
    Cuda,
}

/// The controller's settings (the paper's values where it gives them).
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MppiParams {
    /// Samples K.
    #[serde(default = "d::samples")]
    pub samples: usize,
    /// Horizon H, control steps.
    #[serde(default = "d::horizon")]
    pub horizon: usize,
    /// Inverse temperature λ.
    #[serde(default = "d::lambda")]
    pub lambda: f64,
    /// Standard deviation of the rod-velocity noise per axis, m/s.
    #[serde(default = "d::sigma")]
    pub sigma_m_s: [f64; 3],
    /// Bound on each rod velocity, m/s.
    #[serde(default = "d::bound")]
    pub velocity_bound_m_s: f64,
    /// Tracking weight.
    #[serde(default = "d::w_tracking")]
    pub w_tracking: f64,
    /// Penalty for coming within `obstacle_radius_m` of an obstacle.
    #[serde(default = "d::w_obstacle")]
    pub w_obstacle: f64,
    /// Obstacle clearance, m.
    #[serde(default = "d::obstacle_radius")]
    pub obstacle_radius_m: f64,
    /// Weight on the change of rod velocity between steps (per (mm/s)²).
    #[serde(default = "d::w_jerk")]
    pub w_jerk: f64,
    /// Weight on motion along the axes the affordance locks.
    #[serde(default)]
    pub w_affordance: f64,
    /// Terminal weight.
    #[serde(default = "d::w_terminal")]
    pub w_terminal: f64,
    /// Unit of distances in the cost, m.
    #[serde(default = "d::unit")]
    pub cost_unit_m: f64,
    /// Rollout dynamics.
    #[serde(default = "d::dynamics")]
    pub dynamics: Dynamics,
    /// Finite-difference step of the Jacobian, m.
    #[serde(default = "d::fd")]
    pub jacobian_step_m: f64,
    /// Where the full rollouts run (`cpu` by default).
    #[serde(default)]
    pub device: ComputeDevice,
}

mod d {
    use super::Dynamics;
    pub fn samples() -> usize {
        500
    }
    pub fn horizon() -> usize {
        10
    }
    pub fn lambda() -> f64 {
        1.0
    }
    pub fn sigma() -> [f64; 3] {
        [0.0004; 3]
    }
    pub fn bound() -> f64 {
        0.002
    }
    pub fn w_tracking() -> f64 {
        200.0
    }
    pub fn w_obstacle() -> f64 {
        100_000.0
    }
    pub fn obstacle_radius() -> f64 {
        0.01
    }
    pub fn w_jerk() -> f64 {
        0.1
    }
    pub fn w_terminal() -> f64 {
        400.0
    }
    pub fn unit() -> f64 {
        0.001
    }
    pub fn dynamics() -> Dynamics {
        Dynamics::Jacobian
    }
    pub fn fd() -> f64 {
        0.0001
    }
}

impl Default for MppiParams {
    fn default() -> Self {
        Self {
            samples: d::samples(),
            horizon: d::horizon(),
            lambda: d::lambda(),
            sigma_m_s: d::sigma(),
            velocity_bound_m_s: d::bound(),
            w_tracking: d::w_tracking(),
            w_obstacle: d::w_obstacle(),
            obstacle_radius_m: d::obstacle_radius(),
            w_jerk: d::w_jerk(),
            w_affordance: 0.0,
            w_terminal: d::w_terminal(),
            cost_unit_m: d::unit(),
            dynamics: d::dynamics(),
            jacobian_step_m: d::fd(),
            device: ComputeDevice::Cpu,
        }
    }
}

impl MppiParams {
    /// Checks the settings.
    pub fn validate(&self, prefix: &str) -> Result<(), ParamError> {
        let f = |n: &str| format!("{prefix}{n}");
        if !(1..=100_000).contains(&self.samples) || !(1..=100).contains(&self.horizon) {
            return Err(ParamError::new(
                f("samples"),
                "samples 1..=100000, horizon 1..=100",
            ));
        }
        ParamError::positive(&f("lambda"), self.lambda)?;
        for s in self.sigma_m_s {
            ParamError::positive(&f("sigma_m_s"), s)?;
        }
        ParamError::positive(&f("velocity_bound_m_s"), self.velocity_bound_m_s)?;
        for (n, v) in [
            ("w_tracking", self.w_tracking),
            ("w_obstacle", self.w_obstacle),
            ("w_jerk", self.w_jerk),
            ("w_affordance", self.w_affordance),
            ("w_terminal", self.w_terminal),
        ] {
            ParamError::non_negative(&f(n), v)?;
        }
        ParamError::positive(&f("obstacle_radius_m"), self.obstacle_radius_m)?;
        ParamError::positive(&f("cost_unit_m"), self.cost_unit_m)?;
        ParamError::positive(&f("jacobian_step_m"), self.jacobian_step_m)?;
        if self.device == ComputeDevice::Cuda && !cfg!(feature = "cuda") {
            return Err(ParamError::new(
                f("device"),
                "`cuda` needs the actors crate's `cuda` feature, which this build left out \
                 (it is on by default: drop `--no-default-features`)",
            ));
        }
        Ok(())
    }
}

/// What the cost sees of the task at one control step.
pub struct Task<'a> {
    /// Reference tips after each of the next `horizon` steps (`horizon` entries), m.
    pub reference: &'a [V3],
    /// Obstacle centres, m.
    pub obstacles: &'a [V3],
    /// Affordance: axes whose motion is penalised, and the point it is measured from.
    pub affordance: Option<([bool; 3], V3)>,
}

/// The controller with its buffers.
pub struct Mppi {
    p: MppiParams,
    nominal: Vec<[f32; 3]>,
    noise: Vec<f32>,
    costs: Vec<f32>,
    tips: Vec<f32>,
    inputs: Vec<f32>,
    predicted: Vec<f32>,
    last_velocity: Vec<f32>,
    /// The Jacobian used in the last step.
    pub jacobian: [[f64; 3]; 3],
}

impl Mppi {
    /// A controller with every buffer allocated.
    pub fn new(p: MppiParams) -> Self {
        let (k, h) = (p.samples, p.horizon);
        Self {
            nominal: vec![[0.0; 3]; h],
            noise: vec![0.0; k * h * 3],
            costs: vec![0.0; k],
            tips: vec![0.0; k * 3],
            inputs: vec![0.0; k * 3],
            predicted: vec![0.0; k * 3],
            last_velocity: vec![0.0; k * 3],
            jacobian: [[0.0; 3]; 3],
            p,
        }
    }

    /// Its settings.
    pub fn params(&self) -> &MppiParams {
        &self.p
    }

    /// Forgets the nominal sequence (a new episode).
    pub fn reset(&mut self) {
        self.nominal.iter_mut().for_each(|v| *v = [0.0; 3]);
    }

    /// One control step: from tip `x` (measured) and rod input `u`, with `previous` the rod
    /// velocity applied last step, returns the rod velocity to apply now. `lower`/`upper`
    /// bound the rod input; `dt` is the control period.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        model: &mut ForwardModel,
        x: &V3,
        u: &V3,
        previous: &V3,
        task: &Task,
        (lower, upper): (&V3, &V3),
        dt: f64,
        rng: &mut impl rand::Rng,
    ) -> V3 {
        if task.reference.is_empty() {
            return [0.0; 3]; // nothing to track: hold still
        }
        let (k, h) = (self.p.samples, self.p.horizon.min(task.reference.len()));
        let bound = self.p.velocity_bound_m_s as f32;
        let sigma = self.p.sigma_m_s.map(|s| s as f32);
        fill_gaussian(&mut self.noise[..k * h * 3], rng);
        for s in 0..k {
            for t in 0..h {
                for i in 0..3 {
                    self.noise[(s * h + t) * 3 + i] *= sigma[i];
                }
            }
        }
        let unit = 1.0 / self.p.cost_unit_m as f32;
        let dtf = dt as f32;
        let (lo, hi) = (lower.map(|v| v as f32), upper.map(|v| v as f32));
        let xf = x.map(|v| v as f32);
        let uf = u.map(|v| v as f32);
        for s in 0..k {
            self.tips[3 * s..3 * s + 3].copy_from_slice(&xf);
            self.inputs[3 * s..3 * s + 3].copy_from_slice(&uf);
            for i in 0..3 {
                self.last_velocity[3 * s + i] = previous[i] as f32;
            }
        }
        self.costs[..k].fill(0.0);
        let weights = CostWeights::new(&self.p, unit);
        let lambda = self.p.lambda as f32;
        let mut bias = [0.0f32; 3];
        match self.p.dynamics {
            Dynamics::Jacobian => {
                self.jacobian = model.jacobian(x, u, self.p.jacobian_step_m);
            }
            Dynamics::Full => {
                let now = model.predict_one(x, u);
                bias = std::array::from_fn(|i| (x[i] - now[i]) as f32);
            }
        }
        let jac = Matrix3::from_row_slice(self.jacobian.as_flattened()).map(|v| v as f32);
        for t in 0..h {
            let reference = task.reference[t].map(|v| v as f32);
            let nominal = self.nominal[t];
            for s in 0..k {
                let e = &mut self.noise[(s * h + t) * 3..(s * h + t) * 3 + 3];
                let mut v = [0.0f32; 3];
                let mut sampling = 0.0;
                for i in 0..3 {
                    v[i] = (nominal[i] + e[i]).clamp(-bound, bound);
                    // The effective perturbation after clamping (what the update averages).
                    e[i] = v[i] - nominal[i];
                    sampling += nominal[i] * e[i] / (sigma[i] * sigma[i]);
                }
                let mut du = [0.0f32; 3];
                for i in 0..3 {
                    let before = self.inputs[3 * s + i];
                    let after = (before + v[i] * dtf).clamp(lo[i], hi[i]);
                    du[i] = after - before;
                    self.inputs[3 * s + i] = after;
                }
                if self.p.dynamics == Dynamics::Jacobian {
                    let moved = jac * Vector3::from(du);
                    let tip = &mut self.tips[3 * s..3 * s + 3];
                    tip.iter_mut()
                        .zip(moved.iter())
                        .for_each(|(x, dx)| *x += dx);
                }
                let prev = &mut self.last_velocity[3 * s..3 * s + 3];
                let mut jerk = 0.0;
                for i in 0..3 {
                    let d = (v[i] - prev[i]) * unit;
                    jerk += d * d;
                    prev[i] = v[i];
                }
                self.costs[s] += weights.w_jerk * jerk + lambda * sampling;
            }
            if self.p.dynamics == Dynamics::Full {
                model.predict(
                    &self.tips[..3 * k],
                    &self.inputs[..3 * k],
                    &mut self.predicted[..3 * k],
                );
                for s in 0..k {
                    for i in 0..3 {
                        self.tips[3 * s + i] = self.predicted[3 * s + i] + bias[i];
                    }
                }
            }
            let terminal = t + 1 == h;
            for s in 0..k {
                let tip = [self.tips[3 * s], self.tips[3 * s + 1], self.tips[3 * s + 2]];
                self.costs[s] += weights.state(&tip, &reference, task, terminal);
            }
        }
        // Path-integral update.
        let min = self.costs[..k]
            .iter()
            .copied()
            .fold(f32::INFINITY, f32::min);
        let mut total = 0.0f32;
        for c in &mut self.costs[..k] {
            *c = (-(*c - min) / lambda).exp();
            total += *c;
        }
        for t in 0..h {
            let mut step = [0.0f32; 3];
            for s in 0..k {
                let w = self.costs[s] / total;
                for i in 0..3 {
                    step[i] += w * self.noise[(s * h + t) * 3 + i];
                }
            }
            for i in 0..3 {
                self.nominal[t][i] = (self.nominal[t][i] + step[i]).clamp(-bound, bound);
            }
        }
        let apply = self.nominal[0].map(f64::from);
        self.nominal.rotate_left(1);
        if let Some(last) = self.nominal.last_mut() {
            *last = [0.0; 3];
        }
        apply
    }
}

struct CostWeights {
    w_tracking: f32,
    w_obstacle: f32,
    radius2: f32,
    w_jerk: f32,
    w_affordance: f32,
    w_terminal: f32,
    unit: f32,
}

impl CostWeights {
    fn new(p: &MppiParams, unit: f32) -> Self {
        Self {
            w_tracking: p.w_tracking as f32,
            w_obstacle: p.w_obstacle as f32,
            radius2: (p.obstacle_radius_m * p.obstacle_radius_m) as f32,
            w_jerk: p.w_jerk as f32,
            w_affordance: p.w_affordance as f32,
            w_terminal: p.w_terminal as f32,
            unit,
        }
    }

    /// Running cost of a tip (plus the terminal cost at the horizon's end).
    #[inline]
    fn state(&self, tip: &[f32; 3], reference: &[f32; 3], task: &Task, terminal: bool) -> f32 {
        let mut e2 = 0.0;
        for i in 0..3 {
            let e = (tip[i] - reference[i]) * self.unit;
            e2 += e * e;
        }
        let mut c = self.w_tracking * e2;
        if terminal {
            c += self.w_terminal * e2;
        }
        for o in task.obstacles {
            let d2: f32 = (0..3).map(|i| (tip[i] - o[i] as f32).powi(2)).sum();
            if d2 < self.radius2 {
                c += self.w_obstacle;
            }
        }
        if let Some((locked, anchor)) = &task.affordance {
            for i in 0..3 {
                if locked[i] {
                    let d = (tip[i] - anchor[i] as f32) * self.unit;
                    c += self.w_affordance * d * d;
                }
            }
        }
        c
    }
}

/// Fills `out` with standard normal samples (Box–Muller, both outputs of each pair used).
fn fill_gaussian(out: &mut [f32], rng: &mut impl rand::Rng) {
    use rand::RngExt;
    let mut i = 0;
    while i < out.len() {
        let u1: f32 = 1.0 - rng.random::<f32>();
        let u2: f32 = rng.random::<f32>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
        out[i] = r * c;
        if i + 1 < out.len() {
            out[i + 1] = r * s;
        }
        i += 2;
    }
}

/// The damped pseudo-inverse `Jᵀ (J Jᵀ + μ² I)⁻¹` of a 3 × 3 Jacobian (the open-loop
/// controller of the ablation, `u̇ = J⁺ ẋ`), or `None` if it is singular.
pub fn damped_pinv(j: &Matrix3<f64>, mu: f64) -> Option<Matrix3<f64>> {
    let a = j * j.transpose() + Matrix3::from_diagonal_element(mu * mu);
    Some(j.transpose() * inverse3(&a)?)
}

/// The open-loop law's rod step for a tip step `e`: `Δu = J⁺ e` with the damped pseudo-inverse
/// (damping `mu`) of the Jacobian `jac` (row-major, as [`ForwardModel::jacobian`] gives it),
/// each rod within `±bound`; `None` where `J Jᵀ + μ² I` is singular.
pub fn open_loop_step(jac: &[[f64; 3]; 3], e: &V3, mu: f64, bound: f64) -> Option<V3> {
    let pinv = damped_pinv(&Matrix3::from_row_slice(jac.as_flattened()), mu)?;
    Some(
        (pinv * Vector3::from(*e))
            .map(|du| du.clamp(-bound, bound))
            .into(),
    )
}

/// The inverse of `a` by its adjugate, or `None` where the determinant is not finite or below
/// `1e-300` in magnitude.
///
/// Not [`Matrix3::try_inverse`]: that negates the `(1, 0)` cofactor after subtracting, which
/// turns an exact zero into `−0`; the cross products of the rows give every cofactor as the
/// difference it is.
fn inverse3(a: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let det = a.determinant();
    if !det.is_finite() || det.abs() < 1e-300 {
        return None;
    }
    let (r0, r1, r2) = (a.row(0), a.row(1), a.row(2));
    // Row k of the adjugate's transpose is the cross product of the other two rows.
    let cofactors = Matrix3::from_rows(&[r1.cross(&r2), r2.cross(&r0), r0.cross(&r1)]);
    Some(cofactors.transpose() / det)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::{bits, draw};

    #[test]
    fn the_gpu_is_refused_where_it_is_not_built() {
        let p = MppiParams {
            device: ComputeDevice::Cuda,
            ..MppiParams::default()
        };
        let checked = p.validate("mppi.");
        if cfg!(feature = "cuda") {
            assert!(checked.is_ok(), "{checked:?}");
        } else {
            let e = checked.expect_err("no cuda feature").to_string();
            assert!(
                e.contains("mppi.device") && e.contains("`cuda` feature"),
                "{e}"
            );
        }
        assert!(MppiParams::default().validate("mppi.").is_ok());
    }

    #[test]
    fn the_open_loop_step_follows_the_tip_step_within_the_bound() {
        let j = [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 1.0]];
        // Undamped, a tip step maps back exactly; damped, each direction shrinks by σ²/(σ²+μ²).
        let du = open_loop_step(&j, &[1e-3, -2e-3, 5e-4], 0.0, 1.0).expect("regular");
        for (got, want) in du.iter().zip([1e-4, -2e-4, 5e-4]) {
            assert!((got - want).abs() < 1e-12, "{du:?}");
        }
        let du = open_loop_step(&j, &[0.0, 0.0, 5e-4], 0.5, 1.0).expect("regular");
        assert!((du[2] - 5e-4 / 1.25).abs() < 1e-12, "{du:?}");
        // Each rod within the bound.
        let du = open_loop_step(&j, &[1e-2, 0.0, 1e-2], 0.0, 1e-4).expect("regular");
        assert_eq!([du[0], du[2]], [1e-4, 1e-4]);
        assert!(open_loop_step(&[[0.0; 3]; 3], &[1e-3; 3], 0.0, 1.0).is_none());
    }

    #[test]
    fn pseudo_inverse_inverts_a_regular_jacobian() {
        let j = Matrix3::new(10.0, 0.5, 0.0, 0.2, 9.0, -0.3, 0.1, 0.0, 1.0);
        let p = damped_pinv(&j, 0.0).expect("regular");
        assert!((j * p - Matrix3::identity()).abs().max() < 1e-12);
        assert!(damped_pinv(&Matrix3::zeros(), 0.0).is_none());
    }

    /// The hand-written algebra these functions replaced, kept as the oracle of their bits.
    mod before {
        pub fn inverse3(a: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
            let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
                - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
                + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
            if !det.is_finite() || det.abs() < 1e-300 {
                return None;
            }
            let mut m = [[0.0; 3]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    let (r1, r2) = ((c + 1) % 3, (c + 2) % 3);
                    let (c1, c2) = ((r + 1) % 3, (r + 2) % 3);
                    m[r][c] = (a[r1][c1] * a[r2][c2] - a[r1][c2] * a[r2][c1]) / det;
                }
            }
            Some(m)
        }

        pub fn open_loop_step(
            j: &[[f64; 3]; 3],
            e: &[f64; 3],
            mu: f64,
            bound: f64,
        ) -> Option<[f64; 3]> {
            let mut a = [[0.0; 3]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    a[r][c] = (0..3).map(|k| j[r][k] * j[c][k]).sum::<f64>()
                        + if r == c { mu * mu } else { 0.0 };
                }
            }
            let inv = inverse3(&a)?;
            let mut pinv = [[0.0; 3]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    pinv[r][c] = (0..3).map(|k| j[k][r] * inv[k][c]).sum();
                }
            }
            Some(std::array::from_fn(|r| {
                (0..3)
                    .map(|c| pinv[r][c] * e[c])
                    .sum::<f64>()
                    .clamp(-bound, bound)
            }))
        }
    }

    #[test]
    fn the_inverse_and_the_open_loop_step_keep_the_hand_written_bits() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut regular = 0;
        for case in 0..600 {
            // Jacobians of the robot's size (mm per mm), some with exact zeros; a few singular.
            let mut j: [[f64; 3]; 3] =
                std::array::from_fn(|_| std::array::from_fn(|_| draw(&mut rng, 2.0)));
            if case % 50 == 0 {
                j[2] = j[1];
            }
            let e = std::array::from_fn(|_| draw(&mut rng, 1e-3));
            let mu = [0.0, 1e-3, 0.5][case % 3];
            let a = Matrix3::from_row_slice(j.as_flattened());
            let want = before::inverse3(&j).map(|m| bits(m.into_iter().flatten()));
            let got = inverse3(&a).map(|m| bits(m.transpose().iter().copied()));
            assert_eq!(got, want, "inverse of {j:?}");
            let want = before::open_loop_step(&j, &e, mu, 2e-4).map(bits);
            let got = open_loop_step(&j, &e, mu, 2e-4).map(bits);
            assert_eq!(got, want, "step for {j:?}, {e:?}, μ = {mu}");
            regular += usize::from(got.is_some());
        }
        assert!(regular > 500, "{regular} regular cases");
    }
}
