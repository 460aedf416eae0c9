//! The wrist camera: the red blob's 3-D position in ⟨c⟩, as a cheap webcam estimates it.
//!
//! Errors, in order:
//! - **visibility**: the blob is a disc of radius [`BLOB_RADIUS`]; near the image border only
//!   part of it is inside the image. Below `min_visible` of it the blob is not seen; a partly
//!   visible blob's centroid is pulled toward the image centre and its noise grows;
//! - **estimation error** ([`measurement_sigma`]): white, per axis, growing with depth and
//!   largest along the optical axis z; plus a per-episode depth scale error;
//! - **injected noise**: `n = w·ζ(t)` per axis, ζ a [`WaveNoise`] (Pierson–Moskowitz), with
//!   `w` from the episode setup and fresh wave phases every episode.

use rand::SeedableRng;
use runtime_core::message::Vector3;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::msgs::{BlobObservation, EpisodeSetup};
use super::noise::WaveNoise;
use super::task::{BLOB_RADIUS, HALF_FOV_TAN};

/// Standard deviation of the camera's estimate of each axis at blob position `r` with visible
/// fraction `visible` (the model the EKF and the planner also use).
pub fn measurement_sigma(r: &[f64; 3], visible: f64) -> [f64; 3] {
    let depth = r[2].max(0.0);
    let inflate = 1.0 / visible.clamp(0.05, 1.0).sqrt();
    [
        (0.002 + 0.01 * depth) * inflate,
        (0.002 + 0.01 * depth) * inflate,
        (0.003 + 0.025 * depth) * inflate,
    ]
}

/// Fraction of the blob at `r` inside the image (product of the two axes' overlap).
pub fn visible_fraction(r: &[f64; 3]) -> f64 {
    if r[2] <= 0.02 {
        return 0.0;
    }
    let rho = BLOB_RADIUS / r[2];
    let axis = |t: f64, half: f64| ((half - t.abs() + rho) / (2.0 * rho)).clamp(0.0, 1.0);
    axis(r[0] / r[2], HALF_FOV_TAN[0]) * axis(r[1] / r[2], HALF_FOV_TAN[1])
}

/// Parameters of [`Camera`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// Wind speed of the Pierson–Moskowitz sea state, m/s.
    #[serde(default = "d::wind")]
    pub wind_speed: f64,
    /// Number of waves summed per axis.
    #[serde(default = "d::waves")]
    pub waves: usize,
    /// Visible fraction below which the blob is not seen.
    #[serde(default = "d::min_visible")]
    pub min_visible: f64,
    /// Standard deviation of the per-episode depth scale error.
    #[serde(default = "d::depth_scale")]
    pub depth_scale_sigma: f64,
}

mod d {
    pub fn wind() -> f64 {
        8.0
    }
    pub fn waves() -> usize {
        48
    }
    pub fn min_visible() -> f64 {
        0.1
    }
    pub fn depth_scale() -> f64 {
        0.02
    }
}

impl Params for CameraParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("wind_speed", self.wind_speed)?;
        if self.waves == 0 || self.waves > 4096 {
            return Err(ParamError::new("waves", "expected 1..=4096"));
        }
        if !(0.0..1.0).contains(&self.min_visible) {
            return Err(ParamError::new(
                "min_visible",
                "expected a fraction in [0, 1)",
            ));
        }
        ParamError::non_negative("depth_scale_sigma", self.depth_scale_sigma)
    }
}

/// The wrist camera; see the module docs.
pub struct Camera {
    p: CameraParams,
    truth: Input<Vector3>,
    setup: Input<EpisodeSetup>,
    out: Output<BlobObservation>,
    waves: [WaveNoise; 3],
    depth_scale: f64,
    episode_start: Time,
}

impl Camera {
    fn new_episode(&mut self, ctx: &mut Context) {
        let (wind, n) = (self.p.wind_speed, self.p.waves);
        self.waves = [
            WaveNoise::new(wind, n, ctx.rng()),
            WaveNoise::new(wind, n, ctx.rng()),
            WaveNoise::new(wind, n, ctx.rng()),
        ];
        self.depth_scale = 1.0 + self.p.depth_scale_sigma * ctx.gaussian();
        self.episode_start = ctx.now();
    }
}

impl Actor for Camera {
    type Params = CameraParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Vector3>("truth", "true blob position in the camera frame"),
        PortSpec::latest::<EpisodeSetup>("setup", "noise scale of the episode"),
        PortSpec::output::<BlobObservation>("observation", "measured blob position"),
    ];

    fn build(p: CameraParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let mut rng = rand_chacha::ChaCha8Rng::from_seed([0; 32]);
        let waves = [
            WaveNoise::new(p.wind_speed, 1, &mut rng),
            WaveNoise::new(p.wind_speed, 1, &mut rng),
            WaveNoise::new(p.wind_speed, 1, &mut rng),
        ];
        Ok(Self {
            truth: ports.input("truth")?,
            setup: ports.input("setup")?,
            out: ports.output("observation")?,
            waves,
            depth_scale: 1.0,
            episode_start: Time::ZERO,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.new_episode(ctx);
        Ok(())
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Some(truth) = self.truth.latest().map(|m| m.xyz) else {
            return Ok(());
        };
        if !truth.iter().all(|v| v.is_finite()) {
            return Err(ActorError::failed("non-finite blob position refused"));
        }
        let w = self.setup.latest().map_or(0.0, |s| s.noise_scale);
        let visible = visible_fraction(&truth);
        let mut obs = BlobObservation {
            visible_fraction: visible,
            ..Default::default()
        };
        if visible >= self.p.min_visible {
            let sigma = measurement_sigma(&truth, visible);
            let t = ctx.now().since(self.episode_start).as_secs_f64();
            let pull = (1.0 - visible) * BLOB_RADIUS * 0.5;
            for k in 0..3 {
                let mut v = truth[k];
                if k < 2 {
                    v -= v.signum() * pull; // the visible part's centroid lies inward
                } else {
                    v *= self.depth_scale;
                }
                obs.r[k] = v + sigma[k] * ctx.gaussian() + w * self.waves[k].elevation(t, k as f64);
            }
            obs.visible = 1;
        }
        self.out.publish(obs)?;
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        self.new_episode(ctx);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_centred_blob_is_fully_visible_and_one_outside_is_not() {
        assert_eq!(visible_fraction(&[0.0, 0.0, 0.2]), 1.0);
        assert_eq!(visible_fraction(&[0.5, 0.0, 0.2]), 0.0);
        let edge = visible_fraction(&[HALF_FOV_TAN[0] * 0.2, 0.0, 0.2]);
        assert!(
            (edge - 0.5).abs() < 1e-9,
            "a blob centred on the border is half visible: {edge}"
        );
    }

    #[test]
    fn depth_is_the_noisiest_axis() {
        let s = measurement_sigma(&[0.0, 0.0, 0.2], 1.0);
        assert!(s[2] > 1.5 * s[0] && s[0] == s[1]);
        assert!(measurement_sigma(&[0.0, 0.0, 0.2], 0.25)[0] > s[0]);
    }
}
