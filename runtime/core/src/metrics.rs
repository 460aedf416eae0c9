//! Wall-clock measurements for reports (compute time of a plan, of an inference).
//!
//! They are kept apart from messages on purpose: a measured duration differs from run to run, so
//! it must never be published, or a deterministic run's trace digest would change. Actors record
//! into the run's [`Metrics`] through [`Context::metrics`](crate::Context::metrics); reports read
//! them after (or during) the run. Recording takes a lock: not for realtime ticks.

use std::collections::BTreeMap;
use std::sync::{Mutex, PoisonError};

/// Count, sum and extremes of one measured quantity.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// Samples recorded.
    pub count: u64,
    /// Their sum.
    pub sum: f64,
    /// The smallest.
    pub min: f64,
    /// The largest.
    pub max: f64,
}

impl Summary {
    /// The mean (zero when empty).
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }
}

/// Named summaries, shared by the actors of a run.
#[derive(Debug, Default)]
pub struct Metrics {
    values: Mutex<BTreeMap<String, Summary>>,
}

impl Metrics {
    /// Adds `value` to the summary named `name`.
    pub fn record(&self, name: &str, value: f64) {
        let mut values = self.values.lock().unwrap_or_else(PoisonError::into_inner);
        let s = values.entry(name.to_owned()).or_insert(Summary {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            ..Default::default()
        });
        s.count += 1;
        s.sum += value;
        s.min = s.min.min(value);
        s.max = s.max.max(value);
    }

    /// The summary named `name`, if anything was recorded under it.
    pub fn get(&self, name: &str) -> Option<Summary> {
        self.values
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(name)
            .copied()
    }

    /// Every summary, by name.
    pub fn all(&self) -> BTreeMap<String, Summary> {
        self.values
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}
