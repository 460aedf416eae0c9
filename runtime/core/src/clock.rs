//! Time as actors see it: nanoseconds since the start of the run, on the wall or simulated.
//!
//! Actors never call the OS clock: they ask their [`Context`](crate::Context), which reads one of
//! these. That single rule is what lets the deterministic executor replay a run bit for bit.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A point in a run: nanoseconds since its start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Time(pub u64);

impl Time {
    /// The start of the run.
    pub const ZERO: Time = Time(0);

    /// Seconds since the start, as a float.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// Nanoseconds since the start.
    pub fn as_nanos(self) -> u64 {
        self.0
    }

    /// Time elapsed since `earlier` (zero if `earlier` is later).
    pub fn since(self, earlier: Time) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    /// This time plus `d`.
    pub fn after(self, d: Duration) -> Time {
        Time(
            self.0
                .saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)),
        )
    }
}

/// The clock of one run.
#[derive(Clone, Debug)]
pub enum Clock {
    /// The monotonic wall clock, counted from `start`.
    Wall {
        /// When the run started.
        start: Instant,
    },
    /// Simulated time, advanced only by the deterministic executor.
    Sim(Arc<AtomicU64>),
}

impl Clock {
    /// A wall clock starting now.
    pub fn wall() -> Self {
        Clock::Wall {
            start: Instant::now(),
        }
    }

    /// A simulated clock at zero.
    pub fn sim() -> Self {
        Clock::Sim(Arc::new(AtomicU64::new(0)))
    }

    /// The current time.
    pub fn now(&self) -> Time {
        match self {
            Clock::Wall { start } => {
                Time(u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX))
            }
            Clock::Sim(t) => Time(t.load(Ordering::Acquire)),
        }
    }

    /// Moves simulated time to `t` (no effect on a wall clock). The deterministic executor does
    /// this; tests of a single actor may too.
    pub fn set(&self, t: Time) {
        if let Clock::Sim(now) = self {
            now.store(t.0, Ordering::Release);
        }
    }

    /// The instant the run started (wall clock; for a simulated clock, the current instant).
    pub(crate) fn start_instant(&self) -> Instant {
        match self {
            Clock::Wall { start } => *start,
            Clock::Sim(_) => Instant::now(),
        }
    }

    /// Whether this is simulated time.
    pub fn is_sim(&self) -> bool {
        matches!(self, Clock::Sim(_))
    }
}
