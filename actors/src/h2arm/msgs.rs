//! Messages of the H₂Arm system (layouts in `docs/h2arm.md`).

use runtime_core::Header;

/// Largest number of waypoints in a [`Plan`].
pub const MAX_WAYPOINTS: usize = 12;
/// Largest number of policy models a [`ModelStatus`] reports.
pub const MAX_MODELS: usize = 8;

runtime_core::message! {
    /// What the wrist camera measured: the red blob's position in the camera frame ⟨c⟩.
    pub struct BlobObservation = "h2arm.BlobObservation" {
        pub header: Header,
        /// Blob position in ⟨c⟩ (x right, y down, z along the optical axis), m.
        pub r: [f64; 3],
        /// Fraction of the blob inside the image, 0..1.
        pub visible_fraction: f64,
        /// 1 if the blob was seen (then `r` is valid), 0 if not.
        pub visible: u64,
    }
}

/// What the study is doing, in [`EpisodeSetup::phase`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Phase {
    /// The teacher (BSP) collects training trajectories.
    Collect = 0,
    /// The trainer fits the policies; no episode runs.
    Train = 1,
    /// Test episodes.
    Evaluate = 2,
    /// The study is over.
    Done = 3,
}

impl Phase {
    /// The phase encoded in a message, if valid.
    pub fn from_u64(v: u64) -> Option<Self> {
        [Phase::Collect, Phase::Train, Phase::Evaluate, Phase::Done]
            .into_iter()
            .find(|p| *p as u64 == v)
    }
}

runtime_core::message! {
    /// The conditions of the coming episode, set by the study before it resets the system.
    pub struct EpisodeSetup = "h2arm.EpisodeSetup" {
        pub header: Header,
        /// Episode number.
        pub episode: u64,
        /// A [`Phase`] as `u64`.
        pub phase: u64,
        /// Start corner 1..=4 (Ref1 top right, Ref2 bottom left, Ref3 top left, Ref4 bottom right).
        pub corner: u64,
        /// Who drives: 0 the BSP teacher, k ≥ 1 the k-th policy model.
        pub controller: u64,
        /// Pierson–Moskowitz noise scale `w`.
        pub noise_scale: f64,
        /// 1 if the trainer should record this episode.
        pub record: u64,
        /// Bumped by the study each time it asks for a training run.
        pub train_request: u64,
    }
}

runtime_core::message! {
    /// A belief-space plan: waypoints of the error mean, one per step, from the belief it started at.
    pub struct Plan = "h2arm.Plan" {
        pub header: Header,
        /// The episode it was planned in (plans from an earlier episode are ignored).
        pub episode: u64,
        /// Sequence number of the request it answers.
        pub request: u64,
        /// Waypoints in use.
        pub len: u64,
        /// Planned error means after each step, m.
        pub waypoints: [[f64; 3]; MAX_WAYPOINTS],
        /// Planned covariance traces after each step, m².
        pub covariance_trace: [f64; MAX_WAYPOINTS],
        /// The error mean the plan starts from, m.
        pub start: [f64; 3],
        /// Its cost.
        pub cost: f64,
    }
}

runtime_core::message! {
    /// Which weights each policy model runs (0: none loaded yet).
    pub struct ModelStatus = "h2arm.ModelStatus" {
        pub header: Header,
        /// Version of each model, in the order of the policy's `models`.
        pub versions: [u64; MAX_MODELS],
        /// Weight offers refused so far.
        pub refused: u64,
    }
}
