//! The study: runs the paper's experiment as a sequence of episodes and prints its table.
//!
//! 1. **Collect**: the BSP teacher drives from Ref1/Ref2 until it has `noise_free` successful
//!    trajectories without injected noise and `noisy` ones with noise (scales taken in turn
//!    from `noise_scales`), or `max_attempts` episodes ran. The trainer records them.
//! 2. **Train**: the study asks the trainer for a training run and waits until the policy
//!    reports weights for every model (skipped when there are no models or no trajectories).
//! 3. **Evaluate**: each set of `evaluate` (a controller — `bsp` or a model name — and a noise
//!    scale) runs its episodes with start corners cycling Ref1..Ref4.
//! 4. **Done**: the table is printed and the run asked to stop.
//!
//! An episode starts at the first observation after the reset and succeeds at the first
//! observation whose error norm is below `goal_error`; it times out after `step_limit` steps.
//! Each episode's time is its steps × [`STEP_S`] of simulated motion plus the decision time
//! the controller measured (run metrics `decision.*`), which is what makes BSP's cost show.

use nalgebra::Vector3;
use runtime_core::message::{EpisodeEvent, EpisodePhase};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::gru::ModelSpec;
use super::msgs::{BlobObservation, EpisodeSetup, ModelStatus, Phase};
use super::policy::check_models;
use super::report::{EpisodeResult, SetResult, paper_row, table};
use super::task::{STEP_S, error_of};

/// The collection phase.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CollectPlan {
    /// Successful teacher trajectories wanted without injected noise.
    #[serde(default)]
    pub noise_free: usize,
    /// Successful teacher trajectories wanted with injected noise.
    #[serde(default)]
    pub noisy: usize,
    /// Noise scales used in turn for the noisy ones.
    #[serde(default)]
    pub noise_scales: Vec<f64>,
    /// Start corners used in turn.
    #[serde(default = "default_corners")]
    pub corners: Vec<u64>,
    /// Give up collecting after this many episodes.
    #[serde(default)]
    pub max_attempts: usize,
    /// Collect nothing and train straight away on the trajectories the trainer loaded
    /// (its `load_dataset`): reruns training and evaluation without the teacher.
    #[serde(default)]
    pub from_dataset: bool,
}

fn default_corners() -> Vec<u64> {
    vec![1, 2]
}

/// One evaluation set.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EvalSet {
    /// Row label in the table (`CDL`, `MDL`, `MDL l=2`, `BSP`, ...).
    pub label: String,
    /// `bsp` or a model name.
    pub controller: String,
    /// Noise scale w.
    pub noise: f64,
    /// Episodes, spread over the four corners.
    pub episodes: usize,
}

/// Parameters of [`Study`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyParams {
    /// The policy's models, in its order.
    pub models: Vec<ModelSpec>,
    /// Teacher data collection.
    pub collect: CollectPlan,
    /// Test sets, in order.
    pub evaluate: Vec<EvalSet>,
    /// Steps before an episode times out.
    #[serde(default = "d::step_limit")]
    pub step_limit: u64,
    /// Error norm that counts as reached, m.
    #[serde(default = "d::goal")]
    pub goal_error: f64,
    /// Longest (simulated) wait for trained weights, s.
    #[serde(default = "d::training_timeout")]
    pub training_timeout_s: f64,
}

mod d {
    pub fn step_limit() -> u64 {
        100
    }
    pub fn goal() -> f64 {
        0.03
    }
    pub fn training_timeout() -> f64 {
        36_000.0
    }
}

impl Params for StudyParams {
    fn validate(&self) -> Result<(), ParamError> {
        if !self.models.is_empty() {
            check_models(&self.models)?;
        }
        let c = &self.collect;
        if c.corners.is_empty() || c.corners.iter().any(|k| !(1..=4).contains(k)) {
            return Err(ParamError::new(
                "collect.corners",
                "expected corners in 1..=4",
            ));
        }
        if c.noisy > 0 && c.noise_scales.is_empty() {
            return Err(ParamError::new(
                "collect.noise_scales",
                "noisy trajectories need at least one noise scale",
            ));
        }
        for (i, w) in c.noise_scales.iter().enumerate() {
            ParamError::non_negative(&format!("collect.noise_scales.{i}"), *w)?;
        }
        if c.max_attempts < c.noise_free + c.noisy {
            return Err(ParamError::new(
                "collect.max_attempts",
                "must allow at least noise_free + noisy episodes",
            ));
        }
        for (i, set) in self.evaluate.iter().enumerate() {
            if set.controller != "bsp" && !self.models.iter().any(|m| m.name == set.controller) {
                return Err(ParamError::new(
                    format!("evaluate.{i}.controller"),
                    format!("`{}` is neither `bsp` nor a model", set.controller),
                ));
            }
            ParamError::non_negative(&format!("evaluate.{i}.noise"), set.noise)?;
            if set.episodes == 0 {
                return Err(ParamError::new(
                    format!("evaluate.{i}.episodes"),
                    "expected at least 1",
                ));
            }
        }
        if self.step_limit == 0 {
            return Err(ParamError::new("step_limit", "expected at least 1"));
        }
        ParamError::positive("goal_error", self.goal_error)?;
        ParamError::positive("training_timeout_s", self.training_timeout_s)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Collect,
    Train { since: Time },
    Evaluate { set: usize, done: usize },
    Done,
}

#[derive(Clone, Copy, Debug)]
struct Running {
    setup: EpisodeSetup,
    reset_at: Time,
    started: bool,
    steps: u64,
    compute_start: f64,
}

/// The study actor; see the module docs.
pub struct Study {
    p: StudyParams,
    observation: Input<BlobObservation>,
    status: Input<ModelStatus>,
    setup_out: Output<EpisodeSetup>,
    events: Output<EpisodeEvent>,
    stage: Stage,
    running: Option<Running>,
    next_episode: u64,
    collected: (usize, usize),
    attempts: usize,
    train_request: u64,
    /// Results: the teacher's training trajectories (no noise, noise), then the test sets.
    pub sets: Vec<SetResult>,
    printed: bool,
}

impl Study {
    fn controller_index(&self, name: &str) -> u64 {
        self.p
            .models
            .iter()
            .position(|m| m.name == name)
            .map_or(0, |i| i as u64 + 1)
    }

    fn metric_key(&self, controller: u64) -> String {
        match controller {
            0 => "decision.teacher".to_owned(),
            k => format!("decision.{}", self.p.models[k as usize - 1].name),
        }
    }

    fn begin(
        &mut self,
        ctx: &mut Context,
        phase: Phase,
        corner: u64,
        controller: u64,
        noise: f64,
    ) -> Result<(), ActorError> {
        let setup = EpisodeSetup {
            episode: self.next_episode,
            phase: phase as u64,
            corner,
            controller,
            noise_scale: noise,
            record: u64::from(phase == Phase::Collect),
            train_request: self.train_request,
            ..Default::default()
        };
        self.next_episode += 1;
        self.setup_out.publish(setup)?;
        ctx.request_reset();
        self.running = Some(Running {
            setup,
            reset_at: ctx.now(),
            started: false,
            steps: 0,
            compute_start: 0.0,
        });
        Ok(())
    }

    fn next_collect(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let c = self.p.collect.clone();
        let (free, noisy) = self.collected;
        if c.from_dataset
            || (free >= c.noise_free && noisy >= c.noisy)
            || self.attempts >= c.max_attempts
        {
            tracing::info!(
                "collection done: {free} noise-free and {noisy} noisy trajectories in {} episodes",
                self.attempts
            );
            if self.p.models.is_empty() || (free + noisy == 0 && !c.from_dataset) {
                tracing::info!("nothing to train; evaluating");
                return self.next_evaluate(ctx, 0, 0);
            }
            self.train_request += 1;
            self.stage = Stage::Train { since: ctx.now() };
            self.running = None;
            let setup = EpisodeSetup {
                episode: self.next_episode,
                phase: Phase::Train as u64,
                train_request: self.train_request,
                ..Default::default()
            };
            self.next_episode += 1;
            self.setup_out.publish(setup)?;
            return Ok(());
        }
        let corner = c.corners[self.attempts % c.corners.len()];
        let noise = if free < c.noise_free {
            0.0
        } else {
            c.noise_scales[noisy % c.noise_scales.len()]
        };
        self.attempts += 1;
        self.begin(ctx, Phase::Collect, corner, 0, noise)
    }

    fn next_evaluate(
        &mut self,
        ctx: &mut Context,
        set: usize,
        done: usize,
    ) -> Result<(), ActorError> {
        let Some(s) = self.p.evaluate.get(set).cloned() else {
            self.stage = Stage::Done;
            self.running = None;
            let setup = EpisodeSetup {
                episode: self.next_episode,
                phase: Phase::Done as u64,
                train_request: self.train_request,
                ..Default::default()
            };
            self.next_episode += 1;
            self.setup_out.publish(setup)?;
            return Ok(());
        };
        if done >= s.episodes {
            return self.next_evaluate(ctx, set + 1, 0);
        }
        if done == 0 {
            self.sets.push(SetResult {
                label: s.label.clone(),
                noise: s.noise,
                paper: paper_row(&s.label, s.noise),
                episodes: Vec::new(),
            });
        }
        self.stage = Stage::Evaluate { set, done };
        let controller = if s.controller == "bsp" {
            0
        } else {
            self.controller_index(&s.controller)
        };
        self.begin(
            ctx,
            Phase::Evaluate,
            done as u64 % 4 + 1,
            controller,
            s.noise,
        )
    }

    fn finish(
        &mut self,
        ctx: &mut Context,
        run: Running,
        success: bool,
        error: f64,
    ) -> Result<(), ActorError> {
        let compute = ctx
            .metrics()
            .get(&self.metric_key(run.setup.controller))
            .map_or(0.0, |m| m.sum)
            - run.compute_start;
        let result = EpisodeResult {
            corner: run.setup.corner,
            success,
            steps: run.steps,
            time: run.steps as f64 * STEP_S + compute,
            compute,
        };
        let phase = if success {
            EpisodePhase::Succeeded
        } else {
            EpisodePhase::TimedOut
        };
        self.events.publish(EpisodeEvent {
            episode: run.setup.episode,
            phase: phase as u32,
            variant: run.setup.corner as u32,
            steps: run.steps,
            value: error,
            ..Default::default()
        })?;
        let who = match run.setup.controller {
            0 => "BSP".to_owned(),
            k => self.p.models[k as usize - 1].name.to_uppercase(),
        };
        tracing::info!(
            "episode {} ({:?}, {who}, Ref{}, w={}): {} after {} steps, error {:.3} m",
            run.setup.episode,
            self.stage,
            run.setup.corner,
            run.setup.noise_scale,
            if success { "reached" } else { "timed out" },
            run.steps,
            error
        );
        match self.stage {
            Stage::Collect => {
                let row = if run.setup.noise_scale == 0.0 { 0 } else { 1 };
                self.sets[row].episodes.push(result);
                if success {
                    if row == 0 {
                        self.collected.0 += 1;
                    } else {
                        self.collected.1 += 1;
                    }
                }
                let (c, f, n) = (&self.p.collect, self.collected.0, self.collected.1);
                tracing::info!(
                    "[collect] {f}/{} noise-free, {n}/{} noisy",
                    c.noise_free,
                    c.noisy
                );
                self.next_collect(ctx)
            }
            Stage::Evaluate { set, done } => {
                if let Some(last) = self.sets.last_mut() {
                    last.episodes.push(result);
                }
                let total: usize = self.p.evaluate.iter().map(|s| s.episodes).sum();
                let finished: usize = self.p.evaluate[..set]
                    .iter()
                    .map(|s| s.episodes)
                    .sum::<usize>()
                    + done
                    + 1;
                tracing::info!("[evaluate] {finished}/{total} episodes");
                self.next_evaluate(ctx, set, done + 1)
            }
            Stage::Train { .. } | Stage::Done => Ok(()),
        }
    }

    /// The summary table.
    pub fn table(&self) -> String {
        table(&self.sets, STEP_S)
    }
}

impl Actor for Study {
    type Params = StudyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<BlobObservation>("observation", 8, "camera measurements"),
        PortSpec::latest::<ModelStatus>("status", "the policy's model versions").optional(),
        PortSpec::output::<EpisodeSetup>("setup", "the conditions of each episode"),
        PortSpec::output::<EpisodeEvent>("episode", "episode outcomes"),
    ];

    fn build(p: StudyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let sets = vec![
            SetResult {
                label: "BSP (training)".into(),
                noise: 0.0,
                paper: paper_row("BSP (training)", 0.0),
                episodes: Vec::new(),
            },
            SetResult {
                label: "BSP (training)".into(),
                noise: p.collect.noise_scales.first().copied().unwrap_or(0.035),
                paper: paper_row("BSP (training)", 1.0),
                episodes: Vec::new(),
            },
        ];
        Ok(Self {
            observation: ports.input("observation")?,
            status: ports.input("status")?,
            setup_out: ports.output("setup")?,
            events: ports.output("episode")?,
            stage: Stage::Collect,
            running: None,
            next_episode: 0,
            collected: (0, 0),
            attempts: 0,
            train_request: 0,
            sets,
            printed: false,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        tracing::info!(
            "H2Arm study: collect {} + {} teacher trajectories, train {} models, then {} test episodes",
            self.p.collect.noise_free,
            self.p.collect.noisy,
            self.p.models.len(),
            self.p.evaluate.iter().map(|s| s.episodes).sum::<usize>()
        );
        self.next_collect(ctx)
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        while let Some(obs) = self.observation.recv() {
            if let Stage::Train { since } = self.stage {
                let want = self.train_request;
                let ready = self
                    .status
                    .latest()
                    .is_some_and(|s| (0..self.p.models.len()).all(|k| s.versions[k] >= want));
                if ready {
                    tracing::info!("policies trained; evaluating");
                    self.next_evaluate(ctx, 0, 0)?;
                } else if ctx.now().since(since).as_secs_f64() > self.p.training_timeout_s {
                    tracing::error!(
                        "no trained weights after {} s; skipping the evaluation",
                        self.p.training_timeout_s
                    );
                    self.next_evaluate(ctx, usize::MAX, 0)?;
                }
                continue;
            }
            let Some(mut run) = self.running else {
                continue;
            };
            if obs.header.stamp_ns <= run.reset_at.as_nanos() {
                continue; // from before the reset
            }
            let error = if obs.visible == 1 {
                Vector3::from(error_of(&obs.r)).norm()
            } else {
                f64::INFINITY
            };
            if !run.started {
                run.started = true;
                run.compute_start = ctx
                    .metrics()
                    .get(&self.metric_key(run.setup.controller))
                    .map_or(0.0, |m| m.sum);
                self.events.publish(EpisodeEvent {
                    episode: run.setup.episode,
                    phase: EpisodePhase::Started as u32,
                    variant: run.setup.corner as u32,
                    value: error,
                    ..Default::default()
                })?;
            } else {
                run.steps += 1;
            }
            self.running = Some(run);
            if error < self.p.goal_error {
                self.finish(ctx, run, true, error)?;
            } else if run.steps >= self.p.step_limit {
                self.finish(ctx, run, false, error)?;
            }
        }
        if self.stage == Stage::Done && !self.printed {
            self.printed = true;
            println!("{}", self.table());
            ctx.request_stop();
        }
        Ok(())
    }
}
