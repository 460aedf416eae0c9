//! The estimator: an extended Kalman filter over the error `e = r − r*` (blob relative to where
//! it should be, in the camera frame), with the camera as its only sensor.
//!
//! - **Predict** with the arm's dead-reckoned joint motion since the last update (the LLC's
//!   estimate `q̄`; there are no encoders): `e ← e + J(q̄, e + r*)·Δq̄`, `J` the image Jacobian —
//!   the linearisation that makes this an *extended* filter. Process noise grows with the
//!   motion, because the arm does not repeat what it is told: `Q = q₀² + (κ·|Δe|)²`.
//! - **Update** with each observation: `H = I`, `R` the camera model
//!   ([`measurement_sigma`], state dependent) plus the variance of the injected noise for the
//!   episode's scale `w`. Observations without the blob only predict.

use nalgebra::{Matrix3, Vector3, Vector4};
use runtime_core::message::{Belief, Vector};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::camera::measurement_sigma;
use super::kinematics::{HOME, image_jacobian, solve3};
use super::msgs::{BlobObservation, EpisodeSetup};
use super::noise::spectrum_integral;
use super::task::{TARGET_DEPTH, error_of};

/// Mean and covariance of the error estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct Ekf {
    /// Estimated error, m.
    pub mean: Vector3<f64>,
    /// Its covariance, m².
    pub cov: Matrix3<f64>,
}

impl Ekf {
    /// A filter starting from measurement `z` with variances `r`.
    pub fn from_measurement(z: Vector3<f64>, r: Vector3<f64>) -> Self {
        Self {
            mean: z,
            cov: Matrix3::from_diagonal(&r),
        }
    }

    /// Moves the mean by `delta`, adding process noise of variance `q[k]` on axis `k`.
    pub fn predict(&mut self, delta: Vector3<f64>, q: Vector3<f64>) {
        self.mean += delta;
        self.cov.set_diagonal(&(self.cov.diagonal() + q));
    }

    /// Fuses a direct measurement `z` of the error with per-axis variances `r`. Returns the
    /// normalised innovation squared (for consistency checks), or `None` if the update was
    /// numerically impossible (the state is then left as it was).
    pub fn update(&mut self, z: Vector3<f64>, r: Vector3<f64>) -> Option<f64> {
        let p = &self.cov;
        let mut s = *p;
        s.set_diagonal(&(p.diagonal() + r));
        let innovation = z - self.mean;
        let nis = innovation.dot(&solve3(&s, &innovation)?);
        // K = P S⁻¹, solved row by row (S and P symmetric).
        let mut gain = Matrix3::zeros();
        for row in 0..3 {
            gain.set_row(row, &solve3(&s, &p.row(row).transpose())?.transpose());
        }
        let mean = self.mean + gain * innovation;
        let mut cov = p - gain * p;
        // Keep it symmetric against round-off.
        for a in 0..3 {
            for b in 0..a {
                let m = 0.5 * (cov[(a, b)] + cov[(b, a)]);
                cov[(a, b)] = m;
                cov[(b, a)] = m;
            }
        }
        if !mean.iter().chain(cov.iter()).all(|v| v.is_finite()) {
            return None;
        }
        self.mean = mean;
        self.cov = cov;
        Some(nis)
    }
}

/// Parameters of [`Estimator`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EstimatorParams {
    /// Process noise floor per step, m.
    #[serde(default = "d::q0")]
    pub process_noise: f64,
    /// Process noise per metre of predicted motion (non-repeatability).
    #[serde(default = "d::kappa")]
    pub motion_noise: f64,
    /// Wind speed of the camera's sea state (to know the injected noise's variance), m/s.
    #[serde(default = "d::wind")]
    pub wind_speed: f64,
}

mod d {
    pub fn q0() -> f64 {
        0.003
    }
    pub fn kappa() -> f64 {
        0.3
    }
    pub fn wind() -> f64 {
        8.0
    }
}

impl Params for EstimatorParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::non_negative("process_noise", self.process_noise)?;
        ParamError::non_negative("motion_noise", self.motion_noise)?;
        ParamError::positive("wind_speed", self.wind_speed)
    }
}

/// The EKF actor; see the module docs.
pub struct Estimator {
    p: EstimatorParams,
    observation: Input<BlobObservation>,
    joints: Input<Vector>,
    setup: Input<EpisodeSetup>,
    belief: Output<Belief>,
    filter: Option<Ekf>,
    last_joints: [f64; 4],
    /// Updates refused as numerically impossible.
    pub refused: u64,
}

impl Estimator {
    fn measurement_variance(&mut self, obs: &BlobObservation) -> [f64; 3] {
        let w = self.setup.latest().map_or(0.0, |s| s.noise_scale);
        let injected = w * w * spectrum_integral(self.p.wind_speed);
        measurement_sigma(&obs.r, obs.visible_fraction).map(|s| s * s + injected)
    }
}

impl Actor for Estimator {
    type Params = EstimatorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<BlobObservation>("observation", 8, "camera measurements"),
        PortSpec::latest::<Vector>("joints", "dead-reckoned joint estimate q̄ from the LLC"),
        PortSpec::latest::<EpisodeSetup>("setup", "noise scale of the episode"),
        PortSpec::output::<Belief>("belief", "mean and covariance of e = r − r*"),
    ];

    fn build(p: EstimatorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            observation: ports.input("observation")?,
            joints: ports.input("joints")?,
            setup: ports.input("setup")?,
            belief: ports.output("belief")?,
            filter: None,
            last_joints: HOME,
            refused: 0,
            p,
        })
    }

    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        while let Some(obs) = self.observation.recv() {
            let joints = match self.joints.latest() {
                Some(v) if v.len == 4 && v.as_slice().iter().all(|x| x.is_finite()) => {
                    [v.values[0], v.values[1], v.values[2], v.values[3]]
                }
                _ => self.last_joints,
            };
            let visible = obs.visible == 1 && obs.r.iter().all(|v| v.is_finite());
            let r_var = Vector3::from(self.measurement_variance(&obs));
            let z = Vector3::from(error_of(&obs.r));
            match (&mut self.filter, visible) {
                (None, false) => {}
                (None, true) => self.filter = Some(Ekf::from_measurement(z, r_var)),
                (Some(f), _) => {
                    let dq = Vector4::from(joints) - Vector4::from(self.last_joints);
                    let r_est = [f.mean[0], f.mean[1], f.mean[2] + TARGET_DEPTH];
                    let delta = image_jacobian(&self.last_joints, &r_est) * dq;
                    let q = delta
                        .map(|d| self.p.process_noise.powi(2) + (self.p.motion_noise * d).powi(2));
                    f.predict(delta, q);
                    if visible && f.update(z, r_var).is_none() {
                        self.refused += 1;
                    }
                }
            }
            self.last_joints = joints;
            if let Some(f) = &self.filter {
                let mut b = Belief {
                    dim: 3,
                    ..Default::default()
                };
                b.mean[..3].copy_from_slice(f.mean.as_slice());
                for (a, row) in f.cov.row_iter().enumerate() {
                    for (c, v) in row.iter().enumerate() {
                        b.covariance[a][c] = *v;
                    }
                }
                self.belief.publish(b)?;
            }
        }
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        // Inputs are not drained: the reset runs before the next tick, whose observation is
        // already the new episode's.
        self.filter = None;
        self.last_joints = HOME;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    use runtime_core::actor::gaussian;

    #[test]
    fn the_filter_is_consistent_nees_within_chi_square_bounds() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (r, q) = (
            Vector3::<f64>::new(4e-6, 4e-6, 1e-4),
            Vector3::<f64>::repeat(9e-6),
        );
        let (runs, steps) = (200, 30);
        let mut nees_sum = 0.0;
        for _ in 0..runs {
            let mut truth = Vector3::new(0.1, -0.05, 0.12);
            let z0 = truth + r.map(|v| v.sqrt() * gaussian(&mut rng));
            let mut f = Ekf::from_measurement(z0, r);
            for _ in 0..steps {
                let delta = Vector3::new(-0.004, 0.002, -0.005);
                truth += delta + q.map(|v| v.sqrt() * gaussian(&mut rng));
                f.predict(delta, q);
                let z = truth + r.map(|v| v.sqrt() * gaussian(&mut rng));
                f.update(z, r).expect("update");
            }
            let err = truth - f.mean;
            nees_sum += err.dot(&solve3(&f.cov, &err).expect("invertible"));
        }
        // Mean NEES over 200 runs of a 3-D state: chi²(600)/200, 99 % interval ≈ [2.58, 3.46].
        let mean = nees_sum / runs as f64;
        assert!((2.58..3.46).contains(&mean), "mean NEES {mean}");
    }

    #[test]
    fn a_singular_update_leaves_the_state_alone() {
        let mut f = Ekf::from_measurement(Vector3::new(0.1, 0.0, 0.0), Vector3::repeat(1e-4));
        let before = f.clone();
        assert!(
            f.update(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::repeat(1e-4))
                .is_none()
        );
        assert_eq!(f, before);
    }

    /// The hand-written update this module replaced, kept as the oracle of its bits (with the
    /// separately checked [`solve3`]): the new mean and covariance, row-major, and the NIS.
    fn update_before(
        mean: [f64; 3],
        cov: [[f64; 3]; 3],
        z: [f64; 3],
        r: [f64; 3],
    ) -> Option<Vec<f64>> {
        let solve3 = |a: &[[f64; 3]; 3], b: &[f64; 3]| {
            solve3(
                &Matrix3::from_row_slice(a.as_flattened()),
                &Vector3::from(*b),
            )
            .map(<[f64; 3]>::from)
        };
        let mut s = cov;
        for k in 0..3 {
            s[k][k] += r[k];
        }
        let innovation = [z[0] - mean[0], z[1] - mean[1], z[2] - mean[2]];
        let s_inv_nu = solve3(&s, &innovation)?;
        let nis = (0..3).map(|k| innovation[k] * s_inv_nu[k]).sum::<f64>();
        let mut k_gain = [[0.0; 3]; 3];
        for row in 0..3 {
            k_gain[row] = solve3(&s, &cov[row])?;
        }
        let mut new_mean = mean;
        for row in 0..3 {
            new_mean[row] += (0..3).map(|c| k_gain[row][c] * innovation[c]).sum::<f64>();
        }
        let mut new_cov = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                new_cov[a][b] = cov[a][b] - (0..3).map(|c| k_gain[a][c] * cov[c][b]).sum::<f64>();
            }
        }
        for a in 0..3 {
            for b in 0..a {
                let m = 0.5 * (new_cov[a][b] + new_cov[b][a]);
                new_cov[a][b] = m;
                new_cov[b][a] = m;
            }
        }
        let out: Vec<f64> = new_mean
            .into_iter()
            .chain(new_cov.into_iter().flatten())
            .collect();
        out.iter()
            .all(|v| v.is_finite())
            .then(|| out.into_iter().chain([nis]).collect())
    }

    #[test]
    fn the_update_keeps_the_hand_written_bits() {
        use rand::RngExt;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut fused = 0;
        for case in 0..500 {
            // A covariance LLᵀ (some entries of L exactly zero), a measurement and its noise.
            let l: [[f64; 3]; 3] = std::array::from_fn(|i| {
                std::array::from_fn(|k| match (k <= i, rng.random_range(0..4)) {
                    (false, _) | (true, 0) => 0.0,
                    _ => 0.01 * gaussian(&mut rng),
                })
            });
            let cov: [[f64; 3]; 3] = std::array::from_fn(|a| {
                std::array::from_fn(|b| (0..3).map(|k| l[a][k] * l[b][k]).sum())
            });
            let mean: [f64; 3] = std::array::from_fn(|_| 0.1 * gaussian(&mut rng));
            let z: [f64; 3] = std::array::from_fn(|k| {
                if case % 7 == 0 {
                    mean[k]
                } else {
                    0.1 * gaussian(&mut rng)
                }
            });
            let r: [f64; 3] = std::array::from_fn(|_| [0.0, 4e-6, 1e-4][rng.random_range(0..3)]);
            let want = update_before(mean, cov, z, r);
            let mut f = Ekf {
                mean: mean.into(),
                cov: Matrix3::from_row_slice(cov.as_flattened()),
            };
            let got = f.update(z.into(), r.into()).map(|nis| {
                f.mean
                    .iter()
                    .chain(f.cov.transpose().iter())
                    .copied()
                    .chain([nis])
                    .collect::<Vec<_>>()
            });
            let bits = |v: Option<Vec<f64>>| {
                v.map(|v| v.into_iter().map(f64::to_bits).collect::<Vec<_>>())
            };
            assert_eq!(
                bits(got.clone()),
                bits(want),
                "mean {mean:?}, cov {cov:?}, z {z:?}, r {r:?}"
            );
            fused += usize::from(got.is_some());
        }
        assert!(fused > 400, "{fused} updates fused");
    }
}
