//! The study (`ground_robot.study`): the paper's experiment as a sequence of episodes, and its
//! two tables next to the paper's ([`tables`]).
//!
//! 1. **Drive**: on each track the driver drives `train_runs + test_runs` drives of
//!    `laps_per_run` laps from drawn starts, recorded by the trainer (data set 1 is track 1's,
//!    data set 2 track 2's). A drive ends at its laps, at a collision or at `drive_timeout_s`
//!    per lap.
//! 2. **Train**, per track: the study asks the trainer to train and score all eight methods
//!    (the first `train_runs` drives train, the rest test) and waits for the eight results
//!    and for the proposed policy to be in use by the policy actor.
//! 3. **Laps** (not in the paper): `lap_tests` episodes per track in which the learned policy
//!    drives `test_laps` laps from drawn starts; each scores laps completed, a collision, and
//!    the mean speed.
//! 4. **Done**: the tables are printed and the run stops.

pub mod tables;

use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::msgs::{CarState, METHODS, Phase, PolicyStatus, RunSetup, TrainRequest, TrainResult};
use super::world::track::TRACKS;
use tables::LapResult;

/// Parameters of [`Study`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyParams {
    /// Training drives per track.
    pub train_runs: usize,
    /// Test drives per track.
    pub test_runs: usize,
    /// Laps per recorded drive.
    pub laps_per_run: u64,
    /// Closed-loop episodes of the learned policy per track.
    pub lap_tests: usize,
    /// Laps the policy is asked to drive per episode.
    pub test_laps: u64,
    /// Longest time per lap before an episode is stopped, s.
    #[serde(default = "default_lap_timeout")]
    pub lap_timeout_s: f64,
    /// Longest wait for a trained policy, simulated s.
    #[serde(default = "default_training_timeout")]
    pub training_timeout_s: f64,
}

fn default_lap_timeout() -> f64 {
    150.0
}
fn default_training_timeout() -> f64 {
    86_400.0
}

impl Params for StudyParams {
    fn validate(&self) -> Result<(), ParamError> {
        for (f, v) in [
            ("train_runs", self.train_runs),
            ("test_runs", self.test_runs),
            ("lap_tests", self.lap_tests),
        ] {
            if v == 0 {
                return Err(ParamError::new(f, "at least 1"));
            }
        }
        if self.laps_per_run == 0 || self.test_laps == 0 {
            return Err(ParamError::new("laps_per_run", "laps must be at least 1"));
        }
        ParamError::positive("lap_timeout_s", self.lap_timeout_s)?;
        ParamError::positive("training_timeout_s", self.training_timeout_s)
    }
}

/// Seeds of the drives and the lap tests (disjoint).
const DRIVE_SEEDS: u64 = 10_000;
const LAP_SEEDS: u64 = 90_000;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Drive { track: usize, run: usize },
    Train { track: usize, since: Time },
    Laps { track: usize, test: usize },
    Done,
}

/// The study; see the module docs.
pub struct Study {
    state: Input<CarState>,
    results: Input<TrainResult>,
    policy: Input<PolicyStatus>,
    setup: Output<RunSetup>,
    requests: Output<TrainRequest>,
    p: StudyParams,
    stage: Stage,
    episode: u64,
    started: Time,
    /// Per track, the eight methods' results as they come.
    scores: Vec<Vec<Option<TrainResult>>>,
    laps: Vec<Vec<LapResult>>,
    drive_collisions: usize,
    printed: bool,
}

impl Study {
    fn begin(
        &mut self,
        ctx: &mut Context,
        phase: Phase,
        track: usize,
        run: usize,
        seed: u64,
    ) -> Result<(), ActorError> {
        self.episode += 1;
        self.setup.publish(RunSetup {
            episode: self.episode,
            phase: phase as u64,
            track: track as u64,
            run: run as u64,
            seed,
            ..Default::default()
        })?;
        ctx.request_reset();
        self.started = ctx.now();
        Ok(())
    }

    fn begin_drive(
        &mut self,
        ctx: &mut Context,
        track: usize,
        run: usize,
    ) -> Result<(), ActorError> {
        let runs = self.p.train_runs + self.p.test_runs;
        if run >= runs {
            return if track + 1 < TRACKS {
                self.begin_drive(ctx, track + 1, 0)
            } else {
                self.begin_train(ctx, 0)
            };
        }
        self.stage = Stage::Drive { track, run };
        ctx.set_progress(&format!(
            "track {}: driver's drive {}/{runs}",
            track + 1,
            run + 1
        ));
        let seed = DRIVE_SEEDS + 100 * track as u64 + run as u64;
        self.begin(ctx, Phase::Drive, track, run, seed)
    }

    fn begin_train(&mut self, ctx: &mut Context, track: usize) -> Result<(), ActorError> {
        if track >= TRACKS {
            self.stage = Stage::Done;
            return self.begin(ctx, Phase::Done, 0, 0, 0);
        }
        self.stage = Stage::Train {
            track,
            since: ctx.now(),
        };
        ctx.set_progress(&format!("track {}: training eight methods", track + 1));
        self.begin(ctx, Phase::Train, track, 0, 0)?;
        self.requests.publish(TrainRequest {
            request: track as u64 + 1,
            track: track as u64,
            train_runs: self.p.train_runs as u64,
            test_runs: self.p.test_runs as u64,
            seed: 7919 * (track as u64 + 1),
            ..Default::default()
        })?;
        Ok(())
    }

    fn begin_laps(
        &mut self,
        ctx: &mut Context,
        track: usize,
        test: usize,
    ) -> Result<(), ActorError> {
        if test >= self.p.lap_tests {
            return self.begin_train(ctx, track + 1);
        }
        self.stage = Stage::Laps { track, test };
        ctx.set_progress(&format!(
            "track {}: policy's lap test {}/{}",
            track + 1,
            test + 1,
            self.p.lap_tests
        ));
        let seed = LAP_SEEDS + 100 * track as u64 + test as u64;
        self.begin(ctx, Phase::Laps, track, test, seed)
    }

    /// The running episode's car state, if it is this episode's.
    fn fresh_state(&mut self) -> Option<CarState> {
        self.state
            .latest()
            .copied()
            .filter(|s| s.header.stamp_ns >= self.started.as_nanos())
    }

    fn over(&self, now: Time, s: &CarState, laps: u64) -> bool {
        let elapsed = now.since(self.started).as_secs_f64();
        s.laps >= laps || s.collided == 1 || elapsed > self.p.lap_timeout_s * laps as f64
    }
}

impl Actor for Study {
    type Params = StudyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<CarState>("state", "the car"),
        PortSpec::queue::<TrainResult>("results", 32, "the trainer's scores"),
        PortSpec::latest::<PolicyStatus>("policy", "the policy in use"),
        PortSpec::output::<RunSetup>("setup", "the coming episode"),
        PortSpec::output::<TrainRequest>("requests", "training jobs, to the trainer"),
    ];

    fn build(p: StudyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            state: ports.input("state")?,
            results: ports.input("results")?,
            policy: ports.input("policy")?,
            setup: ports.output("setup")?,
            requests: ports.output("requests")?,
            p,
            stage: Stage::Done,
            episode: 0,
            started: Time(0),
            scores: vec![vec![None; METHODS.len()]; TRACKS],
            laps: vec![Vec::new(); TRACKS],
            drive_collisions: 0,
            printed: false,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        tracing::info!(
            "ground robot study: {} tracks × {} drives of {} laps, then eight methods per track and {} lap tests",
            TRACKS,
            self.p.train_runs + self.p.test_runs,
            self.p.laps_per_run,
            self.p.lap_tests
        );
        self.begin_drive(ctx, 0, 0)
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        while let Some(r) = self.results.recv() {
            let (t, m) = (r.track as usize, r.method as usize);
            if let Some(slot) = self.scores.get_mut(t).and_then(|v| v.get_mut(m)) {
                *slot = Some(r);
            }
        }
        let now = ctx.now();
        match self.stage {
            Stage::Drive { track, run } => {
                let Some(s) = self.fresh_state() else {
                    return Ok(());
                };
                if self.over(now, &s, self.p.laps_per_run) {
                    if s.collided == 1 {
                        self.drive_collisions += 1;
                        tracing::warn!(
                            "track {}: the driver hit a wall on drive {}",
                            track + 1,
                            run + 1
                        );
                    }
                    self.begin_drive(ctx, track, run + 1)?;
                }
            }
            Stage::Train { track, since } => {
                let got = &self.scores[track];
                let all = got.iter().all(Option::is_some);
                let version = got[0].map_or(0, |r| r.version);
                let loaded = self.policy.latest().map(|s| s.version);
                if all && (got[0].is_some_and(|r| r.ok == 0) || loaded == Some(version)) {
                    if got[0].is_some_and(|r| r.ok == 1) {
                        self.begin_laps(ctx, track, 0)?;
                    } else {
                        tracing::error!(
                            "track {}: no policy was trained; skipping its lap tests",
                            track + 1
                        );
                        self.begin_train(ctx, track + 1)?;
                    }
                } else if now.since(since).as_secs_f64() > self.p.training_timeout_s {
                    tracing::error!(
                        "track {}: training did not finish in {} s; stopping",
                        track + 1,
                        self.p.training_timeout_s
                    );
                    self.begin_train(ctx, TRACKS)?;
                }
            }
            Stage::Laps { track, test } => {
                let Some(s) = self.fresh_state() else {
                    return Ok(());
                };
                if self.over(now, &s, self.p.test_laps) {
                    let t = now.since(self.started).as_secs_f64();
                    self.laps[track].push(LapResult {
                        laps: s.laps.min(self.p.test_laps),
                        asked: self.p.test_laps,
                        collided: s.collided == 1,
                        mean_speed: if t > 0.0 { s.driven_m / t } else { 0.0 },
                    });
                    self.begin_laps(ctx, track, test + 1)?;
                }
            }
            Stage::Done => {
                if !self.printed {
                    self.printed = true;
                    println!(
                        "{}",
                        tables::render(&self.p, &self.scores, &self.laps, self.drive_collisions)
                    );
                    ctx.request_stop();
                }
            }
        }
        Ok(())
    }
}
