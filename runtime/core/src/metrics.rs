//! Wall-clock measurements for reports (compute time of a plan, of an inference).
//!
//! They are kept apart from messages on purpose: a measured duration differs from run to run, so
//! it must never be published, or a deterministic run's trace digest would change. Actors record
//! into the run's [`Metrics`] through [`Context::metrics`](crate::Context::metrics); reports read
//! them after (or during) the run. Recording takes a lock: not for realtime ticks. In a run split
//! over processes in lockstep, each process's records are passed to the others, so every process
//! sees the run's metrics.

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
    /// Records to pass to the other processes of a run split over several.
    journal: Mutex<Option<Vec<(String, f64)>>>,
}

impl Metrics {
    /// Adds `value` to the summary named `name`.
    pub fn record(&self, name: &str, value: f64) {
        if let Some(journal) = self
            .journal
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_mut()
        {
            journal.push((name.to_owned(), value));
        }
        self.record_remote(name, value);
    }

    /// Starts keeping what is recorded here for [`take_journal`](Self::take_journal).
    pub fn enable_journal(&self) {
        *self.journal.lock().unwrap_or_else(PoisonError::into_inner) = Some(Vec::new());
    }

    /// What was recorded here since the last call (empty unless the journal is enabled).
    pub fn take_journal(&self) -> Vec<(String, f64)> {
        self.journal
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_mut()
            .map(std::mem::take)
            .unwrap_or_default()
    }

    /// Adds a value recorded in another process of the run (not journaled again).
    pub fn record_remote(&self, name: &str, value: f64) {
        let mut values = self.values.lock().unwrap_or_else(PoisonError::into_inner);
        // Allocate the key only the first time a name is seen.
        if !values.contains_key(name) {
            let empty = Summary {
                min: f64::INFINITY,
                max: f64::NEG_INFINITY,
                ..Default::default()
            };
            values.insert(name.to_owned(), empty);
        }
        let Some(s) = values.get_mut(name) else {
            return;
        };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summaries_count_sum_and_bound() {
        let m = Metrics::default();
        assert_eq!(m.get("plan"), None);
        for v in [3.0, 1.0, 2.0] {
            m.record("plan", v);
        }
        let s = m.get("plan").expect("recorded");
        assert_eq!(
            (s.count, s.sum, s.min, s.max, s.mean()),
            (3, 6.0, 1.0, 3.0, 2.0)
        );
        assert_eq!(m.all().len(), 1);
    }
}
