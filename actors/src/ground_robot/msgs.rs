//! Messages of the ground robot (layouts in `docs/messages.md`). A scan travels as a fixed
//! array of [`SCAN_CAPACITY`] ranges with the count in use, so it goes zero-copy through
//! shared memory like every other message.

use runtime_core::Header;

/// Ranges a scan message holds (the LIDAR's 1081 beams fit).
pub const SCAN_CAPACITY: usize = 2 * SCAN_ROWS * SCAN_COLS;
/// Rows of each half of the scan array (serde's arrays stop at 32 entries, so a scan is two
/// halves of 17 rows of 32).
pub const SCAN_ROWS: usize = 17;
/// Ranges per row.
pub const SCAN_COLS: usize = 32;

/// The ranges of a scan, m, as the message holds them.
pub type Ranges = [[[f32; SCAN_COLS]; SCAN_ROWS]; 2];

/// The first `n` ranges of `r` (all of them where `n` is larger).
pub fn ranges(r: &Ranges, n: usize) -> &[f32] {
    let flat: &[f32] = bytemuck::cast_slice(r.as_slice());
    &flat[..n.min(SCAN_CAPACITY)]
}

/// `values` (at most [`SCAN_CAPACITY`]) as a message's ranges, the rest zero.
pub fn to_ranges(values: &[f32]) -> Ranges {
    let mut r = [[[0.0; SCAN_COLS]; SCAN_ROWS]; 2];
    let flat: &mut [f32] = bytemuck::cast_slice_mut(r.as_mut_slice());
    let n = values.len().min(SCAN_CAPACITY);
    flat[..n].copy_from_slice(&values[..n]);
    r
}

/// What the study is doing, in [`RunSetup::phase`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Phase {
    /// The driver drives and its demonstrations are recorded.
    Drive = 0,
    /// The trainer trains; the car stands.
    Train = 1,
    /// The learned policy drives laps.
    Laps = 2,
    /// The study is over.
    Done = 3,
}

impl Phase {
    /// The phase encoded in a message, if valid.
    pub fn from_u64(v: u64) -> Option<Self> {
        [Phase::Drive, Phase::Train, Phase::Laps, Phase::Done]
            .into_iter()
            .find(|p| *p as u64 == v)
    }
}

runtime_core::message! {
    /// The coming episode, set by the study before it resets the system.
    pub struct RunSetup = "ground_robot.RunSetup" {
        pub header: Header,
        /// Episode number.
        pub episode: u64,
        /// A [`Phase`] as `u64`.
        pub phase: u64,
        /// Which track (0 or 1; data set 1 or 2).
        pub track: u64,
        /// Which drive of the track (demonstrations) or which lap test.
        pub run: u64,
        /// Seed of the episode's draws (start pose, sensor noise, the driver's choices).
        pub seed: u64,
    }
}

runtime_core::message! {
    /// The car, from the plant.
    pub struct CarState = "ground_robot.CarState" {
        pub header: Header,
        /// Position, m, and heading, rad.
        pub pose: [f64; 3],
        /// Speed, m/s.
        pub speed: f64,
        /// Wheel angle, rad.
        pub steer: f64,
        /// Distance driven this episode, m.
        pub driven_m: f64,
        /// Arc length along the track's centreline, m.
        pub progress_m: f64,
        /// Laps completed this episode.
        pub laps: u64,
        /// 1 once the car has hit a wall this episode (it then stands).
        pub collided: u64,
        /// Which track.
        pub track: u64,
        /// Joystick commands refused (not finite, or a class out of range).
        pub refused: u64,
    }
}

runtime_core::message! {
    /// One LIDAR scan: `beams` ranges over the field of view, counter-clockwise from its
    /// right edge; a range of 0 is a beam that returned nothing.
    pub struct Scan = "ground_robot.Scan" {
        pub header: Header,
        /// Ranges in use.
        pub beams: u32,
        /// Scan number this episode.
        pub seq: u32,
        /// Field of view, rad.
        pub fov: f32,
        /// Maximum range, m.
        pub max_range: f32,
        /// Ranges, m.
        pub ranges: Ranges,
    }
}

runtime_core::message! {
    /// A joystick command: a steering class and a speed. From the driver in demonstrations,
    /// from the policy in lap tests.
    pub struct Joystick = "ground_robot.Joystick" {
        pub header: Header,
        /// Steering class (`steering::STRAIGHT` straight ahead).
        pub class: u64,
        /// Speed, m/s (0: stop).
        pub speed: f64,
    }
}

runtime_core::message! {
    /// One demonstration step: the scan and the class the driver commanded at it.
    pub struct Demo = "ground_robot.Demo" {
        pub header: Header,
        /// Which track.
        pub track: u32,
        /// Which drive of the track.
        pub run: u32,
        /// The driver's class.
        pub class: u32,
        /// Ranges in use.
        pub beams: u32,
        /// Maximum range, m.
        pub max_range: f32,
        /// Scan number this episode.
        pub seq: u32,
        /// Ranges, m.
        pub ranges: Ranges,
    }
}

runtime_core::message! {
    /// One training job: every method on one track's drives.
    pub struct TrainRequest = "ground_robot.TrainRequest" {
        pub header: Header,
        /// Request number (from 1).
        pub request: u64,
        /// Which track.
        pub track: u64,
        /// Drives `0..train_runs` train.
        pub train_runs: u64,
        /// Drives `train_runs..train_runs + test_runs` test.
        pub test_runs: u64,
        /// Seed of the job's draws.
        pub seed: u64,
    }
}

/// The methods of the paper's tables, in its order ([`TrainResult::method`]).
pub const METHODS: [&str; 8] = [
    "Proposed Method",
    "ConvNet Only",
    "LSTM Only",
    "KNN",
    "SVM",
    "Decision Tree",
    "AdaBoost",
    "Gaussian Process",
];

runtime_core::message! {
    /// One method's scores on one track. Wall times are logged, not sent: a deterministic
    /// run's trace must not depend on the machine.
    pub struct TrainResult = "ground_robot.TrainResult" {
        pub header: Header,
        /// The request.
        pub request: u64,
        /// Which track.
        pub track: u64,
        /// Index into [`METHODS`].
        pub method: u64,
        /// 1 if the method was trained and scored.
        pub ok: u64,
        /// Training set: accuracy and RMSE in class units.
        pub train: [f64; 2],
        /// Test set: accuracy and RMSE in class units.
        pub test: [f64; 2],
        /// Scans in the training and test sets.
        pub scans: [u64; 2],
        /// Training scans the method actually fitted (after any cap).
        pub fitted: u64,
        /// The policy file's version (the proposed method; 0 otherwise).
        pub version: u64,
    }
}

runtime_core::message! {
    /// The policy actor's state.
    pub struct PolicyStatus = "ground_robot.PolicyStatus" {
        pub header: Header,
        /// Version of the policy in use (0: none yet).
        pub version: u64,
        /// Policy files refused so far.
        pub refused: u64,
        /// Decisions taken.
        pub decisions: u64,
        /// Scans refused (wrong length, ranges not distances); the car was stopped.
        pub refused_scans: u64,
    }
}
