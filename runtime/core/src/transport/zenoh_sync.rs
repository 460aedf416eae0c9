//! What a deterministic (lockstep) run needs from the zenoh transport.
//!
//! Delivery over a network is asynchronous, so a lockstep coordinator makes it a barrier: each
//! node reports how many samples it published per topic ([`Zenoh::sent_by_topic`]), and before
//! a node's next step the coordinator says how many samples its imported topics must have
//! brought; the node waits for them ([`Zenoh::wait_received`]). Wake-ups of inputs fed from
//! zenoh are deferred and fired in a fixed order at the node's barrier
//! ([`Zenoh::poll_wakes`]), never in the order packets happened to arrive. And before a run
//! starts, every publisher waits until the subscribers on other hosts are known to it
//! ([`Zenoh::wait_routed`]), so that no first message goes nowhere.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::{Duration, Instant};

use zenoh::Wait;

use super::{Zenoh, lock};
use crate::transport::{TopicKey, Wake};

type Publisher = zenoh::pubsub::Publisher<'static>;

/// Counters and hooks kept for lockstep runs.
#[derive(Default)]
pub(super) struct SyncState {
    sent: Mutex<HashMap<TopicKey, Arc<AtomicU64>>>,
    received: Mutex<HashMap<TopicKey, Arc<AtomicU64>>>,
    publishers: Mutex<Vec<(TopicKey, Weak<Publisher>)>>,
    deferred: Mutex<Vec<Arc<Deferred>>>,
    polled: AtomicBool,
}

/// A wake-up held until the next [`Zenoh::poll_wakes`].
struct Deferred {
    fired: AtomicBool,
    wake: Arc<dyn Wake>,
}

impl Wake for Deferred {
    fn wake(&self) {
        self.fired.store(true, Ordering::Release);
    }
}

impl SyncState {
    /// The received counter of `key` for the first hub of that topic (`None` for a second
    /// hub, so that each sample counts once).
    pub(super) fn received_counter(&self, key: &TopicKey) -> Option<Arc<AtomicU64>> {
        let mut map = lock(&self.received);
        if map.contains_key(key) {
            return None;
        }
        let counter = Arc::new(AtomicU64::new(0));
        map.insert(key.clone(), Arc::clone(&counter));
        Some(counter)
    }

    /// Registers a publisher of `key` and returns its topic's sent counter.
    pub(super) fn register_publisher(
        &self,
        key: &TopicKey,
        publisher: &Arc<Publisher>,
    ) -> Arc<AtomicU64> {
        lock(&self.publishers).push((key.clone(), Arc::downgrade(publisher)));
        Arc::clone(lock(&self.sent).entry(key.clone()).or_default())
    }

    /// In polled mode, `wake` deferred until [`Zenoh::poll_wakes`].
    pub(super) fn wrap_wake(&self, wake: Option<Arc<dyn Wake>>) -> Option<Arc<dyn Wake>> {
        let wake = wake?;
        if !self.polled.load(Ordering::Relaxed) {
            return Some(wake);
        }
        let deferred = Arc::new(Deferred {
            fired: AtomicBool::new(false),
            wake,
        });
        lock(&self.deferred).push(Arc::clone(&deferred));
        Some(deferred)
    }
}

impl Zenoh {
    /// Defers wake-ups of inputs opened from now on to [`Zenoh::poll_wakes`] (lockstep runs).
    pub fn polled(self) -> Self {
        self.inner.sync.polled.store(true, Ordering::Relaxed);
        self
    }

    /// Whether wake-ups are deferred (a lockstep run).
    pub fn is_polled(&self) -> bool {
        self.inner.sync.polled.load(Ordering::Relaxed)
    }

    /// Fires the deferred wake-ups, in the order the inputs were opened.
    pub fn poll_wakes(&self) {
        for d in lock(&self.inner.sync.deferred).iter() {
            if d.fired.swap(false, Ordering::AcqRel) {
                d.wake.wake();
            }
        }
    }

    /// Samples published so far.
    pub fn sent(&self) -> u64 {
        lock(&self.inner.sync.sent)
            .values()
            .map(|n| n.load(Ordering::Acquire))
            .sum()
    }

    /// Samples published so far, per topic.
    pub fn sent_by_topic(&self) -> Vec<(TopicKey, u64)> {
        let mut out: Vec<(TopicKey, u64)> = lock(&self.inner.sync.sent)
            .iter()
            .map(|(k, n)| (k.clone(), n.load(Ordering::Acquire)))
            .collect();
        out.sort();
        out
    }

    /// Samples received so far over every imported topic (each counted once).
    pub fn received_total(&self) -> u64 {
        lock(&self.inner.sync.received)
            .values()
            .map(|n| n.load(Ordering::Acquire))
            .sum()
    }

    /// Waits until `count` samples were received in all (see [`Zenoh::received_total`]);
    /// `false` if `timeout` passed first.
    pub fn wait_received(&self, count: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut spins = 0u32;
        while self.received_total() < count {
            if Instant::now() > deadline {
                return false;
            }
            spins += 1;
            if spins < 100 {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(50));
            }
        }
        true
    }

    /// Waits until every publisher has a subscriber somewhere; returns the topics still
    /// without one when `timeout` passes.
    pub fn wait_routed(&self, timeout: Duration) -> Result<(), Vec<TopicKey>> {
        let deadline = Instant::now() + timeout;
        loop {
            let missing: Vec<TopicKey> = lock(&self.inner.sync.publishers)
                .iter()
                .filter_map(|(key, p)| {
                    let p = p.upgrade()?;
                    let matching = p.matching_status().wait().is_ok_and(|m| m.matching());
                    (!matching).then(|| key.clone())
                })
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(missing);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}
