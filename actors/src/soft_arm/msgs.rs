//! Messages of the soft-arm system (layouts in `docs/soft_arm.md`).
//!
//! The pressures travel as the runtime's generic `rt.Command` (6 values, kPa, effort mode),
//! the tracked points as [`Points`].

use runtime_core::Header;

/// What the study is doing, in [`EpisodeSetup::phase`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Phase {
    /// Motor babbling on the arm; the trainer records.
    Babble = 0,
    /// The trainer fits the forward models and trains the policy; the arm rests.
    Train = 1,
    /// A test episode.
    Run = 2,
    /// The study is over.
    Done = 3,
}

impl Phase {
    /// The phase encoded in a message, if valid.
    pub fn from_u64(v: u64) -> Option<Self> {
        [Phase::Babble, Phase::Train, Phase::Run, Phase::Done]
            .into_iter()
            .find(|p| *p as u64 == v)
    }
}

/// Which arm an episode runs on, in [`EpisodeSetup::environment`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum Environment {
    /// The physics plant through the motion capture (the paper's "on the robot").
    Plant = 0,
    /// The learned LSTM (the paper's "in simulation").
    Learned = 1,
}

impl Environment {
    /// The environment encoded in a message, if valid.
    pub fn from_u32(v: u32) -> Option<Self> {
        [Environment::Plant, Environment::Learned]
            .into_iter()
            .find(|e| *e as u32 == v)
    }
}

runtime_core::message! {
    /// The conditions of the coming episode, set by the study before it resets the system.
    pub struct EpisodeSetup = "soft_arm.EpisodeSetup" {
        pub header: Header,
        /// Episode number.
        pub episode: u64,
        /// A [`Phase`] as `u64`.
        pub phase: u64,
        /// The payload at the tip, g.
        pub payload_g: f64,
        /// A [`Shape`](super::paths::Shape) as `u32`.
        pub shape: u32,
        /// An [`Environment`] as `u32`.
        pub environment: u32,
        /// Trial number within its set.
        pub trial: u32,
        /// Babbling: which of the study's payloads (its data set).
        pub dataset: u32,
        /// Bumped by the study each time it asks for a training run.
        pub train_request: u64,
    }
}

runtime_core::message! {
    /// The two tracked points, m: true (from the plant) or measured (the motion capture).
    pub struct Points = "soft_arm.Points" {
        pub header: Header,
        /// End-effector.
        pub ee: [f64; 3],
        /// Mid-section (the end of the proximal module).
        pub mid: [f64; 3],
    }
}

impl Points {
    /// `x = [ee, mid]`.
    pub fn x(&self) -> [f64; 6] {
        super::dataset::stack(&self.ee, &self.mid)
    }
}

runtime_core::message! {
    /// How training goes: published by the trainer after every policy update.
    pub struct TrainingStatus = "soft_arm.TrainingStatus" {
        pub header: Header,
        /// Policy updates done.
        pub updates: u64,
        /// Environment steps done.
        pub steps: u64,
        /// Rolling mean tracking error of the training episodes, m (the paper's Fig. 5).
        pub rolling_error_m: f64,
        /// Mean KL of the last accepted step.
        pub kl: f64,
        /// The policy version last published (0: none yet).
        pub published: u64,
        /// 1 once training is complete.
        pub finished: u64,
    }
}

runtime_core::message! {
    /// Which weights the policy actor runs and the learned arm holds.
    pub struct ModelStatus = "soft_arm.ModelStatus" {
        pub header: Header,
        /// Version of the policy in use (0: none yet).
        pub policy: u64,
        /// Version of the learned arm's forward model in use (0: none yet).
        pub forward: u64,
        /// Weight offers refused so far.
        pub refused: u64,
    }
}

runtime_core::message! {
    /// One babbling sample, from the babbler to the trainer: the positions the motion capture
    /// measured at a tick and the pressures commanded right after them (a
    /// [`Sample`](super::dataset::Sample)).
    pub struct BabbleSample = "soft_arm.BabbleSample" {
        pub header: Header,
        /// The pressures, kPa.
        pub tau_kpa: [f64; 6],
        /// End-effector, m.
        pub ee: [f64; 3],
        /// Mid-section, m.
        pub mid: [f64; 3],
        /// The payload at the tip, g.
        pub payload_g: f64,
        /// Which of the study's data sets.
        pub dataset: u64,
    }
}

impl BabbleSample {
    /// As a recording's sample.
    pub fn sample(&self) -> super::dataset::Sample {
        super::dataset::Sample {
            tau_kpa: self.tau_kpa,
            ee: self.ee,
            mid: self.mid,
        }
    }
}

runtime_core::message! {
    /// One forward model of Table I, fitted and scored by the trainer (errors in mm, each as
    /// `[p25, p50, p75]` over the test windows). Its wall time is logged, not sent, so that a
    /// deterministic run's trace does not depend on the machine.
    pub struct FitResult = "soft_arm.FitResult" {
        pub header: Header,
        /// A [`ModelKind`](super::model::ModelKind) as its index in `ModelKind::ALL`.
        pub kind: u32,
        /// History T.
        pub history: u32,
        /// End-effector error.
        pub ee_mm: [f64; 3],
        /// Mid-section error.
        pub mid_mm: [f64; 3],
        /// The persistence baseline's end-effector error.
        pub persistence_mm: [f64; 3],
        /// Mean mid-section error and the half-width of its 99 % confidence interval.
        pub mid_mean_mm: [f64; 2],
        /// Epochs run and the epoch kept.
        pub epochs: [u64; 2],
        /// Windows in the training, validation and test blocks.
        pub windows: [u64; 3],
        /// Trainable parameters.
        pub parameters: u64,
    }
}
