//! The trainer (`ground_robot.trainer`, async): records the driver's demonstrations and, per
//! track, trains and scores the paper's eight methods. It needs no robot and can run on
//! another host (`topology/ground_robot_remote.yaml`).
//!
//! **Recording.** Every [`Demo`] joins its drive (track, run) as a normalised scan with the
//! driver's class. A demonstration with ranges that are not distances, a class out of range
//! or another beam count than the first is refused and counted. Memory is bounded by
//! `max_scans`.
//!
//! **Training**, one [`TrainRequest`] at a time, `chunk` optimiser steps (or one classical
//! learner) per tick, so a long job reports progress and stops on Ctrl-C between chunks:
//! 1. the ConvNet on single scans; scored;
//! 2. its feature layer, frozen, feeds the proposed LSTM; scored, and its policy file goes to
//!    the policy actor;
//! 3. the LSTM alone on the raw scans; scored;
//! 4. the five classical learners ([`super::baselines`]) on the decimated scans; each scored.
//!
//! Drives `0..train_runs` are the training set, the next `test_runs` the test set; the
//! networks hold out the tail of each training drive for early stopping, the test drives are
//! only scored. Every score is a [`TrainResult`] to the study. Wall times are logged and
//! printed as a table per job, not sent.
//!
//! In deterministic mode a tick's duration is modelled as `batch_ms` per optimiser step and
//! `fit_ms` per classical learner. A classical learner is one call into its crate and cannot be
//! interrupted: the longest, the Gaussian process, takes up to about 40 s in the full study.

use std::collections::BTreeMap;
use std::ops::Range;
use std::time::{Duration, Instant};

use runtime_core::message::Blob;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::baselines::{self, BaselineParams, Method, Samples};
use super::msgs::{Demo, METHODS, TrainRequest, TrainResult, ranges};
use super::steering::train::{
    ConvTraining, Drives, Inputs, SeqTraining, TrainError, TrainParams, features, predict_conv,
    predict_seq, truth,
};
use super::steering::{
    self, CLASSES, ConvClassifier, ConvWeights, NetParams, PolicySpec, Score, SeqClassifier,
};
use super::{Rng, seeded};
use crate::nn::Weights;

/// Parameters of [`Trainer`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainerParams {
    /// The networks (the policy's, through a YAML anchor).
    #[serde(default)]
    pub net: NetParams,
    /// How they are trained.
    #[serde(default)]
    pub train: TrainParams,
    /// The classical learners.
    #[serde(default)]
    pub baselines: BaselineParams,
    /// The classical learners read the scan averaged over blocks of this many beams.
    #[serde(default = "default_block")]
    pub decimate: usize,
    /// Most scans kept, over all drives.
    #[serde(default = "default_max_scans")]
    pub max_scans: usize,
    /// Optimiser steps (ConvNet batches, or LSTM batches of streams) per tick, so that a
    /// tick, and a Ctrl-C, waits about a second at most.
    #[serde(default = "default_chunk")]
    pub chunk: usize,
    /// Modelled compute time of one such step in deterministic runs, ms.
    #[serde(default = "default_batch_ms")]
    pub batch_ms: f64,
    /// Modelled compute time of one classical learner in deterministic runs, ms.
    #[serde(default = "default_fit_ms")]
    pub fit_ms: f64,
}

fn default_block() -> usize {
    10
}
fn default_max_scans() -> usize {
    100_000
}
fn default_chunk() -> usize {
    8
}
fn default_batch_ms() -> f64 {
    100.0
}
fn default_fit_ms() -> f64 {
    5000.0
}

impl Params for TrainerParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.train
            .check()
            .map_err(|e| ParamError::new("train", e))?;
        self.baselines
            .validate()
            .map_err(|e| ParamError::new("baselines", e.to_string()))?;
        if self.decimate == 0 || self.max_scans == 0 || self.chunk == 0 {
            return Err(ParamError::new(
                "decimate",
                "decimate, max_scans and chunk ≥ 1",
            ));
        }
        ParamError::non_negative("batch_ms", self.batch_ms)?;
        ParamError::non_negative("fit_ms", self.fit_ms)
    }
}

/// One recorded drive.
#[derive(Default)]
struct Drive {
    scans: Vec<f32>,
    classes: Vec<usize>,
}

/// The data of one job: the drives concatenated, training runs first.
struct JobData {
    scans: Vec<f32>,
    classes: Vec<usize>,
    runs: Vec<Range<usize>>,
    train: Vec<Range<usize>>,
    test: Vec<Range<usize>>,
    beams: usize,
}

impl JobData {
    fn drives(&self) -> Drives<'_> {
        Drives {
            scans: &self.scans,
            beams: self.beams,
            classes: &self.classes,
            runs: &self.train,
        }
    }
}

/// Why a job stopped.
#[derive(Debug, thiserror::Error)]
enum JobError {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("publishing: {0}")]
    Publish(#[from] ActorError),
    #[error("publishing the policy: {0}")]
    Transport(#[from] runtime_core::transport::TransportError),
    #[error("the proposed LSTM came before its ConvNet")]
    Order,
    #[error("no demonstrations recorded")]
    NoDemos,
    #[error("drive {run} was not recorded")]
    Missing { run: u64 },
    #[error("a job needs at least one training and one test drive")]
    Split,
}

enum Stage {
    Conv(Box<ConvTraining>),
    Proposed(Box<SeqTraining>),
    Lstm(Box<SeqTraining>),
    Baseline(usize),
    Done,
}

struct Job {
    request: TrainRequest,
    data: JobData,
    stage: Stage,
    rng: Rng,
    conv: Option<ConvWeights>,
    features: Vec<f32>,
    started: Instant,
    times: Vec<(usize, Duration)>,
}

/// The trainer; see the module docs.
pub struct Trainer {
    demos: Input<Demo>,
    requests: Input<TrainRequest>,
    policy: Output<Blob>,
    results: Output<TrainResult>,
    p: TrainerParams,
    drives: BTreeMap<(u32, u32), Drive>,
    beams: Option<usize>,
    max_range: f32,
    kept: usize,
    refused: u64,
    queue: Vec<TrainRequest>,
    job: Option<Job>,
    versions: u64,
    busy: Duration,
}

impl Trainer {
    fn record(&mut self) {
        while let Some(d) = self.demos.recv() {
            let beams = *self.beams.get_or_insert(d.beams as usize);
            let raw = ranges(&d.ranges, d.beams as usize);
            let mut scan = vec![0.0; beams];
            let ok = d.beams as usize == beams
                && (d.class as usize) < CLASSES
                && d.max_range.is_finite()
                && d.max_range > 0.0
                && self.kept < self.p.max_scans
                && steering::normalise(raw, d.max_range, &mut scan).is_ok();
            if !ok {
                self.refused += 1;
                if self.refused.is_power_of_two() {
                    tracing::warn!(
                        "ground robot trainer: refused {} demonstrations (bad scan or class, or {} scans kept)",
                        self.refused,
                        self.kept
                    );
                }
                continue;
            }
            self.max_range = d.max_range;
            let drive = self.drives.entry((d.track, d.run)).or_default();
            drive.scans.extend_from_slice(&scan);
            drive.classes.push(d.class as usize);
            self.kept += 1;
        }
    }

    fn job_data(&self, r: &TrainRequest) -> Result<JobData, JobError> {
        let beams = self.beams.ok_or(JobError::NoDemos)?;
        if r.train_runs == 0 || r.test_runs == 0 {
            return Err(JobError::Split);
        }
        let (mut scans, mut classes, mut runs) = (Vec::new(), Vec::new(), Vec::new());
        // A request naming more drives than were recorded stops at the first missing one.
        for run in 0..r.train_runs.saturating_add(r.test_runs) {
            let d = u32::try_from(run)
                .ok()
                .zip(u32::try_from(r.track).ok())
                .and_then(|(run, track)| self.drives.get(&(track, run)))
                .filter(|d| d.classes.len() >= 2)
                .ok_or(JobError::Missing { run })?;
            let start = classes.len();
            scans.extend_from_slice(&d.scans);
            classes.extend_from_slice(&d.classes);
            runs.push(start..classes.len());
        }
        let (train, test) = runs.split_at(r.train_runs as usize);
        Ok(JobData {
            train: train.to_vec(),
            test: test.to_vec(),
            runs,
            scans,
            classes,
            beams,
        })
    }

    fn start_job(&self, r: TrainRequest) -> Result<Job, JobError> {
        let data = self.job_data(&r)?;
        let mut rng = seeded(r.seed);
        let conv = ConvTraining::new(&data.drives(), &self.p.net, &self.p.train, &mut rng)?;
        tracing::info!(
            "ground robot trainer: track {}: {} training scans, {} test scans",
            r.track,
            data.train.iter().map(Range::len).sum::<usize>(),
            data.test.iter().map(Range::len).sum::<usize>()
        );
        Ok(Job {
            request: r,
            data,
            stage: Stage::Conv(Box::new(conv)),
            rng,
            conv: None,
            features: Vec::new(),
            started: Instant::now(),
            times: Vec::new(),
        })
    }

    fn publish(
        &mut self,
        job: &Job,
        method: usize,
        scores: Option<(Score, Score, usize)>,
        version: u64,
    ) -> Result<(), ActorError> {
        let r = &job.request;
        let (train, test, fitted) = scores.unwrap_or_default();
        self.results.publish(TrainResult {
            request: r.request,
            track: r.track,
            method: method as u64,
            ok: u64::from(scores.is_some()),
            train: [train.accuracy, train.rmse],
            test: [test.accuracy, test.rmse],
            scans: [train.n as u64, test.n as u64],
            fitted: fitted as u64,
            version,
            ..Default::default()
        })?;
        Ok(())
    }

    /// One step of the job; `true` when it is over.
    fn advance(&mut self, job: &mut Job, ctx: &mut Context) -> Result<bool, ActorError> {
        let t0 = Instant::now();
        let method = match job.stage {
            Stage::Conv(_) => 1,
            Stage::Proposed(_) => 0,
            Stage::Lstm(_) => 2,
            Stage::Baseline(k) => 3 + k,
            Stage::Done => 7,
        };
        let outcome = self.step(job, ctx);
        match job.times.iter_mut().find(|(m, _)| *m == method) {
            Some((_, t)) => *t += t0.elapsed(),
            None => job.times.push((method, t0.elapsed())),
        }
        match outcome {
            Ok(done) => Ok(done),
            Err(e) => {
                tracing::error!("ground robot trainer: track {}: {e}", job.request.track);
                for m in 0..METHODS.len() {
                    self.publish(job, m, None, 0)?;
                }
                Ok(true)
            }
        }
    }

    fn step(&mut self, job: &mut Job, ctx: &mut Context) -> Result<bool, JobError> {
        let track = job.request.track + 1;
        let d = job.data.drives();
        let stage = std::mem::replace(&mut job.stage, Stage::Done);
        job.stage = match stage {
            Stage::Conv(mut t) => {
                self.busy = Duration::from_secs_f64(self.p.chunk as f64 * self.p.batch_ms * 1e-3);
                let Some(e) = t.advance(&d, &mut job.rng, self.p.chunk)? else {
                    job.stage = Stage::Conv(t);
                    return Ok(false);
                };
                ctx.set_progress(&format!(
                    "track {track}: ConvNet epoch {}, held-out loss {:.3}",
                    e.epoch, e.held_out
                ));
                if !e.done {
                    Stage::Conv(t)
                } else {
                    let w = t.finish()?;
                    let mut c =
                        ConvClassifier::new(&w, self.max_range).map_err(TrainError::from)?;
                    let s = (
                        Score::of(
                            &predict_conv(&mut c, &d, &job.data.train)?,
                            &truth(&d, &job.data.train),
                        ),
                        Score::of(
                            &predict_conv(&mut c, &d, &job.data.test)?,
                            &truth(&d, &job.data.test),
                        ),
                        d.split(self.p.train.validation)
                            .0
                            .iter()
                            .map(Range::len)
                            .sum(),
                    );
                    self.publish(job, 1, Some(s), 0)?;
                    let all = Drives {
                        runs: &job.data.runs,
                        ..d
                    };
                    job.features = features(&mut c, &all)?;
                    job.conv = Some(w);
                    let inputs = Inputs {
                        values: &job.features,
                        dim: self.p.net.features,
                    };
                    Stage::Proposed(Box::new(SeqTraining::new(
                        &d,
                        inputs,
                        &self.p.net,
                        &self.p.train,
                        &mut job.rng,
                    )?))
                }
            }
            Stage::Proposed(mut t) => {
                let inputs = Inputs {
                    values: &job.features,
                    dim: self.p.net.features,
                };
                self.busy = Duration::from_secs_f64(self.p.chunk as f64 * self.p.batch_ms * 1e-3);
                let Some(e) = t.advance(&d, inputs, &mut job.rng, self.p.chunk)? else {
                    job.stage = Stage::Proposed(t);
                    return Ok(false);
                };
                ctx.set_progress(&format!(
                    "track {track}: ConvNet → LSTM epoch {}, held-out loss {:.3}",
                    e.epoch, e.held_out
                ));
                if !e.done {
                    Stage::Proposed(t)
                } else {
                    let spec = *t.spec();
                    let lstm = t.finish()?;
                    let s = self.score_seq(&spec, &lstm, inputs, &job.data)?;
                    self.versions += 1;
                    let conv = job.conv.as_ref().ok_or(JobError::Order)?;
                    let mut tensors = conv.tensors.clone();
                    steering::with_prefix(&mut tensors, "seq", lstm);
                    let file = Weights {
                        spec: PolicySpec {
                            beams: job.data.beams,
                            net: self.p.net.clone(),
                        },
                        tensors,
                        version: self.versions,
                    }
                    .to_safetensors()
                    .map_err(TrainError::from)?;
                    self.policy.publish(Blob::new("safetensors", file))?;
                    self.publish(job, 0, Some(s), self.versions)?;
                    let raw = Inputs {
                        values: &job.data.scans,
                        dim: job.data.beams,
                    };
                    Stage::Lstm(Box::new(SeqTraining::new(
                        &d,
                        raw,
                        &self.p.net,
                        &self.p.train,
                        &mut job.rng,
                    )?))
                }
            }
            Stage::Lstm(mut t) => {
                let raw = Inputs {
                    values: &job.data.scans,
                    dim: job.data.beams,
                };
                self.busy = Duration::from_secs_f64(self.p.chunk as f64 * self.p.batch_ms * 1e-3);
                let Some(e) = t.advance(&d, raw, &mut job.rng, self.p.chunk)? else {
                    job.stage = Stage::Lstm(t);
                    return Ok(false);
                };
                ctx.set_progress(&format!(
                    "track {track}: LSTM alone epoch {}, held-out loss {:.3}",
                    e.epoch, e.held_out
                ));
                if !e.done {
                    Stage::Lstm(t)
                } else {
                    let spec = *t.spec();
                    let lstm = t.finish()?;
                    let s = self.score_seq(&spec, &lstm, raw, &job.data)?;
                    self.publish(job, 2, Some(s), 0)?;
                    Stage::Baseline(0)
                }
            }
            Stage::Baseline(k) if k < Method::ALL.len() => {
                let method = Method::ALL[k];
                ctx.set_progress(&format!("track {track}: {}", method.label()));
                self.busy = Duration::from_secs_f64(self.p.fit_ms * 1e-3);
                let s = self.score_baseline(method, job);
                self.publish(job, 3 + k, s, 0)?;
                Stage::Baseline(k + 1)
            }
            Stage::Baseline(_) | Stage::Done => Stage::Done,
        };
        Ok(matches!(job.stage, Stage::Done))
    }

    fn score_seq(
        &self,
        spec: &crate::nn::LstmSpec,
        lstm: &std::collections::HashMap<String, Vec<f32>>,
        inputs: Inputs,
        data: &JobData,
    ) -> Result<(Score, Score, usize), TrainError> {
        let mut engine = SeqClassifier::new(spec, lstm)?;
        let d = data.drives();
        let train = Score::of(
            &predict_seq(&mut engine, inputs, &data.train)?,
            &truth(&d, &data.train),
        );
        let test = Score::of(
            &predict_seq(&mut engine, inputs, &data.test)?,
            &truth(&d, &data.test),
        );
        Ok((train, test, train.n))
    }

    fn score_baseline(&self, method: Method, job: &Job) -> Option<(Score, Score, usize)> {
        let data = &job.data;
        let d = data.drives();
        let take = |rows: &[Range<usize>]| {
            let mut x = Vec::new();
            for i in rows.iter().flat_map(|r| r.clone()) {
                steering::decimate(d.scan(i), self.p.decimate, &mut x);
            }
            x
        };
        let (xtr, xte) = (take(&data.train), take(&data.test));
        let (ytr, yte) = (truth(&d, &data.train), truth(&d, &data.test));
        let dim = data.beams.div_ceil(self.p.decimate);
        let train = Samples {
            x: &xtr,
            dim,
            y: &ytr,
            classes: CLASSES,
        };
        let run = || -> Result<(Score, Score, usize), baselines::BaselineError> {
            let c = baselines::fit(
                method,
                &self.p.baselines,
                &train,
                job.request.seed ^ (k_of(method) << 32),
            )?;
            let on_train = c.predict(&xtr, dim)?;
            let on_test = c.predict(&xte, dim)?;
            Ok((
                Score::of(&on_train, &ytr),
                Score::of(&on_test, &yte),
                c.trained_on(),
            ))
        };
        match run() {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::error!(
                    "ground robot trainer: track {}: {}: {e}",
                    job.request.track,
                    method.label()
                );
                None
            }
        }
    }

    fn finish(&self, job: &Job) {
        let mut table = format!(
            "ground robot trainer: track {} trained in {:.1} s (wall)\n  method               training, s\n",
            job.request.track + 1,
            job.started.elapsed().as_secs_f64()
        );
        let mut times = job.times.clone();
        times.sort_by_key(|(m, _)| *m);
        for (m, t) in times {
            if let Some(name) = METHODS.get(m) {
                table.push_str(&format!("  {name:<20} {:>10.2}\n", t.as_secs_f64()));
            }
        }
        tracing::info!("{table}");
        println!("{table}");
    }
}

fn k_of(m: Method) -> u64 {
    Method::ALL.iter().position(|x| *x == m).unwrap_or(0) as u64
}

impl Actor for Trainer {
    type Params = TrainerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<Demo>("demos", 256, "the driver's demonstrations"),
        PortSpec::queue::<TrainRequest>("requests", 8, "training jobs from the study"),
        PortSpec::blob_output("policy", "policy files, to the policy actor"),
        PortSpec::output::<TrainResult>("results", "each method's scores, to the study"),
    ];

    fn build(p: TrainerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            demos: ports.input("demos")?,
            requests: ports.input("requests")?,
            policy: ports.blob_output("policy")?,
            results: ports.output("results")?,
            p,
            drives: BTreeMap::new(),
            beams: None,
            max_range: 10.0,
            kept: 0,
            refused: 0,
            queue: Vec::new(),
            job: None,
            versions: 0,
            busy: Duration::ZERO,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.busy = Duration::ZERO;
        self.record();
        while let Some(r) = self.requests.recv() {
            self.queue.push(r);
        }
        if self.job.is_none() && !self.queue.is_empty() {
            let r = self.queue.remove(0);
            match self.start_job(r) {
                Ok(j) => self.job = Some(j),
                Err(e) => {
                    tracing::error!("ground robot trainer: track {}: {e}", r.track);
                    let job = Job {
                        request: r,
                        data: JobData {
                            scans: vec![],
                            classes: vec![],
                            runs: vec![],
                            train: vec![],
                            test: vec![],
                            beams: 0,
                        },
                        stage: Stage::Done,
                        rng: seeded(0),
                        conv: None,
                        features: vec![],
                        started: Instant::now(),
                        times: vec![],
                    };
                    for m in 0..METHODS.len() {
                        self.publish(&job, m, None, 0)?;
                    }
                }
            }
        }
        let Some(mut job) = self.job.take() else {
            return Ok(());
        };
        if self.advance(&mut job, ctx)? {
            self.finish(&job);
        } else {
            self.job = Some(job);
        }
        Ok(())
    }

    fn compute_time(&self) -> Option<Duration> {
        Some(self.busy)
    }
}
