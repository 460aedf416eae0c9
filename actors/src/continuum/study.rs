//! The study: runs the paper's experiments as a sequence of episodes and prints its tables.
//!
//! 1. **Collect**: the operator demonstrates until the camera has delivered `demo_samples`
//!    observations (the trainer records them).
//! 2. **Train**: the study asks the trainer for a training run and waits until the controller
//!    reports weights for every model an experiment needs.
//! 3. **Run**: every set of `experiments` runs its trials (static sets: one episode per target).
//!    Each episode starts from rest (the study resets the system); its reference, lead-in and
//!    length come from its scenario ([`super::paths`]). At each camera observation the study
//!    scores the true tip against the reference of that moment.
//! 4. **Done**: the tables are printed ([`super::report`]) and the run asked to stop.

use nalgebra as na;
use runtime_core::message::{EpisodeEvent, EpisodePhase, Vector3};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::model::ModelKind;
use super::mppi::Dynamics;
use super::msgs::{EpisodeSetup, MODEL_KINDS, ModelStatus, Phase};
use super::paths::{STATIC_TARGETS, Scenario};
use super::report::{EpisodeRecord, SetResult, Table, tables};

/// One experiment set: a scenario, a model, a loop, some trials.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSet {
    /// Row label (`Circle`, `ANODE-C`, ...).
    pub label: String,
    /// Which table it is a row of.
    pub table: Table,
    /// Scenario name (`static`, `square`, `circle`, `triangle`, `eight`, `helix`,
    /// `obstacle_helix`, `seen_eight`, `unseen_eight`).
    pub scenario: String,
    /// The model.
    #[serde(default = "d::model")]
    pub model: ModelKind,
    /// Closed loop (MPPI) or open loop (J⁺).
    #[serde(default = "d::closed")]
    pub closed_loop: bool,
    /// MPPI rollouts.
    #[serde(default = "d::dynamics")]
    pub dynamics: Dynamics,
    /// Trials (static: targets, the first `trials` of the ten).
    #[serde(default = "d::trials")]
    pub trials: usize,
}

mod d {
    use super::{Dynamics, ModelKind};
    pub fn model() -> ModelKind {
        ModelKind::Anode
    }
    pub fn closed() -> bool {
        true
    }
    pub fn dynamics() -> Dynamics {
        Dynamics::Jacobian
    }
    pub fn trials() -> usize {
        1
    }
    pub fn timeout() -> f64 {
        36_000.0
    }
}

/// Parameters of [`Study`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyParams {
    /// Demonstration samples to collect (the paper: 9100).
    pub demo_samples: usize,
    /// The experiments, in order.
    pub experiments: Vec<ExperimentSet>,
    /// Longest (simulated) wait for trained weights, s.
    #[serde(default = "d::timeout")]
    pub training_timeout_s: f64,
}

impl Params for StudyParams {
    fn validate(&self) -> Result<(), ParamError> {
        if self.demo_samples < 30 {
            return Err(ParamError::new("demo_samples", "expected at least 30"));
        }
        for (i, set) in self.experiments.iter().enumerate() {
            let Some(scenario) = Scenario::from_name(&set.scenario) else {
                return Err(ParamError::new(
                    format!("experiments.{i}.scenario"),
                    format!("unknown scenario `{}`", set.scenario),
                ));
            };
            let most = if scenario == Scenario::Static {
                STATIC_TARGETS.len()
            } else {
                1000
            };
            if set.trials == 0 || set.trials > most {
                return Err(ParamError::new(
                    format!("experiments.{i}.trials"),
                    format!("expected 1..={most}"),
                ));
            }
        }
        ParamError::positive("training_timeout_s", self.training_timeout_s)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Collect { since: Time, seen: usize },
    Train { since: Time },
    Run { set: usize, trial: usize },
    Done,
}

struct Running {
    setup: EpisodeSetup,
    scenario: Scenario,
    start: Time,
    record: EpisodeRecord,
    decision_start: (f64, u64),
}

/// The study actor; see the module docs.
pub struct Study {
    p: StudyParams,
    observation: Input<Vector3>,
    truth: Input<Vector3>,
    status: Input<ModelStatus>,
    setup_out: Output<EpisodeSetup>,
    events: Output<EpisodeEvent>,
    stage: Stage,
    running: Option<Running>,
    next_episode: u64,
    /// Results per experiment set.
    pub sets: Vec<SetResult>,
    printed: bool,
}

fn metric_of(set: &ExperimentSet) -> &'static str {
    match (set.closed_loop, set.dynamics) {
        (false, _) => "open_loop",
        (true, Dynamics::Jacobian) => "mppi.jacobian",
        (true, Dynamics::Full) => "mppi.full",
    }
}

impl Study {
    fn publish_phase(&mut self, phase: Phase, train_request: u64) -> Result<(), ActorError> {
        let setup = EpisodeSetup {
            episode: self.next_episode,
            phase: phase as u64,
            train_request,
            ..Default::default()
        };
        self.next_episode += 1;
        self.setup_out.publish(setup)?;
        Ok(())
    }

    fn decision_sum(ctx: &Context, metric: &str) -> (f64, u64) {
        ctx.metrics()
            .get(metric)
            .map_or((0.0, 0), |m| (m.sum, m.count))
    }

    fn begin(&mut self, ctx: &mut Context, set: usize, trial: usize) -> Result<(), ActorError> {
        let Some(s) = self.p.experiments.get(set).cloned() else {
            self.stage = Stage::Done;
            self.running = None;
            return self.publish_phase(Phase::Done, 1);
        };
        if trial >= s.trials {
            return self.begin(ctx, set + 1, 0);
        }
        let scenario = Scenario::from_name(&s.scenario).unwrap_or(Scenario::Static);
        if trial == 0 {
            self.sets.push(SetResult {
                label: s.label.clone(),
                table: s.table,
                seen: scenario != Scenario::UnseenEight,
                episodes: Vec::new(),
                decision_ms: f64::NAN,
            });
        }
        let setup = EpisodeSetup {
            episode: self.next_episode,
            phase: Phase::Run as u64,
            scenario: scenario as u32,
            target: if scenario == Scenario::Static {
                trial as u32
            } else {
                0
            },
            model: MODEL_KINDS.iter().position(|k| *k == s.model).unwrap_or(0) as u32,
            closed_loop: u32::from(s.closed_loop),
            trial: trial as u32,
            dynamics: u32::from(s.dynamics == Dynamics::Full),
            train_request: 1,
            ..Default::default()
        };
        self.next_episode += 1;
        self.setup_out.publish(setup)?;
        ctx.request_reset();
        self.stage = Stage::Run { set, trial };
        self.running = Some(Running {
            setup,
            scenario,
            start: ctx.now(),
            record: EpisodeRecord {
                clearance_m: f64::INFINITY,
                ..Default::default()
            },
            decision_start: Self::decision_sum(ctx, metric_of(&s)),
        });
        self.events.publish(EpisodeEvent {
            episode: setup.episode,
            phase: EpisodePhase::Started as u32,
            variant: setup.scenario,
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
        let spec = self.p.experiments[set].clone();
        let (sum, count) = Self::decision_sum(ctx, metric_of(&spec));
        let decision_ms = if count > run.decision_start.1 {
            1e3 * (sum - run.decision_start.0) / (count - run.decision_start.1) as f64
        } else {
            f64::NAN
        };
        let rmse = run.record.rmse();
        let norm = na::Vector3::from(rmse).norm();
        self.events.publish(EpisodeEvent {
            episode: run.setup.episode,
            phase: EpisodePhase::Succeeded as u32,
            variant: run.setup.scenario,
            steps: run.record.errors.len() as u64,
            value: norm,
            ..Default::default()
        })?;
        tracing::info!(
            "episode {} [{} {}/{}] {}: RMSE {:.3} mm ({:.3}, {:.3}, {:.3}), decision {:.3} ms",
            run.setup.episode,
            spec.label,
            trial + 1,
            spec.trials,
            run.scenario.name(),
            norm * 1e3,
            rmse[0] * 1e3,
            rmse[1] * 1e3,
            rmse[2] * 1e3,
            decision_ms
        );
        if let Some(last) = self.sets.last_mut() {
            last.episodes.push(run.record);
            let n = last.episodes.len() as f64;
            last.decision_ms = if last.decision_ms.is_nan() {
                decision_ms
            } else {
                last.decision_ms + (decision_ms - last.decision_ms) / n
            };
        }
        self.begin(ctx, set, trial + 1)
    }

    fn score(&mut self, ctx: &mut Context, obs: &Vector3) -> Result<(), ActorError> {
        let Stage::Run { set, trial } = self.stage else {
            return Ok(());
        };
        let Some(mut run) = self.running.take() else {
            return Ok(());
        };
        if obs.header.stamp_ns <= run.start.as_nanos() {
            self.running = Some(run);
            return Ok(());
        }
        let t = ctx.now().since(run.start).as_secs_f64();
        let lead_in = run.scenario.lead_in_s();
        let truth = self.truth.latest().map(|v| v.xyz);
        if let (true, Some(truth)) = (t >= lead_in, truth) {
            let reference = run.scenario.reference(run.setup.target as usize, t);
            run.record.times.push(t - lead_in);
            run.record
                .errors
                .push(std::array::from_fn(|i| truth[i] - reference[i]));
            for o in run.scenario.obstacles() {
                let d = (na::Vector3::from(truth) - na::Vector3::from(*o)).norm();
                run.record.clearance_m = run.record.clearance_m.min(d);
                if d < 0.01 {
                    run.record.violations += 1;
                }
            }
        }
        if t >= lead_in + run.scenario.duration_s() {
            return self.finish(ctx, run, set, trial);
        }
        self.running = Some(run);
        Ok(())
    }

    /// The tables.
    pub fn tables(&self) -> String {
        tables(&self.sets)
    }

    fn models_needed(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self
            .p
            .experiments
            .iter()
            .filter_map(|s| MODEL_KINDS.iter().position(|k| *k == s.model))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}

impl Actor for Study {
    type Params = StudyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<Vector3>("observation", 8, "the camera's tip (paces the study)"),
        PortSpec::latest::<Vector3>("truth", "the true tip, m"),
        PortSpec::latest::<ModelStatus>("status", "the controller's weights"),
        PortSpec::output::<EpisodeSetup>("setup", "the conditions of each episode"),
        PortSpec::output::<EpisodeEvent>("episode", "episode outcomes (value: RMSE norm, m)"),
    ];

    fn build(p: StudyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            observation: ports.input("observation")?,
            truth: ports.input("truth")?,
            status: ports.input("status")?,
            setup_out: ports.output("setup")?,
            events: ports.output("episode")?,
            stage: Stage::Collect {
                since: Time(0),
                seen: 0,
            },
            running: None,
            next_episode: 0,
            sets: Vec::new(),
            printed: false,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let episodes: usize = self.p.experiments.iter().map(|s| s.trials).sum();
        tracing::info!(
            "continuum study: {} demonstration samples, train, then {episodes} episodes",
            self.p.demo_samples
        );
        self.stage = Stage::Collect {
            since: ctx.now(),
            seen: 0,
        };
        self.publish_phase(Phase::Collect, 0)
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        while let Some(obs) = self.observation.recv() {
            match self.stage {
                Stage::Collect { since, seen } => {
                    if obs.header.stamp_ns <= since.as_nanos() {
                        continue;
                    }
                    let seen = seen + 1;
                    if seen % 1000 == 0 {
                        tracing::info!("[collect] {seen}/{} samples", self.p.demo_samples);
                    }
                    self.stage = Stage::Collect { since, seen };
                    if seen >= self.p.demo_samples {
                        tracing::info!("demonstrations done; training");
                        self.stage = Stage::Train { since: ctx.now() };
                        self.publish_phase(Phase::Train, 1)?;
                    }
                }
                Stage::Train { since } => {
                    let needed = self.models_needed();
                    let ready = self
                        .status
                        .latest()
                        .is_some_and(|s| needed.iter().all(|&k| s.versions[k] >= 1));
                    if ready {
                        tracing::info!("models trained; running the experiments");
                        self.begin(ctx, 0, 0)?;
                    } else if ctx.now().since(since).as_secs_f64() > self.p.training_timeout_s {
                        tracing::error!(
                            "no trained weights after {} s; stopping",
                            self.p.training_timeout_s
                        );
                        self.begin(ctx, usize::MAX, 0)?;
                    }
                }
                Stage::Run { .. } => self.score(ctx, &obs)?,
                Stage::Done => {}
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
