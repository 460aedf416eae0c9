//! Messages of the continuum system (layouts in `docs/continuum.md`).
//!
//! The robot's own signals use the runtime's generic messages: the rods' set-points are an
//! `rt.Command` (position mode, 3 values, m), the encoders, the true tip, the camera's tip and
//! the controller's reference are `rt.Vector3` (m).

use runtime_core::Header;

/// What the study is doing, in [`EpisodeSetup::phase`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Phase {
    /// The operator demonstrates; the trainer records.
    Collect = 0,
    /// The trainer fits the models; the robot rests.
    Train = 1,
    /// An experiment episode.
    Run = 2,
    /// The study is over.
    Done = 3,
}

impl Phase {
    /// The phase encoded in a message, if valid.
    pub fn from_u64(v: u64) -> Option<Self> {
        [Phase::Collect, Phase::Train, Phase::Run, Phase::Done]
            .into_iter()
            .find(|p| *p as u64 == v)
    }
}

runtime_core::message! {
    /// The conditions of the coming episode, set by the study before it resets the system.
    pub struct EpisodeSetup = "continuum.EpisodeSetup" {
        pub header: Header,
        /// Episode number.
        pub episode: u64,
        /// A [`Phase`] as `u64`.
        pub phase: u64,
        /// A [`Scenario`](super::paths::Scenario) as `u32`.
        pub scenario: u32,
        /// Which static target (scenario `static`).
        pub target: u32,
        /// The model that drives: index into [`MODEL_KINDS`].
        pub model: u32,
        /// 1: closed loop (MPPI on the camera's tip); 0: open loop (`u̇ = J⁺ ẋ` on the model).
        pub closed_loop: u32,
        /// Trial number within its set.
        pub trial: u32,
        /// MPPI rollouts: 0 Jacobian, 1 full model.
        pub dynamics: u32,
        /// Bumped by the study each time it asks for a training run.
        pub train_request: u64,
    }
}

/// The models, in the order [`EpisodeSetup::model`] and [`ModelStatus::versions`] use.
pub const MODEL_KINDS: [super::model::ModelKind; 4] = [
    super::model::ModelKind::Anode,
    super::model::ModelKind::Mlp,
    super::model::ModelKind::Narx,
    super::model::ModelKind::Node,
];

runtime_core::message! {
    /// Which weights the controller holds for each model (0: none yet).
    pub struct ModelStatus = "continuum.ModelStatus" {
        pub header: Header,
        /// Version per model, in [`MODEL_KINDS`] order.
        pub versions: [u64; 4],
        /// Weight offers refused so far.
        pub refused: u64,
    }
}
