//! The trainer actor (`soft_arm.trainer`, async): records the babbling, fits Table I's
//! forward models, then trains the policy with TRPO inside the learned arm. It needs no plant
//! and can run on another host (`topology/soft_arm_remote.yaml`).
//!
//! **Recording.** Every [`BabbleSample`] the babbler sends goes into its data set's recording
//! (a queue, so none is lost on the way).
//!
//! **Fitting** starts when the study bumps `train_request`: the `table` models in order, then
//! the `environment` model if the table does not hold it, one epoch per tick ([`Fitter`]), so a
//! long fit reports progress and stops on Ctrl-C between epochs. Each result goes out as a
//! [`FitResult`] (Table I's row); the environment model's weights go to the learned arm.
//!
//! **TRPO** then runs one update per tick in [`LearnedArm`] over the environment model; every
//! update publishes a [`TrainingStatus`] (the rolling tracking error of the paper's Fig. 5),
//! and every `publish_every` updates, and at the end, the policy file ([`policy_file`]) goes to
//! the realtime policy actor, which swaps it in at a tick boundary.
//!
//! In deterministic mode a tick's duration is modelled from its work (`fit_step_us` per
//! optimiser step, `trpo_step_us` per environment step); the results themselves are
//! deterministic too (every draw comes from the actor's seeded generator).

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::time::Duration;

use runtime_core::message::Blob;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::dataset::Recording;
use super::env::{ACT_DIM, LearnedArm, OBS_DIM, PayloadSpace};
use super::model::fit::{FitConfig, FitReport, Fitter};
use super::model::{ForwardModel, ModelKind, ModelSpec, Scaling, Weights};
use super::msgs::{BabbleSample, EpisodeSetup, FitResult, TrainingStatus};
use super::policy::policy_file;
use crate::nn::Architecture;
use crate::rl::{PAPER_TOTAL_TIMESTEPS, RolloutCollector, Trpo, TrpoConfig, UpdateStats};

/// Most babbling samples kept, over all data sets (bounded memory; the paper's study is 30 000).
pub const MAX_SAMPLES: usize = 1_000_000;

/// Parameters of [`Trainer`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainerParams {
    /// Table I's models, fitted in this order.
    pub table: Vec<ModelSpec>,
    /// The model the policy trains in (the paper: the LSTM with T = 3); fitted too where the
    /// table does not list it.
    #[serde(default = "d::environment")]
    pub environment: ModelSpec,
    /// Fitting settings.
    #[serde(default)]
    pub fit: FitConfig,
    /// TRPO's settings (Table II, SB2's defaults elsewhere).
    #[serde(default)]
    pub trpo: TrpoConfig,
    /// Environment copies stepped side by side; they share each batch (SB2's TRPO: 1).
    #[serde(default = "d::envs")]
    pub envs: usize,
    /// Transitions TRPO learns from (the paper: 3 M).
    #[serde(default = "d::total")]
    pub total_timesteps: usize,
    /// Publish the policy every this many updates (and at the end).
    #[serde(default = "d::publish_every")]
    pub publish_every: usize,
    /// Training episodes in the rolling error.
    #[serde(default = "d::rolling")]
    pub rolling_episodes: usize,
    /// Where to save the weights and policies; none: not saved.
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
    /// Simulated cost of one optimiser step of a fit, µs (deterministic mode).
    #[serde(default = "d::fit_step_us")]
    pub fit_step_us: f64,
    /// Simulated cost of one TRPO environment step, update included, µs (deterministic mode).
    #[serde(default = "d::trpo_step_us")]
    pub trpo_step_us: f64,
    /// Sign the offers with this Ed25519 key (`runtime keygen`), for actors that trust it.
    #[serde(default)]
    pub signing_key: Option<PathBuf>,
}

mod d {
    use super::{ModelKind, ModelSpec};
    pub fn environment() -> ModelSpec {
        ModelSpec::paper(ModelKind::Lstm, 3)
    }
    pub fn envs() -> usize {
        1
    }
    pub fn total() -> usize {
        super::PAPER_TOTAL_TIMESTEPS
    }
    pub fn publish_every() -> usize {
        10
    }
    pub fn rolling() -> usize {
        20
    }
    pub fn fit_step_us() -> f64 {
        3000.0
    }
    pub fn trpo_step_us() -> f64 {
        300.0
    }
}

impl Params for TrainerParams {
    fn validate(&self) -> Result<(), ParamError> {
        for (i, m) in self.table.iter().enumerate() {
            m.check()
                .map_err(|e| ParamError::new(format!("table.{i}"), e.to_string()))?;
            if self.table[..i].contains(m) {
                return Err(ParamError::new(format!("table.{i}"), "listed twice"));
            }
        }
        self.environment
            .check()
            .map_err(|e| ParamError::new("environment", e.to_string()))?;
        self.fit.check("fit")?;
        self.trpo.check("trpo")?;
        if self.envs == 0 || !self.trpo.timesteps_per_batch.is_multiple_of(self.envs) {
            return Err(ParamError::new(
                "envs",
                "expected at least 1, dividing trpo.timesteps_per_batch",
            ));
        }
        if self.total_timesteps < self.trpo.timesteps_per_batch {
            return Err(ParamError::new(
                "total_timesteps",
                "expected at least one batch (trpo.timesteps_per_batch)",
            ));
        }
        for (name, v) in [
            ("publish_every", self.publish_every),
            ("rolling_episodes", self.rolling_episodes),
        ] {
            if v == 0 {
                return Err(ParamError::new(name, "expected at least 1"));
            }
        }
        ParamError::non_negative("fit_step_us", self.fit_step_us)?;
        ParamError::non_negative("trpo_step_us", self.trpo_step_us)
    }
}

/// TRPO in progress.
struct Learning {
    trpo: Trpo,
    arm: LearnedArm,
    collector: RolloutCollector,
    scaling: Scaling,
    rolling: VecDeque<f64>,
    published: u64,
    last: Option<UpdateStats>,
}

/// Why TRPO could not start.
#[derive(Debug, thiserror::Error)]
enum CannotLearn {
    #[error("the environment model was not fitted")]
    NotFitted,
    #[error("the environment model: {0}")]
    Model(#[from] crate::nn::WeightsError),
    #[error("the learned arm: {0}")]
    Arm(#[from] super::env::EnvError),
    #[error(transparent)]
    Rl(#[from] crate::rl::RlError),
}

enum Stage {
    Record,
    Fit {
        queue: VecDeque<ModelSpec>,
        current: Option<Box<Fitter>>,
        environment: Option<Weights>,
    },
    Learn(Box<Learning>),
    Done,
}

/// The trainer; see the module docs.
pub struct Trainer {
    p: TrainerParams,
    samples: Input<BabbleSample>,
    setup: Input<EpisodeSetup>,
    table: Output<FitResult>,
    forward: Output<Blob>,
    policy: Output<Blob>,
    status: Output<TrainingStatus>,
    signer: runtime_core::swap::Signer,
    /// The babbling recordings by data set.
    pub recordings: BTreeMap<u64, Recording>,
    dropped: u64,
    trained_request: u64,
    stage: Stage,
    busy: Duration,
}

/// Trainable parameters of a spec's file (its tensors but the normalisation).
pub fn parameters(spec: &impl Architecture) -> usize {
    spec.tensor_shapes()
        .iter()
        .filter(|(name, _)| !name.starts_with("norm."))
        .map(|(_, shape)| shape.iter().product::<usize>())
        .sum()
}

fn spread(s: &super::stats::Spread) -> [f64; 3] {
    [s.p25, s.p50, s.p75]
}

impl Trainer {
    fn record(&mut self) {
        while let Some(s) = self.samples.recv() {
            let total: usize = self.recordings.values().map(|r| r.samples.len()).sum();
            let smp = s.sample();
            if total >= MAX_SAMPLES || !smp.is_finite() || !s.payload_g.is_finite() {
                self.dropped += 1;
                if self.dropped.is_power_of_two() {
                    tracing::warn!("trainer: dropped {} babbling samples", self.dropped);
                }
                continue;
            }
            self.recordings
                .entry(s.dataset)
                .or_insert_with(|| Recording {
                    payload_g: s.payload_g,
                    samples: Vec::new(),
                })
                .samples
                .push(smp);
        }
    }

    fn save(&self, name: &str, bytes: &[u8]) {
        let Some(dir) = &self.p.out_dir else { return };
        let path = dir.join(name);
        match std::fs::create_dir_all(dir).and_then(|()| std::fs::write(&path, bytes)) {
            Ok(()) => tracing::info!("saved {}", path.display()),
            Err(e) => tracing::warn!("could not save {}: {e}", path.display()),
        }
    }

    fn sealed<S: Architecture>(&self, w: &crate::nn::Weights<S>) -> Result<Vec<u8>, ActorError> {
        w.to_safetensors()
            .map_err(|e| ActorError::Source(Box::new(e)))
            .and_then(|b| self.signer.sign(b))
    }

    fn begin_fits(&mut self, request: u64) {
        let recs: Vec<String> = self
            .recordings
            .values()
            .map(|r| format!("{} g: {}", r.payload_g, r.samples.len()))
            .collect();
        tracing::info!("training on babbling [{}]", recs.join(", "));
        let mut queue: VecDeque<ModelSpec> = self.p.table.iter().cloned().collect();
        if !self.p.table.contains(&self.p.environment) {
            queue.push_back(self.p.environment.clone());
        }
        self.trained_request = request;
        self.stage = Stage::Fit {
            queue,
            current: None,
            environment: None,
        };
    }

    fn fit_tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Stage::Fit {
            queue,
            current,
            environment,
        } = &mut self.stage
        else {
            return Ok(());
        };
        let Some(fitter) = current else {
            let Some(spec) = queue.pop_front() else {
                let weights = environment.take();
                return self.begin_learning(ctx, weights);
            };
            let recs: Vec<Recording> = self.recordings.values().cloned().collect();
            match Fitter::new(&spec, &recs, &self.p.fit, ctx.rng(), self.trained_request) {
                Ok(f) => *current = Some(Box::new(f)),
                Err(e) => tracing::error!("{}: cannot fit: {e}", spec.architecture()),
            }
            return Ok(());
        };
        let before = fitter.steps();
        let name = fitter.spec().architecture();
        let queued = queue.len();
        let epoch = fitter.epoch(ctx.rng());
        if let Ok(Some(log)) = &epoch {
            ctx.set_progress(&format!(
                "fit {name}: epoch {}/{}, validation {:.2e}; {queued} more models queued",
                log.epoch, self.p.fit.max_epochs, log.validation_mse
            ));
        }
        match epoch {
            Ok(Some(log)) if log.epoch == 1 || log.epoch.is_multiple_of(10) => {
                tracing::info!(
                    "[fit {name}] epoch {}/{}: train {:.2e}, validation {:.2e}, lr {:.1e}",
                    log.epoch,
                    self.p.fit.max_epochs,
                    log.train_mse,
                    log.validation_mse,
                    log.learning_rate
                );
            }
            Ok(_) => {}
            Err(e) => {
                tracing::error!("[fit {name}] {e}; skipped");
                *current = None;
                return Ok(());
            }
        }
        self.busy +=
            Duration::from_secs_f64((fitter.steps() - before) as f64 * self.p.fit_step_us * 1e-6);
        if !fitter.is_done() {
            return Ok(());
        }
        let Some(fitter) = current.take() else {
            return Ok(());
        };
        let (weights, report) = match fitter.finish() {
            Ok(r) => r,
            Err(e) => {
                tracing::error!("[fit {name}] scoring failed: {e}");
                return Ok(());
            }
        };
        let is_environment = report.spec == self.p.environment;
        if is_environment {
            *environment = Some(weights.clone());
        }
        self.finished_fit(&weights, &report, is_environment)
    }

    fn finished_fit(
        &mut self,
        weights: &Weights,
        report: &FitReport,
        is_environment: bool,
    ) -> Result<(), ActorError> {
        let spec = &report.spec;
        tracing::info!(
            "[fit {}] {} epochs (best {}) in {:.1} s: end-effector error IQR {:.2}–{:.2} mm (median {:.2}), persistence {:.2}–{:.2} mm",
            spec.architecture(),
            report.epochs,
            report.best.0,
            report.seconds,
            report.ee_mm.p25,
            report.ee_mm.p75,
            report.ee_mm.p50,
            report.persistence_mm.p25,
            report.persistence_mm.p75,
        );
        self.table.publish(FitResult {
            kind: ModelKind::ALL
                .iter()
                .position(|k| *k == spec.kind)
                .unwrap_or(0) as u32,
            history: spec.history as u32,
            ee_mm: spread(&report.ee_mm),
            mid_mm: spread(&report.mid_mm),
            persistence_mm: spread(&report.persistence_mm),
            mid_mean_mm: [report.mid_mean_mm.0, report.mid_mean_mm.1],
            epochs: [report.epochs as u64, report.best.0 as u64],
            windows: report.windows.map(|w| w as u64),
            parameters: parameters(spec) as u64,
            ..Default::default()
        })?;
        let bytes = self.sealed(weights)?;
        self.save(
            &format!("forward-{}.safetensors", spec.architecture()),
            &bytes,
        );
        if is_environment {
            self.forward.publish(Blob::new("safetensors", bytes))?;
        }
        Ok(())
    }

    fn begin_learning(
        &mut self,
        ctx: &mut Context,
        weights: Option<Weights>,
    ) -> Result<(), ActorError> {
        let built = (|| -> Result<Learning, CannotLearn> {
            let w = weights.ok_or(CannotLearn::NotFitted)?;
            let scaling = w.scaling()?;
            let model = ForwardModel::new(&w)?;
            let spaces: Vec<PayloadSpace> =
                self.recordings.values().map(PayloadSpace::of).collect();
            let arm = LearnedArm::new(model, scaling.clone(), spaces, self.p.envs)?;
            let trpo = Trpo::new(self.p.trpo.clone(), OBS_DIM, ACT_DIM, ctx.rng())?;
            let steps = trpo.steps_per_env(&arm)?;
            let collector = RolloutCollector::new(&arm, steps);
            Ok(Learning {
                trpo,
                arm,
                collector,
                scaling,
                rolling: VecDeque::new(),
                published: 0,
                last: None,
            })
        })();
        match built {
            Ok(l) => {
                tracing::info!(
                    "TRPO in the learned {}: {} timesteps, {} per update; policy {} ({} parameters)",
                    self.p.environment.architecture(),
                    self.p.total_timesteps,
                    self.p.trpo.timesteps_per_batch,
                    l.trpo.policy().spec().architecture(),
                    parameters(l.trpo.policy().spec())
                );
                self.stage = Stage::Learn(Box::new(l));
                Ok(())
            }
            Err(e) => {
                tracing::error!("cannot train the policy: {e}");
                self.stage = Stage::Done;
                self.status.publish(TrainingStatus {
                    finished: 1,
                    ..Default::default()
                })?;
                Ok(())
            }
        }
    }

    fn learn_tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Stage::Learn(l) = &mut self.stage else {
            return Ok(());
        };
        let failed = |e: crate::rl::RlError| ActorError::failed(format!("TRPO: {e}"));
        let mut sampler = l.trpo.policy().sampler().map_err(failed)?;
        l.collector
            .collect(&mut sampler, &mut l.arm, ctx.rng())
            .map_err(failed)?;
        let stats = l
            .trpo
            .update(l.collector.rollout(), ctx.rng())
            .map_err(failed)?;
        for end in l.arm.take_finished() {
            l.rolling.push_back(end.mean_error_m);
            if l.rolling.len() > self.p.rolling_episodes {
                l.rolling.pop_front();
            }
        }
        self.busy += Duration::from_secs_f64(
            self.p.trpo.timesteps_per_batch as f64 * self.p.trpo_step_us * 1e-6,
        );
        let finished = l.trpo.timesteps() >= self.p.total_timesteps;
        let rolling_error_m = if l.rolling.is_empty() {
            f64::NAN
        } else {
            l.rolling.iter().sum::<f64>() / l.rolling.len() as f64
        };
        let update = stats.update;
        if finished || update.is_multiple_of(self.p.publish_every) {
            let file = policy_file(
                &l.trpo.policy().to_weights().map_err(failed)?,
                &l.scaling,
                update as u64,
            );
            l.published = update as u64;
            let bytes = self.sealed(&file)?;
            if finished {
                self.save("policy.safetensors", &bytes);
            }
            self.policy.publish(Blob::new("safetensors", bytes))?;
        }
        let Stage::Learn(l) = &mut self.stage else {
            return Ok(());
        };
        let updates = self
            .p
            .total_timesteps
            .div_ceil(self.p.trpo.timesteps_per_batch);
        ctx.set_progress(&format!(
            "TRPO update {update}/{updates}: {} steps, rolling error {:.1} mm, policy v{}",
            stats.timesteps,
            rolling_error_m * 1e3,
            l.published
        ));
        if update == 1 || update.is_multiple_of(10) || finished {
            tracing::info!(
                "[trpo] update {update}/{updates}: {} steps, rolling error {:.1} mm, KL {:.2e}, entropy {:.2}",
                stats.timesteps,
                rolling_error_m * 1e3,
                stats.mean_kl,
                stats.entropy
            );
        }
        self.status.publish(TrainingStatus {
            updates: update as u64,
            steps: stats.timesteps as u64,
            rolling_error_m,
            kl: stats.mean_kl,
            published: l.published,
            finished: u64::from(finished),
            ..Default::default()
        })?;
        l.last = Some(stats);
        if finished {
            self.stage = Stage::Done;
        }
        Ok(())
    }
}

impl Actor for Trainer {
    type Params = TrainerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<BabbleSample>("samples", 256, "babbling samples"),
        PortSpec::latest::<EpisodeSetup>("setup", "when to train"),
        PortSpec::output::<FitResult>("table", "each fitted forward model, scored"),
        PortSpec::blob_output("forward", "the environment model's weights, safetensors"),
        PortSpec::blob_output("policy", "policy files, safetensors"),
        PortSpec::output::<TrainingStatus>("status", "after every policy update"),
    ];

    fn build(p: TrainerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            samples: ports.input("samples")?,
            setup: ports.input("setup")?,
            table: ports.output("table")?,
            forward: ports.blob_output("forward")?,
            policy: ports.blob_output("policy")?,
            status: ports.output("status")?,
            signer: runtime_core::swap::Signer::new(p.signing_key.as_deref())?,
            recordings: BTreeMap::new(),
            dropped: 0,
            trained_request: 0,
            stage: Stage::Record,
            busy: Duration::ZERO,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.busy = Duration::ZERO;
        self.record();
        let request = self.setup.latest().map_or(0, |s| s.train_request);
        if request > self.trained_request && matches!(self.stage, Stage::Record) {
            self.begin_fits(request);
        }
        match self.stage {
            Stage::Fit { .. } => self.fit_tick(ctx),
            Stage::Learn(_) => self.learn_tick(ctx),
            Stage::Record | Stage::Done => Ok(()),
        }
    }

    fn compute_time(&self) -> Option<Duration> {
        Some(self.busy)
    }
}
