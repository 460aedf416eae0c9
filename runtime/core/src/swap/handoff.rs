//! The lock-free hand-off between the loader thread and the realtime thread.
//!
//! Per model slot one pointer holds the model the loader has accepted and the realtime thread has
//! not yet taken. The realtime thread takes it with one atomic `swap` at a tick boundary, so it
//! sees either the whole new model or none of it — never a half-written one. Models it no longer
//! needs go back through a bounded queue, and the loader thread frees them: a large model's
//! `free` (an `munmap`) never runs on the realtime thread. Notes (what happened, as plain numbers)
//! travel both ways through bounded queues; nothing here allocates on the realtime side.

use std::ptr;
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, Ordering};
use std::time::Instant;

use crossbeam_queue::ArrayQueue;

/// Models waiting to be freed, at most (the loader frees them within a millisecond or so).
const RETIRED: usize = 32;
/// Notes in flight each way, at most (older ones are dropped and counted).
const NOTES: usize = 64;

/// A model with what the swap protocol needs to know about it.
pub(crate) struct Staged<M> {
    pub model: M,
    pub version: u64,
    /// When the loader accepted it (for the swap's latency).
    pub accepted: Instant,
    /// [`Handoff::boundaries`] when it was staged (set by [`Handoff::stage`]).
    pub boundary: u64,
}

/// What happened, in numbers (see [`SwapEvent`](super::SwapEvent) for the kinds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Note {
    pub kind: u64,
    pub slot: usize,
    pub version: u64,
    pub previous: u64,
    pub reason: u64,
    pub difference: f64,
    pub latency_ns: u64,
    /// Tick boundaries from staging to the swap (see [`SwapEvent`](super::SwapEvent)).
    pub boundaries: u64,
}

/// Shared between the loader thread and the realtime thread.
pub(crate) struct Handoff<M> {
    pending: Vec<AtomicPtr<Staged<M>>>,
    rollback: Vec<AtomicBool>,
    retired: ArrayQueue<Box<Staged<M>>>,
    /// Loader → realtime thread (refusals to publish as events).
    pub to_rt: ArrayQueue<Note>,
    /// Realtime thread → loader (swaps and rollbacks to log and show).
    pub from_rt: ArrayQueue<Note>,
    /// Notes dropped because a queue was full.
    pub notes_lost: AtomicU64,
    /// Models freed on the realtime thread because the retired queue was full.
    pub freed_on_rt: AtomicU64,
    /// Asks the loader thread to end.
    pub stop: AtomicBool,
    /// Tick boundaries the realtime thread has begun.
    pub boundaries: AtomicU64,
}

impl<M> Handoff<M> {
    pub fn new(slots: usize) -> Self {
        Self {
            pending: (0..slots)
                .map(|_| AtomicPtr::new(ptr::null_mut()))
                .collect(),
            rollback: (0..slots).map(|_| AtomicBool::new(false)).collect(),
            retired: ArrayQueue::new(RETIRED),
            to_rt: ArrayQueue::new(NOTES),
            from_rt: ArrayQueue::new(NOTES),
            notes_lost: AtomicU64::new(0),
            freed_on_rt: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            boundaries: AtomicU64::new(0),
        }
    }

    /// Loader side: makes `model` the next one for `slot`; returns the one it supersedes, if
    /// the realtime thread had not taken it yet.
    pub fn stage(&self, slot: usize, mut model: Box<Staged<M>>) -> Option<Box<Staged<M>>> {
        // Read before publishing: a boundary that begins in between (nanoseconds) counts
        // this model as having waited one boundary more than it did.
        model.boundary = self.boundaries.load(Ordering::Acquire);
        let old = self.pending[slot].swap(Box::into_raw(model), Ordering::AcqRel);
        // SAFETY: every non-null pointer in `pending` came from `Box::into_raw` and is owned by
        // the slot; the swap moved its ownership to us.
        (!old.is_null()).then(|| unsafe { Box::from_raw(old) })
    }

    /// Realtime side: the model staged for `slot`, if any (one atomic swap).
    pub fn take(&self, slot: usize) -> Option<Box<Staged<M>>> {
        let p = self.pending[slot].swap(ptr::null_mut(), Ordering::AcqRel);
        // SAFETY: as in `stage`.
        (!p.is_null()).then(|| unsafe { Box::from_raw(p) })
    }

    /// Asks the realtime thread to return `slot` to its previous model.
    pub fn request_rollback(&self, slot: usize) {
        self.rollback[slot].store(true, Ordering::Release);
    }

    /// Realtime side: whether a rollback of `slot` was asked for (and clears the request).
    pub fn rollback_requested(&self, slot: usize) -> bool {
        self.rollback[slot].load(Ordering::Relaxed)
            && self.rollback[slot].swap(false, Ordering::AcqRel)
    }

    /// Realtime side: hands a model back for the loader to free.
    pub fn retire(&self, model: Box<Staged<M>>) {
        if let Err(model) = self.retired.push(model) {
            self.freed_on_rt.fetch_add(1, Ordering::Relaxed);
            drop(model);
        }
    }

    /// Loader side: frees what the realtime thread handed back; returns how many.
    pub fn free_retired(&self) -> usize {
        let mut n = 0;
        while let Some(m) = self.retired.pop() {
            drop(m);
            n += 1;
        }
        n
    }

    /// Sends a note, counting it if the queue is full.
    pub fn note(&self, queue: &ArrayQueue<Note>, note: Note) {
        if queue.push(note).is_err() {
            self.notes_lost.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl<M> Drop for Handoff<M> {
    fn drop(&mut self) {
        for slot in 0..self.pending.len() {
            drop(self.take(slot));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    /// A model whose every word is its version: a torn read shows as mixed words.
    struct Probe([u64; 256]);

    #[test]
    fn thousands_of_swaps_never_show_a_torn_model() {
        const SWAPS: u64 = 20_000;
        let h: Arc<Handoff<Probe>> = Arc::new(Handoff::new(1));
        let loader = {
            let h = Arc::clone(&h);
            std::thread::spawn(move || {
                let mut superseded = 0u64;
                for v in 1..=SWAPS {
                    let staged = Box::new(Staged {
                        model: Probe([v; 256]),
                        version: v,
                        accepted: Instant::now(),
                        boundary: 0,
                    });
                    if h.stage(0, staged).is_some() {
                        superseded += 1;
                    }
                    h.free_retired();
                    if v % 64 == 0 {
                        std::thread::yield_now();
                    }
                }
                superseded
            })
        };
        let mut current: Option<Box<Staged<Probe>>> = None;
        let (mut taken, mut ticks) = (0u64, 0u64);
        loop {
            ticks += 1;
            if let Some(new) = h.take(0) {
                let v = new.version;
                assert!(new.model.0.iter().all(|&w| w == v), "torn model {v}");
                if let Some(old) = &current {
                    assert!(
                        v > old.version,
                        "versions go forward: {} then {v}",
                        old.version
                    );
                }
                if let Some(old) = current.replace(new) {
                    h.retire(old);
                }
                taken += 1;
            }
            // The "tick": read the whole model.
            if let Some(m) = &current {
                let first = m.model.0[0];
                assert!(m.model.0.iter().all(|&w| w == first));
            }
            if current.as_ref().is_some_and(|m| m.version == SWAPS) {
                break;
            }
            assert!(ticks < 100_000_000, "the last version never arrived");
        }
        let superseded = loader.join().expect("loader");
        assert_eq!(
            taken + superseded,
            SWAPS,
            "every model is taken or superseded"
        );
        assert!(taken > 1, "several swaps were taken: {taken}");
        h.free_retired();
    }

    #[test]
    fn rollback_requests_are_taken_once() {
        let h: Handoff<u8> = Handoff::new(2);
        assert!(!h.rollback_requested(1));
        h.request_rollback(1);
        assert!(!h.rollback_requested(0));
        assert!(h.rollback_requested(1));
        assert!(!h.rollback_requested(1));
    }

    #[test]
    fn a_full_retired_queue_frees_on_the_caller_and_counts() {
        let h: Handoff<u8> = Handoff::new(1);
        for v in 0..(RETIRED as u64 + 3) {
            h.retire(Box::new(Staged {
                model: 0,
                version: v,
                accepted: Instant::now(),
                boundary: 0,
            }));
        }
        assert_eq!(h.freed_on_rt.load(Ordering::Relaxed), 3);
        assert_eq!(h.free_retired(), RETIRED);
    }
}
