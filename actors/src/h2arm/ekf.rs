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
    pub mean: [f64; 3],
    /// Its covariance, m².
    pub cov: [[f64; 3]; 3],
}

impl Ekf {
    /// A filter starting from measurement `z` with variances `r`.
    pub fn from_measurement(z: [f64; 3], r: [f64; 3]) -> Self {
        let mut cov = [[0.0; 3]; 3];
        for k in 0..3 {
            cov[k][k] = r[k];
        }
        Self { mean: z, cov }
    }

    /// Moves the mean by `delta`, adding process noise of variance `q[k]` on axis `k`.
    pub fn predict(&mut self, delta: [f64; 3], q: [f64; 3]) {
        for k in 0..3 {
            self.mean[k] += delta[k];
            self.cov[k][k] += q[k];
        }
    }

    /// Fuses a direct measurement `z` of the error with per-axis variances `r`. Returns the
    /// normalised innovation squared (for consistency checks), or `None` if the update was
    /// numerically impossible (the state is then left as it was).
    pub fn update(&mut self, z: [f64; 3], r: [f64; 3]) -> Option<f64> {
        let mut s = self.cov;
        for k in 0..3 {
            s[k][k] += r[k];
        }
        let innovation = [
            z[0] - self.mean[0],
            z[1] - self.mean[1],
            z[2] - self.mean[2],
        ];
        let s_inv_nu = solve3(&s, &innovation)?;
        let nis = (0..3).map(|k| innovation[k] * s_inv_nu[k]).sum::<f64>();
        // K = P S⁻¹, solved column by column (S symmetric).
        let mut k_gain = [[0.0; 3]; 3];
        for row in 0..3 {
            let col = solve3(&s, &self.cov[row])?;
            k_gain[row] = col;
        }
        let mut mean = self.mean;
        for row in 0..3 {
            mean[row] += (0..3).map(|c| k_gain[row][c] * innovation[c]).sum::<f64>();
        }
        let mut cov = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                cov[a][b] =
                    self.cov[a][b] - (0..3).map(|c| k_gain[a][c] * self.cov[c][b]).sum::<f64>();
            }
        }
        // Keep it symmetric against round-off.
        for a in 0..3 {
            for b in 0..a {
                let m = 0.5 * (cov[a][b] + cov[b][a]);
                cov[a][b] = m;
                cov[b][a] = m;
            }
        }
        if !mean
            .iter()
            .chain(cov.iter().flatten())
            .all(|v| v.is_finite())
        {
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
            let r_var = self.measurement_variance(&obs);
            let z = error_of(&obs.r);
            match (&mut self.filter, visible) {
                (None, false) => {}
                (None, true) => self.filter = Some(Ekf::from_measurement(z, r_var)),
                (Some(f), _) => {
                    let dq: Vec<f64> = (0..4).map(|k| joints[k] - self.last_joints[k]).collect();
                    let r_est = [f.mean[0], f.mean[1], f.mean[2] + TARGET_DEPTH];
                    let j = image_jacobian(&self.last_joints, &r_est);
                    let delta: [f64; 3] =
                        std::array::from_fn(|i| (0..4).map(|k| j[i][k] * dq[k]).sum());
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
                b.mean[..3].copy_from_slice(&f.mean);
                for a in 0..3 {
                    b.covariance[a][..3].copy_from_slice(&f.cov[a]);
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
        let (r, q): ([f64; 3], [f64; 3]) = ([4e-6, 4e-6, 1e-4], [9e-6, 9e-6, 9e-6]);
        let (runs, steps) = (200, 30);
        let mut nees_sum = 0.0;
        for _ in 0..runs {
            let mut truth = [0.1, -0.05, 0.12];
            let z0 = std::array::from_fn(|k| truth[k] + r[k].sqrt() * gaussian(&mut rng));
            let mut f = Ekf::from_measurement(z0, r);
            for _ in 0..steps {
                let delta = [-0.004, 0.002, -0.005];
                for k in 0..3 {
                    truth[k] += delta[k] + q[k].sqrt() * gaussian(&mut rng);
                }
                f.predict(delta, q);
                let z = std::array::from_fn(|k| truth[k] + r[k].sqrt() * gaussian(&mut rng));
                f.update(z, r).expect("update");
            }
            let err: [f64; 3] = std::array::from_fn(|k| truth[k] - f.mean[k]);
            let p_inv_err = solve3(&f.cov, &err).expect("invertible");
            nees_sum += (0..3).map(|k| err[k] * p_inv_err[k]).sum::<f64>();
        }
        // Mean NEES over 200 runs of a 3-D state: chi²(600)/200, 99 % interval ≈ [2.58, 3.46].
        let mean = nees_sum / runs as f64;
        assert!((2.58..3.46).contains(&mean), "mean NEES {mean}");
    }

    #[test]
    fn a_singular_update_leaves_the_state_alone() {
        let mut f = Ekf::from_measurement([0.1, 0.0, 0.0], [1e-4; 3]);
        let before = f.clone();
        assert!(f.update([f64::NAN, 0.0, 0.0], [1e-4; 3]).is_none());
        assert_eq!(f, before);
    }
}
