//! The study (`soft_arm.study`): runs the paper's experiment as a sequence of episodes and
//! prints its tables.
//!
//! 1. **Babble**: one data set per payload (the paper: 10 000 samples at 0, 115 and 165 g),
//!    each from rest; the babbler drives the plant and the trainer records.
//! 2. **Train**: the study asks the trainer to train and collects its Table I rows and its
//!    training curve, until the trainer reports TRPO finished and the policy actor and the
//!    learned arm run the final policy and the environment model.
//! 3. **Run**: every experiment set's trials, each from rest with its payload (the study
//!    resets the system), on the learned arm or on the plant. At each motion-capture tick the
//!    study scores the arm's end-effector (the plant's true one, or the learned arm's) against
//!    the reference of that moment, over both laps after the lead-in.
//! 4. **Done**: Table I, Tables IV–VII and the training curve are printed ([`super::report`])
//!    and the run asked to stop.

use runtime_core::message::{EpisodeEvent, EpisodePhase};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::msgs::{
    BabbleSample, Environment, EpisodeSetup, FitResult, ModelStatus, Phase, Points, TrainingStatus,
};
use super::paths::Shape;
use super::plant::{CalibrationTable, MAX_PAYLOAD_KG, PlantParams, calibration};
use super::policy::PolicySpec;
use super::report::{
    EpisodeRecord, PAPER_POLICY_PARAMETERS, PaperTable, SetResult, table_one, tracking_tables,
};
use super::trainer::parameters;
use crate::nn::Activation;

/// The babbling phase.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BabbleParams {
    /// Samples per data set (the paper: 10 000).
    pub samples: usize,
    /// One data set per payload, g (the paper: 0, 115, 165).
    pub payloads_g: Vec<f64>,
}

/// One experiment set: a shape on an arm with a payload, some trials.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSet {
    /// The reference.
    pub shape: Shape,
    /// The learned arm ("in simulation") or the plant ("on the robot").
    pub environment: Environment,
    /// The payload at the tip, g.
    #[serde(default)]
    pub payload_g: f64,
    /// Trials (the paper: each shape twice).
    #[serde(default = "d::trials")]
    pub trials: usize,
}

mod d {
    pub fn trials() -> usize {
        2
    }
    pub fn timeout() -> f64 {
        1.0e6
    }
    pub fn yes() -> bool {
        true
    }
}

/// Parameters of [`Study`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyParams {
    /// The babbling.
    pub babble: BabbleParams,
    /// The experiments, in order.
    pub experiments: Vec<ExperimentSet>,
    /// Longest (simulated) wait for the trained policy, s.
    #[serde(default = "d::timeout")]
    pub training_timeout_s: f64,
    /// Print the plant's calibration figures beside the paper's (10 000 babbling steps).
    #[serde(default = "d::yes")]
    pub calibration: bool,
    /// The plant the calibration figures are of (the plant actor's parameters).
    #[serde(default)]
    pub plant: PlantParams,
}

impl Params for StudyParams {
    fn validate(&self) -> Result<(), ParamError> {
        if self.babble.samples < 50 {
            return Err(ParamError::new("babble.samples", "expected at least 50"));
        }
        if self.babble.payloads_g.is_empty() {
            return Err(ParamError::new(
                "babble.payloads_g",
                "expected at least one",
            ));
        }
        let payload_ok = |g: f64| (0.0..=MAX_PAYLOAD_KG * 1e3).contains(&g);
        for (i, g) in self.babble.payloads_g.iter().enumerate() {
            if !payload_ok(*g) {
                return Err(ParamError::new(
                    format!("babble.payloads_g.{i}"),
                    format!("expected 0..={} g", MAX_PAYLOAD_KG * 1e3),
                ));
            }
        }
        for (i, set) in self.experiments.iter().enumerate() {
            if !payload_ok(set.payload_g) {
                return Err(ParamError::new(
                    format!("experiments.{i}.payload_g"),
                    format!("expected 0..={} g", MAX_PAYLOAD_KG * 1e3),
                ));
            }
            if !(1..=100).contains(&set.trials) {
                return Err(ParamError::new(
                    format!("experiments.{i}.trials"),
                    "expected 1..=100",
                ));
            }
        }
        self.plant.validate("plant.")?;
        ParamError::positive("training_timeout_s", self.training_timeout_s)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Babble { dataset: usize, seen: usize },
    Train { since: Time },
    Run { set: usize, trial: usize },
    Done,
}

struct Running {
    setup: EpisodeSetup,
    shape: Shape,
    environment: Environment,
    start: Time,
    rest: Option<[f64; 3]>,
    record: EpisodeRecord,
}

/// A point of the training curve (the paper's Fig. 5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    /// Environment steps so far.
    pub steps: u64,
    /// Rolling mean tracking error of the training episodes, m.
    pub rolling_error_m: f64,
}

/// The study actor; see the module docs.
pub struct Study {
    p: StudyParams,
    observation: Input<Points>,
    truth: Input<Points>,
    learned: Input<Points>,
    samples: Input<BabbleSample>,
    fits: Input<FitResult>,
    training: Input<TrainingStatus>,
    policy_status: Input<ModelStatus>,
    arm_status: Input<ModelStatus>,
    setup_out: Output<EpisodeSetup>,
    events: Output<EpisodeEvent>,
    stage: Stage,
    running: Option<Running>,
    next_episode: u64,
    /// Table I's rows, as the trainer reported them.
    pub table: Vec<FitResult>,
    /// The training curve.
    pub curve: Vec<CurvePoint>,
    /// Results per experiment set.
    pub sets: Vec<SetResult>,
    last_training: Option<TrainingStatus>,
    printed: bool,
}

impl Study {
    fn publish(&mut self, setup: EpisodeSetup) -> Result<EpisodeSetup, ActorError> {
        let setup = EpisodeSetup {
            episode: self.next_episode,
            ..setup
        };
        self.next_episode += 1;
        self.setup_out.publish(setup)?;
        Ok(setup)
    }

    fn begin_babble(&mut self, ctx: &mut Context, dataset: usize) -> Result<(), ActorError> {
        let Some(&payload_g) = self.p.babble.payloads_g.get(dataset) else {
            tracing::info!("babbling done; training");
            self.stage = Stage::Train { since: ctx.now() };
            ctx.set_progress("training (the trainer's status shows its progress)");
            self.publish(EpisodeSetup {
                phase: Phase::Train as u64,
                train_request: 1,
                ..Default::default()
            })?;
            return Ok(());
        };
        tracing::info!(
            "[babble] data set {}/{}: {payload_g} g, {} samples",
            dataset + 1,
            self.p.babble.payloads_g.len(),
            self.p.babble.samples
        );
        self.publish(EpisodeSetup {
            phase: Phase::Babble as u64,
            payload_g,
            dataset: dataset as u32,
            ..Default::default()
        })?;
        ctx.request_reset();
        self.stage = Stage::Babble { dataset, seen: 0 };
        Ok(())
    }

    fn begin(&mut self, ctx: &mut Context, set: usize, trial: usize) -> Result<(), ActorError> {
        let Some(s) = self.p.experiments.get(set).cloned() else {
            self.stage = Stage::Done;
            self.running = None;
            self.publish(EpisodeSetup {
                phase: Phase::Done as u64,
                train_request: 1,
                ..Default::default()
            })?;
            return Ok(());
        };
        if trial >= s.trials {
            return self.begin(ctx, set + 1, 0);
        }
        if trial == 0 {
            let payloads = s.shape == Shape::PayloadCircle;
            self.sets.push(SetResult {
                label: s.shape.label().to_owned(),
                table: PaperTable::of(payloads, s.environment),
                payload_g: s.payload_g,
                seen: self
                    .p
                    .babble
                    .payloads_g
                    .iter()
                    .any(|g| (g - s.payload_g).abs() < 0.5),
                episodes: Vec::new(),
            });
        }
        let setup = self.publish(EpisodeSetup {
            phase: Phase::Run as u64,
            payload_g: s.payload_g,
            shape: s.shape as u32,
            environment: s.environment as u32,
            trial: trial as u32,
            train_request: 1,
            ..Default::default()
        })?;
        ctx.request_reset();
        let total: usize = self.p.experiments.iter().map(|e| e.trials).sum();
        let done: usize = self.sets.iter().map(|r| r.episodes.len()).sum();
        ctx.set_progress(&format!(
            "episode {}/{total}: {} on the {:?} arm, {} g, trial {}",
            done + 1,
            s.shape.label(),
            s.environment,
            s.payload_g,
            trial + 1
        ));
        self.stage = Stage::Run { set, trial };
        self.running = Some(Running {
            setup,
            shape: s.shape,
            environment: s.environment,
            start: ctx.now(),
            rest: None,
            record: EpisodeRecord::default(),
        });
        self.events.publish(EpisodeEvent {
            episode: setup.episode,
            phase: EpisodePhase::Started as u32,
            variant: setup.shape,
            ..Default::default()
        })?;
        Ok(())
    }

    fn finish(
        &mut self,
        ctx: &mut Context,
        run: Running,
        set: usize,
        trial: usize,
    ) -> Result<(), ActorError> {
        let mean = run.record.mean_error_m();
        let label = self.sets.last().map_or("", |s| s.label.as_str());
        tracing::info!(
            "episode {} [{} {:?}, {} g, trial {}]: mean error {:.1} mm over {} samples",
            run.setup.episode,
            label,
            run.environment,
            run.setup.payload_g,
            trial + 1,
            mean * 1e3,
            run.record.errors.len()
        );
        self.events.publish(EpisodeEvent {
            episode: run.setup.episode,
            phase: EpisodePhase::Succeeded as u32,
            variant: run.setup.shape,
            steps: run.record.errors.len() as u64,
            value: mean,
            ..Default::default()
        })?;
        if let Some(last) = self.sets.last_mut() {
            last.episodes.push(run.record);
        }
        self.begin(ctx, set, trial + 1)
    }

    fn score(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Stage::Run { set, trial } = self.stage else {
            return Ok(());
        };
        let Some(mut run) = self.running.take() else {
            return Ok(());
        };
        let source = match run.environment {
            Environment::Plant => &mut self.truth,
            Environment::Learned => &mut self.learned,
        };
        let start_ns = run.start.as_nanos();
        let points = source
            .latest()
            .filter(|p| p.header.stamp_ns > start_ns)
            .map(|p| p.ee);
        let t = ctx.now().since(run.start).as_secs_f64();
        if let Some(ee) = points {
            let rest = *run.rest.get_or_insert(ee);
            if run.shape.scored(t) {
                let r = run.shape.reference(&rest, t);
                run.record
                    .errors
                    .push(std::array::from_fn(|i| ee[i] - r[i]));
                run.record.path.push(ee);
            }
        }
        if t >= run.shape.episode_s() {
            return self.finish(ctx, run, set, trial);
        }
        self.running = Some(run);
        Ok(())
    }

    fn collect_training(&mut self) {
        while let Some(f) = self.fits.recv() {
            self.table.push(f);
        }
        while let Some(s) = self.training.recv() {
            if s.rolling_error_m.is_finite() {
                self.curve.push(CurvePoint {
                    steps: s.steps,
                    rolling_error_m: s.rolling_error_m,
                });
            }
            self.last_training = Some(s);
        }
    }

    fn trained(&mut self) -> Option<bool> {
        let s = self.last_training?;
        if s.finished == 0 {
            return None;
        }
        if s.published == 0 {
            return Some(false);
        }
        let policy = self.policy_status.latest().map_or(0, |m| m.policy);
        let forward = self.arm_status.latest().map_or(0, |m| m.forward);
        (policy == s.published && forward >= 1).then_some(true)
    }

    /// Everything the study prints at the end.
    pub fn tables(&self) -> String {
        let mut s = String::new();
        if self.p.calibration {
            match calibration(&self.p.plant) {
                Ok(figures) => {
                    s.push_str("Plant calibration (ours beside the paper's figures)\n");
                    s.push_str(&CalibrationTable(&figures).to_string());
                    s.push('\n');
                }
                Err(e) => s.push_str(&format!("plant calibration failed: {e}\n")),
            }
        }
        s.push_str(&table_one(&self.table));
        s.push('\n');
        s.push_str(&self.curve_summary());
        s.push('\n');
        s.push_str(&tracking_tables(&self.sets));
        s
    }

    fn curve_summary(&self) -> String {
        let spec = PolicySpec::new(&[64, 64], Activation::Tanh);
        let mut s = format!(
            "Policy 13-64-64-6 (tanh): {} parameters (+6 log σ); the paper reports {PAPER_POLICY_PARAMETERS}\n",
            parameters(&spec.mean)
        );
        let Some(last) = self.curve.last() else {
            s.push_str("Training curve: no training episode finished\n");
            return s;
        };
        s.push_str("Training curve (rolling tracking error of the training episodes; the paper's Fig. 5 plateaus near 8.5 mm):\n");
        let n = self.curve.len();
        for frac in [0.1, 0.25, 0.5, 0.75, 1.0] {
            let k = ((n as f64 * frac).ceil() as usize).clamp(1, n) - 1;
            let p = self.curve[k];
            s.push_str(&format!(
                "  {:>9} steps: {:6.1} mm\n",
                p.steps,
                p.rolling_error_m * 1e3
            ));
        }
        let _ = last;
        s
    }
}

impl Actor for Study {
    type Params = StudyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<Points>("observation", 8, "the motion capture (paces the study)"),
        PortSpec::latest::<Points>("truth", "the plant's true points, m"),
        PortSpec::latest::<Points>("learned", "the learned arm's points, m"),
        PortSpec::queue::<BabbleSample>("samples", 64, "the babbler's samples (counted)"),
        PortSpec::queue::<FitResult>("table", 64, "the trainer's Table I rows"),
        PortSpec::queue::<TrainingStatus>("training", 64, "the trainer's progress"),
        PortSpec::latest::<ModelStatus>("policy_status", "the policy actor's policy"),
        PortSpec::latest::<ModelStatus>("arm_status", "the learned arm's model"),
        PortSpec::output::<EpisodeSetup>("setup", "the conditions of each episode"),
        PortSpec::output::<EpisodeEvent>("episode", "episode outcomes (value: mean error, m)"),
    ];

    fn build(p: StudyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            observation: ports.input("observation")?,
            truth: ports.input("truth")?,
            learned: ports.input("learned")?,
            samples: ports.input("samples")?,
            fits: ports.input("table")?,
            training: ports.input("training")?,
            policy_status: ports.input("policy_status")?,
            arm_status: ports.input("arm_status")?,
            setup_out: ports.output("setup")?,
            events: ports.output("episode")?,
            stage: Stage::Done,
            running: None,
            next_episode: 0,
            table: Vec::new(),
            curve: Vec::new(),
            sets: Vec::new(),
            last_training: None,
            printed: false,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let episodes: usize = self.p.experiments.iter().map(|s| s.trials).sum();
        tracing::info!(
            "soft arm study: babble {} × {} samples, train, then {episodes} episodes",
            self.p.babble.payloads_g.len(),
            self.p.babble.samples
        );
        self.begin_babble(ctx, 0)
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.collect_training();
        if let Stage::Babble { dataset, seen } = self.stage {
            let mut seen = seen;
            while self.samples.recv().is_some() {
                seen += 1;
                if seen.is_multiple_of(1000) {
                    tracing::info!("[babble] {seen}/{} samples", self.p.babble.samples);
                }
            }
            self.stage = Stage::Babble { dataset, seen };
            ctx.set_progress(&format!(
                "babbling data set {}/{}: {seen}/{} samples",
                dataset + 1,
                self.p.babble.payloads_g.len(),
                self.p.babble.samples
            ));
            if seen >= self.p.babble.samples {
                self.begin_babble(ctx, dataset + 1)?;
            }
        } else {
            while self.samples.recv().is_some() {}
        }
        while self.observation.recv().is_some() {
            match self.stage {
                Stage::Train { since } => match self.trained() {
                    Some(true) => {
                        tracing::info!("policy trained; running the experiments");
                        self.begin(ctx, 0, 0)?;
                    }
                    Some(false) => {
                        tracing::error!("training finished without a policy; stopping");
                        self.begin(ctx, usize::MAX, 0)?;
                    }
                    None if ctx.now().since(since).as_secs_f64() > self.p.training_timeout_s => {
                        tracing::error!(
                            "no trained policy after {} s; stopping",
                            self.p.training_timeout_s
                        );
                        self.begin(ctx, usize::MAX, 0)?;
                    }
                    None => {}
                },
                Stage::Run { .. } => self.score(ctx)?,
                Stage::Babble { .. } | Stage::Done => {}
            }
        }
        if self.stage == Stage::Done && !self.printed {
            self.printed = true;
            println!("{}", self.tables());
            ctx.request_stop();
        }
        Ok(())
    }
}
