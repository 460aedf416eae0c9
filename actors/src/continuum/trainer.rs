//! The trainer actor: records the demonstrations and fits every model to them.
//!
//! **Recording.** While the study collects, each new camera observation is paired with the
//! encoders of that moment (a sample `(u, x)` at the camera's 15 Hz).
//!
//! **Training** runs when the study bumps `train_request`: the ANODE (and the NODE, if listed:
//! the same points) from `anode.points` random samples, MLP and NARX from all of them
//! ([`super::train`]). Each model's weights are
//! saved as `<out_dir>/<model>.safetensors` (if set) and published as a weights blob. In
//! deterministic mode a run's duration is modelled as `Σ steps × cost_per_step_us`; the weights
//! themselves are deterministic too (seeded draws, initialisation and shuffling).

use std::path::PathBuf;
use std::time::Duration;

use runtime_core::message::{Blob, Vector3};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::model::ModelSpec;
use super::msgs::{EpisodeSetup, Phase};
use super::train::{Draws, Sample, TrainConfig, train};

/// Parameters of [`Trainer`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainerParams {
    /// The models to train.
    pub models: Vec<ModelSpec>,
    /// Settings for the ANODE and the NODE.
    #[serde(default)]
    pub anode: TrainConfig,
    /// Settings for the MLP and the NARX.
    #[serde(default = "baseline_default")]
    pub baselines: TrainConfig,
    /// Where to save the weights; none: not saved.
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
    /// Simulated cost of one optimiser step, µs (deterministic mode).
    #[serde(default = "default_cost")]
    pub cost_per_step_us: f64,
    /// Sign the offers with this Ed25519 key (`runtime keygen`), for controllers that trust it.
    #[serde(default)]
    pub signing_key: Option<PathBuf>,
}

fn baseline_default() -> TrainConfig {
    TrainConfig {
        iterations: 6000,
        ..TrainConfig::default()
    }
}

fn default_cost() -> f64 {
    5000.0
}

/// Checks a list of models: valid sizes, each kind at most once.
pub fn check_models(models: &[ModelSpec]) -> Result<(), ParamError> {
    for (i, m) in models.iter().enumerate() {
        m.check()
            .map_err(|e| ParamError::new(format!("models.{i}"), e.to_string()))?;
        if models[..i].iter().any(|o| o.kind == m.kind) {
            return Err(ParamError::new(
                format!("models.{i}"),
                "each kind at most once",
            ));
        }
    }
    Ok(())
}

impl Params for TrainerParams {
    fn validate(&self) -> Result<(), ParamError> {
        check_models(&self.models)?;
        self.anode.check("anode")?;
        self.baselines.check("baselines")?;
        ParamError::non_negative("cost_per_step_us", self.cost_per_step_us)
    }
}

/// The trainer; see the module docs.
pub struct Trainer {
    p: TrainerParams,
    observation: Input<Vector3>,
    encoders: Input<Vector3>,
    setup: Input<EpisodeSetup>,
    weights: Output<Blob>,
    signer: runtime_core::swap::Signer,
    /// The recorded demonstrations.
    pub samples: Vec<Sample>,
    last_observation: u64,
    trained_request: u64,
    busy: Duration,
}

impl Trainer {
    fn train_all(&mut self, ctx: &mut Context, version: u64) -> Result<(), ActorError> {
        tracing::info!(
            samples = self.samples.len(),
            "training {} models",
            self.p.models.len()
        );
        let mut steps = 0;
        let mut draws = Draws::default();
        for spec in self.p.models.clone() {
            let mut private = draws.private(spec.kind, ctx.rng());
            let rng = match private.as_mut() {
                Some(r) => r,
                None => ctx.rng(),
            };
            let config = if spec.kind.is_flow() {
                &self.p.anode
            } else {
                &self.p.baselines
            };
            let name = spec.kind.name();
            let started = std::time::Instant::now();
            let result = train(
                &spec,
                &self.samples,
                config,
                rng,
                version,
                |step, loss, held| {
                    if step % (config.validate_every * 20) == 0 {
                        tracing::info!(
                            model = name,
                            "step {step}: loss {loss:.5}, held out {held:.5}"
                        );
                    }
                },
            );
            let (weights, report) = match result {
                Ok(r) => r,
                Err(e) => {
                    tracing::error!(model = name, "training failed: {e}");
                    continue;
                }
            };
            steps += report.iterations;
            tracing::info!(
                model = name,
                "trained on {} samples ({} held out) in {:.1} s: {} steps, best held-out loss {:.5} at step {}, held-out RMSE {:.3} mm",
                report.samples.0,
                report.samples.1,
                started.elapsed().as_secs_f64(),
                report.iterations,
                report.best.0,
                report.best.1,
                report.validation_rmse_m * 1e3
            );
            let bytes = weights
                .to_safetensors()
                .map_err(|e| ActorError::Source(Box::new(e)))
                .and_then(|b| self.signer.sign(b))?;
            if let Some(dir) = &self.p.out_dir {
                let path = dir.join(format!("{name}.safetensors"));
                match std::fs::create_dir_all(dir).and_then(|()| std::fs::write(&path, &bytes)) {
                    Ok(()) => tracing::info!("saved {}", path.display()),
                    Err(e) => tracing::warn!("could not save {}: {e}", path.display()),
                }
            }
            self.weights.publish(Blob::new("safetensors", bytes))?;
        }
        self.busy = Duration::from_secs_f64(steps as f64 * self.p.cost_per_step_us * 1e-6);
        Ok(())
    }
}

impl Actor for Trainer {
    type Params = TrainerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Vector3>("observation", "the camera's tip, m"),
        PortSpec::latest::<Vector3>("encoders", "rod displacements, m"),
        PortSpec::latest::<EpisodeSetup>("setup", "when to record, when to train"),
        PortSpec::blob_output("weights", "trained weights, safetensors"),
    ];

    fn build(p: TrainerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            observation: ports.input("observation")?,
            encoders: ports.input("encoders")?,
            setup: ports.input("setup")?,
            weights: ports.blob_output("weights")?,
            signer: runtime_core::swap::Signer::new(p.signing_key.as_deref())?,
            samples: Vec::new(),
            last_observation: 0,
            trained_request: 0,
            busy: Duration::ZERO,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.busy = Duration::ZERO;
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        if Phase::from_u64(setup.phase) == Some(Phase::Collect) {
            let obs = self.observation.latest().copied();
            let enc = self.encoders.latest().copied();
            if let (Some(obs), Some(enc)) = (obs, enc) {
                let fresh = obs.header.stamp_ns > self.last_observation
                    && obs.header.stamp_ns > setup.header.stamp_ns;
                if fresh && obs.xyz.iter().chain(&enc.xyz).all(|v| v.is_finite()) {
                    self.last_observation = obs.header.stamp_ns;
                    self.samples.push(Sample {
                        u: enc.xyz,
                        x: obs.xyz,
                    });
                }
            }
        }
        if setup.train_request > self.trained_request {
            self.trained_request = setup.train_request;
            self.train_all(ctx, setup.train_request)?;
        }
        Ok(())
    }

    fn compute_time(&self) -> Option<Duration> {
        Some(self.busy)
    }
}
