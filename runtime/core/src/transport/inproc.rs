//! The in-process transport: topics in memory, shared by the actors of one process.
//!
//! Publishing is lock-free and allocation-free, so a realtime actor may publish:
//! - the latest value lives in a seqlock made of atomic words (messages are Pod, 8-byte
//!   aligned), written by the one publisher and read by any number of subscribers;
//! - each queue subscriber owns a bounded lock-free ring (`crossbeam_queue::ArrayQueue`),
//!   overwritten oldest-first when full;
//! - the subscriber list is an `ArcSwap`, read without locking; it changes only when a
//!   subscriber joins or leaves.
//!
//! Blobs use the same topic structure with a mutex-guarded latest slot: they never travel on a
//! realtime path.

use std::any::Any;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex, PoisonError};

use arc_swap::{ArcSwap, ArcSwapOption};
use crossbeam_queue::ArrayQueue;

use super::{InputMode, Receiver, Sender, Tap, TopicKey, Transport, TransportError, Wake};
use crate::message::{BLOB_TYPE_NAME, Blob, Message};

/// The in-process transport. Cloning shares the same topics.
#[derive(Clone, Default)]
pub struct InProcess {
    topics: Arc<Mutex<HashMap<TopicKey, TopicEntry>>>,
    tap: Option<Arc<dyn Tap>>,
}

struct TopicEntry {
    type_name: &'static str,
    topic: Arc<dyn Any + Send + Sync>,
}

impl InProcess {
    /// A transport with no topics yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A transport whose every publication is also shown to `tap`.
    pub fn with_tap(tap: Arc<dyn Tap>) -> Self {
        Self {
            topics: Arc::default(),
            tap: Some(tap),
        }
    }

    fn topic<T, C>(
        &self,
        key: &TopicKey,
        type_name: &'static str,
    ) -> Result<Arc<Topic<T, C>>, TransportError>
    where
        T: Clone + Send + Sync + 'static,
        C: LatestCell<T> + 'static,
    {
        let mut topics = self.topics.lock().unwrap_or_else(PoisonError::into_inner);
        let entry = topics.entry(key.clone()).or_insert_with(|| TopicEntry {
            type_name,
            topic: Arc::new(Topic::<T, C>::new(key.clone(), type_name, self.tap.clone())),
        });
        if entry.type_name != type_name {
            return Err(TransportError::TypeMismatch {
                key: key.to_string(),
                existing: entry.type_name,
                requested: type_name,
            });
        }
        Arc::clone(&entry.topic)
            .downcast::<Topic<T, C>>()
            .map_err(|_| TransportError::TypeMismatch {
                key: key.to_string(),
                existing: entry.type_name,
                requested: type_name,
            })
    }
}

impl Transport for InProcess {
    fn name(&self) -> &'static str {
        "in-process"
    }

    fn publisher<M: Message>(&self, key: &TopicKey) -> Result<Box<dyn Sender<M>>, TransportError> {
        let topic = self.topic::<M, SeqLockCell<M>>(key, M::TYPE_NAME)?;
        topic.claim_publisher()?;
        Ok(Box::new(TopicSender { topic }))
    }

    fn subscriber<M: Message>(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<M>>, TransportError> {
        let topic = self.topic::<M, SeqLockCell<M>>(key, M::TYPE_NAME)?;
        Ok(Box::new(Topic::subscribe(&topic, mode, wake)?))
    }

    fn blob_publisher(&self, key: &TopicKey) -> Result<Box<dyn Sender<Blob>>, TransportError> {
        let topic = self.topic::<Blob, MutexCell<Blob>>(key, BLOB_TYPE_NAME)?;
        topic.claim_publisher()?;
        Ok(Box::new(TopicSender { topic }))
    }

    fn blob_subscriber(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<Blob>>, TransportError> {
        let topic = self.topic::<Blob, MutexCell<Blob>>(key, BLOB_TYPE_NAME)?;
        Ok(Box::new(Topic::subscribe(&topic, mode, wake)?))
    }
}

/// A value a topic shares by reference (cheap to clone), for topics internal to a transport:
/// the zenoh hubs pass received samples through such topics undecoded.
pub(crate) trait SharedValue: Clone + Send + Sync + 'static {
    /// The value as bytes, for taps.
    fn with_bytes(&self, f: &mut dyn FnMut(&[u8]));
}

impl InProcess {
    /// The publisher of a topic of shared values named `type_name`.
    pub(crate) fn shared_publisher<T: SharedValue>(
        &self,
        key: &TopicKey,
        type_name: &'static str,
    ) -> Result<Box<dyn Sender<T>>, TransportError> {
        let topic = self.topic::<T, SwapCell<T>>(key, type_name)?;
        topic.claim_publisher()?;
        Ok(Box::new(TopicSender { topic }))
    }

    /// A subscriber of a topic of shared values named `type_name`.
    pub(crate) fn shared_subscriber<T: SharedValue>(
        &self,
        key: &TopicKey,
        type_name: &'static str,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<T>>, TransportError> {
        let topic = self.topic::<T, SwapCell<T>>(key, type_name)?;
        Ok(Box::new(Topic::subscribe(&topic, mode, wake)?))
    }
}

/// Where a topic keeps its latest value: written by one publisher, read by many.
trait LatestCell<T>: Send + Sync {
    fn new() -> Self;
    /// Stores `value` as publication number `count` (1, 2, ...).
    fn store(&self, value: &T);
    /// The latest value and its publication number, if any was stored.
    fn load(&self) -> Option<(u64, T)>;
    /// `value` as bytes for taps.
    fn with_bytes(value: &T, f: &mut dyn FnMut(&[u8]));
}

/// A seqlock over atomic words: sound for Pod messages, lock-free for writer and readers.
struct SeqLockCell<M> {
    /// Even: stable; odd: a write is in progress. `version / 2` = publications so far.
    version: AtomicU64,
    words: Box<[AtomicU64]>,
    _message: std::marker::PhantomData<M>,
}

impl<M: Message> LatestCell<M> for SeqLockCell<M> {
    fn new() -> Self {
        const {
            assert!(std::mem::align_of::<M>() >= 8 && std::mem::size_of::<M>().is_multiple_of(8));
        }
        let n = std::mem::size_of::<M>() / 8;
        Self {
            version: AtomicU64::new(0),
            words: (0..n).map(|_| AtomicU64::new(0)).collect(),
            _message: std::marker::PhantomData,
        }
    }

    fn store(&self, value: &M) {
        let words: &[u64] = bytemuck::cast_slice(std::slice::from_ref(value));
        let v = self.version.load(Ordering::Relaxed);
        self.version.store(v.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, word) in self.words.iter().zip(words) {
            slot.store(*word, Ordering::Relaxed);
        }
        self.version.store(v.wrapping_add(2), Ordering::Release);
    }

    fn load(&self) -> Option<(u64, M)> {
        let mut out = M::zeroed();
        loop {
            let before = self.version.load(Ordering::Acquire);
            if before == 0 {
                return None;
            }
            if before % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            {
                let words: &mut [u64] = bytemuck::cast_slice_mut(std::slice::from_mut(&mut out));
                for (word, slot) in words.iter_mut().zip(self.words.iter()) {
                    *word = slot.load(Ordering::Relaxed);
                }
            }
            fence(Ordering::Acquire);
            if self.version.load(Ordering::Relaxed) == before {
                return Some((before / 2, out));
            }
        }
    }

    fn with_bytes(value: &M, f: &mut dyn FnMut(&[u8])) {
        f(value.as_bytes());
    }
}

/// A mutex-guarded latest value, for blobs (never on a realtime path).
struct MutexCell<T> {
    slot: Mutex<Option<(u64, T)>>,
}

impl LatestCell<Blob> for MutexCell<Blob> {
    fn new() -> Self {
        Self {
            slot: Mutex::new(None),
        }
    }

    fn store(&self, value: &Blob) {
        let mut slot = self.slot.lock().unwrap_or_else(PoisonError::into_inner);
        let count = slot.as_ref().map_or(1, |(n, _)| n + 1);
        *slot = Some((count, value.clone()));
    }

    fn load(&self) -> Option<(u64, Blob)> {
        self.slot
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    fn with_bytes(value: &Blob, f: &mut dyn FnMut(&[u8])) {
        let mut bytes = Vec::with_capacity(value.format.len() + 1 + value.data.len());
        bytes.extend_from_slice(value.format.as_bytes());
        bytes.push(0);
        bytes.extend_from_slice(&value.data);
        f(&bytes);
    }
}

/// A latest value swapped in whole behind an `Arc`: lock-free and allocation-free for readers
/// (a clone of a shared value is a reference count); the writer allocates.
struct SwapCell<T> {
    slot: ArcSwapOption<(u64, T)>,
}

impl<T: SharedValue> LatestCell<T> for SwapCell<T> {
    fn new() -> Self {
        Self {
            slot: ArcSwapOption::empty(),
        }
    }

    fn store(&self, value: &T) {
        let count = self.slot.load().as_ref().map_or(1, |held| held.0 + 1);
        self.slot.store(Some(Arc::new((count, value.clone()))));
    }

    fn load(&self) -> Option<(u64, T)> {
        self.slot
            .load()
            .as_ref()
            .map(|held| (held.0, held.1.clone()))
    }

    fn with_bytes(value: &T, f: &mut dyn FnMut(&[u8])) {
        value.with_bytes(f);
    }
}

struct Topic<T, C> {
    key: TopicKey,
    type_name: &'static str,
    latest: C,
    subscribers: ArcSwap<Vec<Arc<Subscription<T>>>>,
    has_publisher: AtomicBool,
    tap: Option<Arc<dyn Tap>>,
}

struct Subscription<T> {
    queue: Option<ArrayQueue<T>>,
    dropped: AtomicU64,
    wake: Option<Arc<dyn Wake>>,
}

impl<T: Clone + Send + Sync + 'static, C: LatestCell<T>> Topic<T, C> {
    fn new(key: TopicKey, type_name: &'static str, tap: Option<Arc<dyn Tap>>) -> Self {
        Self {
            key,
            type_name,
            latest: C::new(),
            subscribers: ArcSwap::from_pointee(Vec::new()),
            has_publisher: AtomicBool::new(false),
            tap,
        }
    }

    fn claim_publisher(&self) -> Result<(), TransportError> {
        if self.has_publisher.swap(true, Ordering::AcqRel) {
            return Err(TransportError::DuplicatePublisher(self.key.to_string()));
        }
        Ok(())
    }

    fn publish(&self, value: &T) {
        self.latest.store(value);
        if let Some(tap) = &self.tap {
            C::with_bytes(value, &mut |bytes| {
                tap.published(&self.key, self.type_name, bytes)
            });
        }
        let subscribers = self.subscribers.load();
        for sub in subscribers.iter() {
            if let Some(queue) = &sub.queue
                && queue.force_push(value.clone()).is_some()
            {
                sub.dropped.fetch_add(1, Ordering::Relaxed);
            }
            if let Some(wake) = &sub.wake {
                wake.wake();
            }
        }
    }

    fn subscribe(
        topic: &Arc<Self>,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<TopicReceiver<T, C>, TransportError> {
        let queue = match mode {
            InputMode::Latest => None,
            InputMode::Queue(0) => return Err(TransportError::ZeroDepth),
            InputMode::Queue(depth) => Some(ArrayQueue::new(depth)),
        };
        let subscription = Arc::new(Subscription {
            queue,
            dropped: AtomicU64::new(0),
            wake,
        });
        topic.subscribers.rcu(|subs| {
            let mut subs = Vec::clone(subs);
            subs.push(Arc::clone(&subscription));
            subs
        });
        Ok(TopicReceiver {
            topic: Arc::clone(topic),
            subscription,
            seen: 0,
        })
    }
}

struct TopicSender<T, C> {
    topic: Arc<Topic<T, C>>,
}

impl<T: Clone + Send + Sync + 'static, C: LatestCell<T>> Sender<T> for TopicSender<T, C> {
    fn send(&mut self, msg: &T) -> Result<(), TransportError> {
        self.topic.publish(msg);
        Ok(())
    }
}

impl<T, C> Drop for TopicSender<T, C> {
    fn drop(&mut self) {
        self.topic.has_publisher.store(false, Ordering::Release);
    }
}

struct TopicReceiver<T, C> {
    topic: Arc<Topic<T, C>>,
    subscription: Arc<Subscription<T>>,
    /// Publication number of the last latest value returned.
    seen: u64,
}

impl<T: Clone + Send + Sync + 'static, C: LatestCell<T>> Receiver<T> for TopicReceiver<T, C> {
    fn try_recv(&mut self) -> Option<T> {
        match &self.subscription.queue {
            Some(queue) => queue.pop(),
            None => {
                let (count, value) = self.topic.latest.load()?;
                if count > self.seen {
                    self.seen = count;
                    Some(value)
                } else {
                    None
                }
            }
        }
    }

    fn dropped(&self) -> u64 {
        self.subscription.dropped.load(Ordering::Relaxed)
    }
}

impl<T, C> Drop for TopicReceiver<T, C> {
    fn drop(&mut self) {
        let me = &self.subscription;
        self.topic.subscribers.rcu(|subs| {
            subs.iter()
                .filter(|s| !Arc::ptr_eq(s, me))
                .cloned()
                .collect::<Vec<_>>()
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    crate::transport_conformance_tests!(InProcess::new());
}
