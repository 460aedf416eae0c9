//! The trainer actor: records the teacher's trajectories and clones them into every policy model.
//!
//! **Recording.** At each step of an episode the setup marks for recording (teacher driving),
//! it pairs the step's observation `e(t)` with the teacher's η*(t) and the motor speeds u*(t) the
//! LLC made of it. Steps where the teacher held still (no plan yet) or the blob was not seen are
//! skipped. A trajectory is kept only if the study reports its episode as a success.
//!
//! **Training** runs when the study bumps `train_request`: every model is fitted
//! ([`bc::train`]), saved as safetensors under `out_dir` (if set) and published as a weights
//! blob to the policy. In deterministic mode its duration is modelled as
//! `Σ over models of samples × epochs × cost_per_sample_us`; the weights are deterministic too (seeded
//! initialisation and shuffling).
//!
//! **Saved models.** With `load_models` the trainer publishes the weights a run saved instead
//! of training them, so the evaluation can be rerun alone.
//!
//! **Datasets.** With `save_dataset` the kept trajectories are written to a file before training;
//! with `load_dataset` the trainer starts with a file's trajectories, and a study with
//! `collect.from_dataset` trains on them straight away (`topology/h2arm_mdl_from_dataset.yaml`).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use runtime_core::message::{Blob, Command, CommandMode, EpisodeEvent, EpisodePhase};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::bc::{self, Step, TrainConfig};
use super::gru::ModelSpec;
use super::kinematics::MOTORS;
use super::msgs::{BlobObservation, EpisodeSetup, Phase};
use super::policy::check_models;
use super::task::{STEP_S, error_of};

/// Parameters of [`Trainer`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainerParams {
    /// The models to train (the policy's list).
    pub models: Vec<ModelSpec>,
    /// Training settings.
    #[serde(default)]
    pub training: TrainConfig,
    /// Epochs for particular models instead of `training.epochs` (big models converge sooner
    /// and cost more per epoch).
    #[serde(default)]
    pub epochs: BTreeMap<String, usize>,
    /// Adam step sizes for particular models instead of `training.learning_rate`.
    #[serde(default)]
    pub learning_rates: BTreeMap<String, f64>,
    /// Where to save the weights (`<out_dir>/<model>.safetensors`); none: not saved.
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
    /// Simulated cost of one sample in one epoch, µs (deterministic mode).
    #[serde(default = "default_cost")]
    pub cost_per_sample_us: f64,
    /// Sign the offers with this Ed25519 key (`runtime keygen`), for policies that trust it.
    #[serde(default)]
    pub signing_key: Option<PathBuf>,
    /// Write the kept trajectories to this file (JSON) before training.
    #[serde(default)]
    pub save_dataset: Option<PathBuf>,
    /// Start with the trajectories of this file (written by `save_dataset`); with the study's
    /// `collect.from_dataset` it trains on them without collecting.
    #[serde(default)]
    pub load_dataset: Option<PathBuf>,
    /// Publish the weights a run saved here (`<dir>/<model>.safetensors`, as `out_dir` writes
    /// them) instead of training: re-evaluates saved models without their training time.
    #[serde(default)]
    pub load_models: Option<PathBuf>,
}

fn default_cost() -> f64 {
    200.0
}

impl Params for TrainerParams {
    fn validate(&self) -> Result<(), ParamError> {
        check_models(&self.models)?;
        let t = &self.training;
        if t.epochs == 0 || t.batch_size == 0 {
            return Err(ParamError::new(
                "training",
                "epochs and batch_size must be at least 1",
            ));
        }
        ParamError::positive("training.learning_rate", t.learning_rate)?;
        ParamError::non_negative("training.weight_decay", t.weight_decay)?;
        ParamError::non_negative("training.input_noise", t.input_noise)?;
        ParamError::non_negative("training.gradient_clip", t.gradient_clip)?;
        if !(0.0 < t.validation_fraction && t.validation_fraction < 0.5) {
            return Err(ParamError::new(
                "training.validation_fraction",
                "expected a fraction in (0, 0.5)",
            ));
        }
        for (name, e) in &self.epochs {
            if !self.models.iter().any(|m| &m.name == name) || *e == 0 {
                return Err(ParamError::new(
                    format!("epochs.{name}"),
                    "names no model, or is zero",
                ));
            }
        }
        for (name, lr) in &self.learning_rates {
            if !self.models.iter().any(|m| &m.name == name) {
                return Err(ParamError::new(
                    format!("learning_rates.{name}"),
                    "names no model",
                ));
            }
            ParamError::positive(&format!("learning_rates.{name}"), *lr)?;
        }
        ParamError::non_negative("cost_per_sample_us", self.cost_per_sample_us)
    }
}

/// The behavioural-cloning trainer; see the module docs.
pub struct Trainer {
    p: TrainerParams,
    observation: Input<BlobObservation>,
    teacher: Input<Command>,
    motors: Input<Command>,
    setup: Input<EpisodeSetup>,
    events: Input<EpisodeEvent>,
    weights: Output<Blob>,
    recording: BTreeMap<u64, Vec<Step>>,
    /// Successful trajectories kept for training.
    pub trajectories: Vec<Vec<Step>>,
    last_obs: Option<Time>,
    trained_request: u64,
    version: u64,
    busy: Duration,
    signer: runtime_core::swap::Signer,
}

impl Trainer {
    fn record(&mut self, setup: &EpisodeSetup) {
        let Some(obs) = self.observation.latest().copied() else {
            return;
        };
        if self.last_obs == Some(Time(obs.header.stamp_ns)) || obs.visible != 1 {
            return;
        }
        let (Some(teacher), Some(motors)) = (
            self.teacher.latest().copied(),
            self.motors.latest().copied(),
        ) else {
            return;
        };
        let step_ns = (STEP_S * 1e9) as u64;
        let this_step = |c: &Command| {
            c.header.stamp_ns >= obs.header.stamp_ns
                && c.header.stamp_ns < obs.header.stamp_ns + step_ns
        };
        if !this_step(&teacher)
            || !this_step(&motors)
            || motors.header.stamp_ns < teacher.header.stamp_ns
        {
            return;
        }
        let (eta, u) = (teacher.as_slice(), motors.as_slice());
        if teacher.mode != CommandMode::Cartesian as u32 || eta.len() != 3 || u.len() != MOTORS {
            return;
        }
        if eta.iter().all(|v| *v == 0.0)
            || !eta.iter().chain(u).chain(&obs.r).all(|v| v.is_finite())
        {
            return; // the teacher was holding still, or something is broken
        }
        self.last_obs = Some(Time(obs.header.stamp_ns));
        let mut step = Step {
            error: error_of(&obs.r),
            eta: [eta[0], eta[1], eta[2]],
            motors: [0.0; MOTORS],
        };
        step.motors.copy_from_slice(u);
        self.recording.entry(setup.episode).or_default().push(step);
    }

    fn train_all(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.version += 1;
        if let Some(path) = &self.p.save_dataset {
            match bc::save_trajectories(path, &self.trajectories) {
                Ok(()) => tracing::info!("saved the trajectories to {}", path.display()),
                Err(e) => tracing::warn!("could not save {}: {e}", path.display()),
            }
        }
        if let Some(dir) = self.p.load_models.clone() {
            return self.publish_saved(&dir);
        }
        let samples: usize = self.trajectories.iter().map(Vec::len).sum();
        tracing::info!(
            trajectories = self.trajectories.len(),
            samples,
            "training {} models",
            self.p.models.len()
        );
        let mut micros = 0.0;
        for spec in self.p.models.clone() {
            let epochs = self
                .p
                .epochs
                .get(&spec.name)
                .copied()
                .unwrap_or(self.p.training.epochs);
            let config = TrainConfig {
                epochs,
                learning_rate: self
                    .p
                    .learning_rates
                    .get(&spec.name)
                    .copied()
                    .unwrap_or(self.p.training.learning_rate),
                ..self.p.training.clone()
            };
            micros += samples as f64 * epochs as f64 * self.p.cost_per_sample_us;
            let name = spec.name.clone();
            let (net, report) = bc::train(&spec, &self.trajectories, &config, ctx.rng(), |epoch, loss, val| {
                if epoch == 1 || epoch % 10 == 0 || epoch == epochs {
                    tracing::info!(model = %name, "epoch {epoch}/{epochs}: loss {loss:.4}, validation {val:.4}");
                }
            })
            .map_err(|e| ActorError::Source(Box::new(e)))?;
            tracing::info!(model = %spec.name, "trained: loss {:.4} → {:.4}, best validation {:.4} at epoch {}", report.loss.0, report.loss.1, report.best.0, report.best.1);
            let bytes = spec
                .weights(&net, self.version)
                .map_err(|e| ActorError::Source(Box::new(e)))?
                .to_safetensors()
                .map_err(|e| ActorError::Source(Box::new(e)))
                .and_then(|b| self.signer.sign(b))?;
            if let Some(dir) = &self.p.out_dir {
                let path = dir.join(format!("{}.safetensors", spec.name));
                let written =
                    std::fs::create_dir_all(dir).and_then(|()| std::fs::write(&path, &bytes));
                match written {
                    Ok(()) => tracing::info!("saved {}", path.display()),
                    Err(e) => tracing::warn!("could not save {}: {e}", path.display()),
                }
            }
            self.weights.publish(Blob::new("safetensors", bytes))?;
        }
        self.busy = Duration::from_secs_f64(micros * 1e-6);
        Ok(())
    }

    /// Publishes each model's saved weights from `dir`; a file that is missing or unreadable
    /// fails the trainer with its path (the policy checks what it receives, as for trained ones).
    fn publish_saved(&mut self, dir: &std::path::Path) -> Result<(), ActorError> {
        for spec in &self.p.models {
            let path = dir.join(format!("{}.safetensors", spec.name));
            let bytes = std::fs::read(&path)
                .map_err(|e| ActorError::failed(format!("load_models: {}: {e}", path.display())))?;
            tracing::info!(model = %spec.name, "publishing the saved weights {}", path.display());
            self.weights.publish(Blob::new("safetensors", bytes))?;
        }
        Ok(())
    }
}

impl Actor for Trainer {
    type Params = TrainerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<BlobObservation>("observation", "camera measurements"),
        PortSpec::latest::<Command>("teacher", "the teacher's η*"),
        PortSpec::latest::<Command>("motors", "the LLC's reference motor speeds u*"),
        PortSpec::latest::<EpisodeSetup>("setup", "what to record, when to train"),
        PortSpec::queue::<EpisodeEvent>("episodes", 64, "episode outcomes from the study"),
        PortSpec::blob_output("weights", "trained weights, safetensors"),
    ];

    fn build(p: TrainerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let trajectories = match &p.load_dataset {
            Some(path) => bc::load_trajectories(path).map_err(|e| {
                BuildError::Invalid(format!("load_dataset {}: {e}", path.display()))
            })?,
            None => Vec::new(),
        };
        Ok(Self {
            observation: ports.input("observation")?,
            teacher: ports.input("teacher")?,
            motors: ports.input("motors")?,
            setup: ports.input("setup")?,
            events: ports.input("episodes")?,
            weights: ports.blob_output("weights")?,
            signer: runtime_core::swap::Signer::new(p.signing_key.as_deref())?,
            recording: BTreeMap::new(),
            trajectories,
            last_obs: None,
            trained_request: 0,
            version: 0,
            busy: Duration::ZERO,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.busy = Duration::ZERO;
        while let Some(ev) = self.events.recv() {
            let Some(steps) = self.recording.remove(&ev.episode) else {
                continue;
            };
            if ev.phase == EpisodePhase::Succeeded as u32 && !steps.is_empty() {
                self.trajectories.push(steps);
            }
        }
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        if setup.record == 1
            && setup.controller == 0
            && Phase::from_u64(setup.phase) == Some(Phase::Collect)
        {
            self.record(&setup);
        }
        if setup.train_request > self.trained_request {
            self.trained_request = setup.train_request;
            self.train_all(ctx)?;
        }
        Ok(())
    }

    fn compute_time(&self) -> Option<Duration> {
        Some(self.busy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h2arm::gru::OutputKind;
    use runtime_core::actor::RunControl;
    use runtime_core::transport::inproc::InProcess;
    use runtime_core::transport::{InputMode, TopicKey, Transport};
    use runtime_core::{Clock, Context};
    use std::sync::Arc;

    #[test]
    fn saved_models_are_published_instead_of_trained_and_a_missing_one_is_named() {
        let dir = std::env::temp_dir().join(format!("rt-load-models-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        std::fs::write(dir.join("cdl.safetensors"), b"saved cdl").expect("write");
        let spec = |name: &str| ModelSpec {
            name: name.into(),
            layers: 1,
            hidden: 4,
            regressor: 3,
            output: OutputKind::Cartesian,
        };
        let run = |models: Vec<ModelSpec>| {
            let (t, clock) = (InProcess::new(), Clock::sim());
            let key = |a: &str, p: &str| TopicKey::new("t", a, p);
            let inputs = [("setup", key("study", "setup"))];
            let mut ports = Ports::for_test(
                "t",
                "trainer",
                Trainer::PORTS,
                &inputs,
                t.clone(),
                clock.clone(),
            );
            let params = TrainerParams {
                models,
                training: TrainConfig::default(),
                epochs: BTreeMap::new(),
                learning_rates: BTreeMap::new(),
                out_dir: None,
                cost_per_sample_us: default_cost(),
                signing_key: None,
                save_dataset: None,
                load_dataset: None,
                load_models: Some(dir.clone()),
            };
            params.validate().expect("valid");
            let mut trainer = Trainer::build(params, &mut ports).expect("build");
            let mut setups = t
                .publisher::<EpisodeSetup>(&key("study", "setup"))
                .expect("pub");
            let mut weights = t
                .blob_subscriber(&key("trainer", "weights"), InputMode::Queue(4), None)
                .expect("sub");
            let setup = EpisodeSetup {
                phase: Phase::Train as u64,
                train_request: 1,
                ..Default::default()
            };
            setups.send(&setup).expect("setup");
            let mut ctx = Context::new("trainer", 1, clock, None, Arc::new(RunControl::default()));
            let ticked = trainer.tick(&mut ctx).map_err(|e| e.to_string());
            let got: Vec<Vec<u8>> = std::iter::from_fn(|| weights.try_recv())
                .map(|b| b.data.to_vec())
                .collect();
            (ticked, got)
        };
        let (ticked, got) = run(vec![spec("cdl")]);
        assert!(ticked.is_ok(), "{ticked:?}");
        assert_eq!(got, vec![b"saved cdl".to_vec()]);
        let (ticked, _) = run(vec![spec("cdl"), spec("mdl")]);
        let why = ticked.expect_err("a missing file fails");
        assert!(why.contains("mdl.safetensors"), "{why}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
