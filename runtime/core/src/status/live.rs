//! Per-actor counters that a running process updates and `runtime status` reads.
//!
//! Everything a tick touches is a relaxed atomic (no lock, no allocation): a realtime actor
//! pays two clock reads and a few `fetch_add`s per tick. Tick times go into a log-linear
//! histogram (32 buckets per octave, so a percentile is within 3.2 % of the true value), from
//! which the status publisher reads p50 and p99. The last error message is the one thing
//! behind a lock, and it is only taken on an error, with `try_lock`, so a tick never waits for
//! the reader.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// Sub-buckets per power of two.
const SUB_BITS: u32 = 5;
const SUB: u64 = 1 << SUB_BITS;
/// Enough buckets for every `u64` nanosecond count.
const BUCKETS: usize = (64 << SUB_BITS) as usize;

/// The bucket of a duration of `ns` nanoseconds (exact below 32 ns, then 32 per octave).
fn bucket(ns: u64) -> usize {
    if ns < SUB {
        return ns as usize;
    }
    let octave = 63 - ns.leading_zeros();
    let mantissa = (ns >> (octave - SUB_BITS)) & (SUB - 1);
    (((u64::from(octave - SUB_BITS) + 1) << SUB_BITS) | mantissa) as usize
}

/// The smallest and one past the largest nanosecond count of bucket `i`.
fn bucket_bounds(i: usize) -> (u64, u64) {
    let i = i as u64;
    if i < SUB {
        return (i, i + 1);
    }
    let octave = (i >> SUB_BITS) + u64::from(SUB_BITS) - 1;
    let mantissa = i & (SUB - 1);
    let width = 1u64 << (octave - u64::from(SUB_BITS));
    let low = (SUB | mantissa) << (octave - u64::from(SUB_BITS));
    (low, low.saturating_add(width))
}

/// Tick durations, counted in log-linear buckets.
pub struct TickHistogram {
    counts: Box<[AtomicU64]>,
    max_ns: AtomicU64,
}

impl Default for TickHistogram {
    fn default() -> Self {
        Self {
            counts: (0..BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            max_ns: AtomicU64::new(0),
        }
    }
}

impl TickHistogram {
    /// Counts one tick of `d`.
    pub fn record(&self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.counts[bucket(ns)].fetch_add(1, Ordering::Relaxed);
        self.max_ns.fetch_max(ns, Ordering::Relaxed);
    }

    /// The longest tick so far.
    pub fn max(&self) -> Duration {
        Duration::from_nanos(self.max_ns.load(Ordering::Relaxed))
    }

    /// The `q`-quantile (0 < q ≤ 1) of the ticks so far: the upper edge of the bucket it falls
    /// in, never more than the longest tick. `None` before the first tick.
    pub fn quantile(&self, q: f64) -> Option<Duration> {
        let counts: Vec<u64> = self
            .counts
            .iter()
            .map(|c| c.load(Ordering::Relaxed))
            .collect();
        let total: u64 = counts.iter().sum();
        if total == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let (_, high) = bucket_bounds(i);
                let max = self.max_ns.load(Ordering::Relaxed);
                return Some(Duration::from_nanos((high - 1).min(max)));
            }
        }
        Some(self.max())
    }
}

/// The last error an actor reported, and when.
#[derive(Clone, Debug)]
pub struct LastError {
    /// What went wrong.
    pub message: String,
    /// When (on this process's monotonic clock).
    pub at: Instant,
}

/// The longest progress line an actor's status carries, in characters.
pub const PROGRESS_CHARS: usize = 160;

/// One actor's live counters; see the module docs.
pub struct ActorLive {
    ticks: AtomicU64,
    errors: AtomicU64,
    overruns: AtomicU64,
    deadline_misses: AtomicU64,
    swaps: AtomicU64,
    refused: AtomicU64,
    disabled: AtomicBool,
    ticks_timed: TickHistogram,
    wakeups: TickHistogram,
    drops: Mutex<Vec<Arc<AtomicU64>>>,
    last_error: Mutex<Option<LastError>>,
    models: Mutex<BTreeMap<String, u64>>,
    progress: Mutex<Option<String>>,
}

impl Default for ActorLive {
    fn default() -> Self {
        Self {
            ticks: AtomicU64::new(0),
            errors: AtomicU64::new(0),
            overruns: AtomicU64::new(0),
            deadline_misses: AtomicU64::new(0),
            swaps: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            disabled: AtomicBool::new(false),
            ticks_timed: TickHistogram::default(),
            wakeups: TickHistogram::default(),
            drops: Mutex::new(Vec::new()),
            last_error: Mutex::new(None),
            models: Mutex::new(BTreeMap::new()),
            progress: Mutex::new(None),
        }
    }
}

/// A plain copy of an [`ActorLive`] at one moment.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Counters {
    /// Ticks completed.
    pub ticks: u64,
    /// Ticks that returned an error.
    pub errors: u64,
    /// Periods skipped because the actor fell more than a period behind.
    pub overruns: u64,
    /// Ticks of a periodic actor that ended after the next period had begun.
    pub deadline_misses: u64,
    /// Messages its queue inputs dropped because they were full.
    pub queue_drops: u64,
    /// Models or weights it swapped in.
    pub swaps: u64,
    /// Offers (weights, models) it refused.
    pub refused: u64,
    /// Whether a panic disabled it.
    pub disabled: bool,
}

impl ActorLive {
    pub(crate) fn tick_done(&self, took: Duration) {
        self.ticks.fetch_add(1, Ordering::Relaxed);
        self.ticks_timed.record(took);
    }
    pub(crate) fn tick_failed(&self, message: &dyn std::fmt::Display) {
        self.errors.fetch_add(1, Ordering::Relaxed);
        self.set_error(message);
    }
    /// How late a periodic thread woke after its deadline.
    pub(crate) fn woke_late(&self, by: Duration) {
        self.wakeups.record(by);
    }
    pub(crate) fn add_overruns(&self, n: u64) {
        self.overruns.fetch_add(n, Ordering::Relaxed);
    }
    pub(crate) fn deadline_missed(&self) {
        self.deadline_misses.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn disable(&self, why: &str) {
        self.disabled.store(true, Ordering::Relaxed);
        self.set_error(&why);
    }
    /// Counts a model or weights swap.
    pub fn swapped(&self) {
        self.swaps.fetch_add(1, Ordering::Relaxed);
    }
    /// Counts a refused offer and keeps `reason` as the last error.
    pub fn refused(&self, reason: &dyn std::fmt::Display) {
        self.refused.fetch_add(1, Ordering::Relaxed);
        self.set_error(reason);
    }

    /// Keeps `message` as the last error, unless the status reader holds the lock right now.
    fn set_error(&self, message: &dyn std::fmt::Display) {
        if let Ok(mut last) = self.last_error.try_lock() {
            *last = Some(LastError {
                message: message.to_string(),
                at: Instant::now(),
            });
        }
    }

    /// A counter for one queue input's drops (the input stores its receiver's count there).
    pub(crate) fn drop_gauge(&self) -> Arc<AtomicU64> {
        let gauge = Arc::new(AtomicU64::new(0));
        self.drops
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(Arc::clone(&gauge));
        gauge
    }

    /// The counters now.
    pub fn counters(&self) -> Counters {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Counters {
            ticks: load(&self.ticks),
            errors: load(&self.errors),
            overruns: load(&self.overruns),
            deadline_misses: load(&self.deadline_misses),
            queue_drops: self
                .drops
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .iter()
                .map(|g| load(g))
                .sum(),
            swaps: load(&self.swaps),
            refused: load(&self.refused),
            disabled: self.disabled.load(Ordering::Relaxed),
        }
    }

    /// Wake-up latencies so far (periodic thread actors: wake time minus deadline).
    pub fn wakeups(&self) -> &TickHistogram {
        &self.wakeups
    }

    /// Shows that the actor runs `version` of `model` (not for realtime threads: it locks).
    pub fn set_model_version(&self, model: &str, version: u64) {
        let mut m = self.models.lock().unwrap_or_else(PoisonError::into_inner);
        match m.get_mut(model) {
            Some(v) => *v = version,
            None => {
                m.insert(model.to_owned(), version);
            }
        }
    }

    /// The model versions the actor runs.
    pub fn model_versions(&self) -> BTreeMap<String, u64> {
        self.models
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Shows what a long-running actor is doing, in a line (`update 120/2930, rolling error
    /// 31.0 mm`); not for realtime threads: it locks. Longer text is cut at
    /// [`PROGRESS_CHARS`] characters.
    pub fn set_progress(&self, text: &str) {
        let text: String = text.chars().take(PROGRESS_CHARS).collect();
        *self.progress.lock().unwrap_or_else(PoisonError::into_inner) = Some(text);
    }

    /// The actor's last progress line, if it set one.
    pub fn progress(&self) -> Option<String> {
        self.progress
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Tick durations so far (wall clock).
    pub fn tick_times(&self) -> &TickHistogram {
        &self.ticks_timed
    }

    /// The last error reported, if any.
    pub fn last_error(&self) -> Option<LastError> {
        self.last_error
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotonic_and_cover_their_values() {
        let mut last = 0;
        for ns in (0..5000u64).chain([1 << 20, (1 << 20) + 1, u64::MAX / 3, u64::MAX]) {
            let b = bucket(ns);
            assert!(b >= last || ns >= 1 << 20, "bucket of {ns} went down");
            last = b;
            let (low, high) = bucket_bounds(b);
            assert!(
                low <= ns && (ns < high || high == u64::MAX),
                "{ns} outside bucket {b} [{low}, {high})"
            );
        }
        assert!(bucket(u64::MAX) < BUCKETS);
    }

    #[test]
    fn quantiles_are_within_an_eighth_and_never_above_the_max() {
        let h = TickHistogram::default();
        assert_eq!(h.quantile(0.5), None);
        // 1..=1000 µs, one tick each: p50 ≈ 500 µs, p99 ≈ 990 µs.
        for us in 1..=1000u64 {
            h.record(Duration::from_micros(us));
        }
        let p50 = h.quantile(0.5).expect("ticks").as_secs_f64() * 1e6;
        let p99 = h.quantile(0.99).expect("ticks").as_secs_f64() * 1e6;
        assert!((500.0..=500.0 * 1.125).contains(&p50), "p50 {p50}");
        assert!((990.0..=1000.0).contains(&p99), "p99 {p99}");
        assert_eq!(h.quantile(1.0), Some(Duration::from_micros(1000)));
        assert_eq!(h.max(), Duration::from_micros(1000));
    }

    #[test]
    fn counters_sum_the_drop_gauges_and_keep_the_last_error() {
        let live = ActorLive::default();
        let (a, b) = (live.drop_gauge(), live.drop_gauge());
        a.store(3, Ordering::Relaxed);
        b.store(4, Ordering::Relaxed);
        live.tick_done(Duration::from_micros(5));
        live.tick_failed(&"first");
        live.refused(&"version 3 is not newer than 4");
        live.swapped();
        let c = live.counters();
        assert_eq!(
            (c.ticks, c.errors, c.queue_drops, c.swaps, c.refused),
            (1, 1, 7, 1, 1)
        );
        assert_eq!(
            live.last_error().expect("an error").message,
            "version 3 is not newer than 4"
        );
    }
}
