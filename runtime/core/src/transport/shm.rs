//! The iceoryx2 transport: zero-copy shared memory between the processes of one host.
//!
//! Each topic is one iceoryx2 publish–subscribe service named `rt/<topology>/<actor>/<port>`
//! (see [`service_name`]) plus an event service of the same name for wake-ups. The payload is
//! the message struct itself (its `#[type_name]` is the iceoryx2 type name, so a process that
//! opens the topic with another type is refused); every sample carries an [`Envelope`] as its
//! iceoryx2 user header. The contract of [`super`] maps onto iceoryx2 like this:
//!
//! - **Publishing** loans a sample from the publisher's shared-memory pool, writes the message
//!   into it in place and sends its offset: no serialization, no copy through the kernel.
//!   `enable_safe_overflow` makes a full subscriber queue drop its oldest sample instead of
//!   blocking the publisher.
//! - **Latest value**: a subscriber buffer of one sample (overflow keeps the newest) and a
//!   publisher history of one, so that late joiners get the last value. Every send refreshes the
//!   publisher's connections; a housekeeping thread refreshes those of publishers that sent
//!   nothing for a round of [`HOUSEKEEPING`], so a late joiner gets the history even from a
//!   publisher that is quiet.
//! - **Queue(n)**: a subscriber buffer of `n`. Drops are counted from gaps in the envelope's
//!   per-publisher sequence; the history sample is filtered out by its publication time
//!   (`CLOCK_MONOTONIC`, shared by every process of the host).
//! - **Wake-ups**: the publisher notifies the topic's event service after each send. In
//!   [`WakeMode::Threads`] one thread per waking subscriber blocks on its listener (no
//!   polling); in [`WakeMode::Polled`] the deterministic executor collects the notifications at
//!   its barriers with [`Iceoryx2::poll_wakes`], in a fixed order.
//! - **Blobs** are `[u8]` slice services whose pool grows by powers of two, with the blob's
//!   format and header in a [`BlobEnvelope`].
//!
//! Subscribers read a fixed message where it lies in shared memory ([`Receiver::try_recv_with`];
//! an input copies it once into the value it holds across ticks), then release the sample at
//! once. A large blob
//! (≥ [`LEND_MIN_BYTES`]) is not copied: its sample is lent to the actor as [`Bytes`] until the
//! last clone is dropped, at most [`MAX_LENT`] per subscriber (beyond that, blobs are copied), so
//! an actor that keeps blobs never starves the publisher.
//!
//! Every service uses iceoryx2's plain `ipc` flavour, which takes no lock inside port
//! operations; ports are built on one thread and used on an actor's, which `Solo` makes sound.
//!
//! Resources of dead processes (killed with `kill -9`) are removed when a transport starts and
//! again when a topic cannot be opened, so leftovers in `/dev/shm` never break the next run.

use std::collections::HashMap;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    Builder as PubSubBuilder, PublishSubscribeOpenError,
    PublishSubscribeOpenOrCreateError as OpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::{InputMode, Receiver, Sender, Tap, TopicKey, Transport, TransportError, Wake};
use crate::message::{BLOB_TYPE_NAME, Blob, Bytes, Header, Message};

/// The iceoryx2 flavour of every service: plain `ipc`, with no lock inside any port operation
/// (see [`Solo`] for how its ports still move to actor threads).
type Svc = ipc::Service;

/// How often quiet publishers refresh their connections (late joiners get the last value).
pub const HOUSEKEEPING: Duration = Duration::from_millis(5);
/// Blobs at least this large are lent from shared memory instead of copied.
pub const LEND_MIN_BYTES: usize = 64 << 10;
/// Most blob samples one subscriber lends out at once (more are copied).
pub const MAX_LENT: usize = 4;
/// Longest blob format string carried in a [`BlobEnvelope`].
pub const MAX_FORMAT_LEN: usize = 64;

/// The iceoryx2 user header of every fixed-message sample.
///
/// Layout (C, little-endian on every supported host): `stamp_mono_ns: u64` (CLOCK_MONOTONIC at
/// publication), `seq: u64` (per publisher, from 1), `publisher: u64` (random per publisher
/// instance, so a restarted publisher is recognised), `origin_mono_ns: u64` (CLOCK_MONOTONIC of
/// that publisher's first message).
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("rt.Envelope")]
pub struct Envelope {
    /// CLOCK_MONOTONIC nanoseconds at publication.
    pub stamp_mono_ns: u64,
    /// Sequence number of this publisher instance, from 1.
    pub seq: u64,
    /// Random id of the publisher instance.
    pub publisher: u64,
    /// CLOCK_MONOTONIC nanoseconds of the publisher instance's first message.
    pub origin_mono_ns: u64,
}

/// The iceoryx2 user header of a blob sample: the [`Envelope`], the blob's [`Header`], and its
/// format as `format_len` UTF-8 bytes at the start of `format`.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[repr(C)]
#[type_name("rt.BlobEnvelope")]
pub struct BlobEnvelope {
    /// As for fixed messages.
    pub envelope: Envelope,
    /// The blob's header.
    pub header: Header,
    /// Length of the format string.
    pub format_len: u64,
    /// The format string, zero padded.
    pub format: [u8; MAX_FORMAT_LEN],
}

impl Default for BlobEnvelope {
    fn default() -> Self {
        Self {
            envelope: Envelope::default(),
            header: Header::default(),
            format_len: 0,
            format: [0; MAX_FORMAT_LEN],
        }
    }
}

/// The iceoryx2 service name of a topic: `rt/<topology>/<actor>/<port>`.
pub fn service_name(key: &TopicKey) -> String {
    format!("rt/{}/{}/{}", key.topology, key.actor, key.port)
}

/// How subscribers with a wake handle are woken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WakeMode {
    /// A thread per waking subscriber blocks on its iceoryx2 listener (wall clock).
    Threads,
    /// Notifications are collected by [`Iceoryx2::poll_wakes`] (deterministic lockstep).
    Polled,
}

/// Sizes a topic's service for its subscribers. Every process of a topology derives the same
/// plan from the same file, so whichever process creates the service sizes it for all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TopicPlan {
    /// Deepest queue of any subscriber.
    pub depth: usize,
    /// Subscribers the service must admit at once (a restarted process overlaps its
    /// predecessor until that one is cleaned up, so plans leave room).
    pub subscribers: usize,
}

impl Default for TopicPlan {
    fn default() -> Self {
        Self {
            depth: 16,
            subscribers: 16,
        }
    }
}

/// A polled subscriber's liveness token, listener, and the handle to wake when it was notified.
type PolledWake = (Weak<()>, Solo<Listener<Svc>>, Arc<dyn Wake>);

struct Inner {
    /// Opens the services; `Node` is `Send` but not `Sync`, hence the lock (taken only while
    /// opening ports).
    node: Mutex<Node<Svc>>,
    plans: HashMap<TopicKey, TopicPlan>,
    default_plan: TopicPlan,
    wake_mode: WakeMode,
    tap: Option<Arc<dyn Tap>>,
    publishers: Mutex<Vec<Weak<dyn Refresh>>>,
    polled: Mutex<Vec<PolledWake>>,
    sent: AtomicU64,
    stop: AtomicBool,
}

/// The iceoryx2 transport (cheap to clone; clones share one iceoryx2 node).
#[derive(Clone)]
pub struct Iceoryx2 {
    inner: Arc<Inner>,
}

/// Builds an [`Iceoryx2`] transport.
pub struct Iceoryx2Builder {
    name: String,
    plans: HashMap<TopicKey, TopicPlan>,
    default_plan: TopicPlan,
    wake_mode: WakeMode,
    tap: Option<Arc<dyn Tap>>,
}

impl Iceoryx2Builder {
    /// Sizes for topics without a plan of their own.
    pub fn default_plan(mut self, plan: TopicPlan) -> Self {
        self.default_plan = plan;
        self
    }
    /// Sizes per topic.
    pub fn plans(mut self, plans: HashMap<TopicKey, TopicPlan>) -> Self {
        self.plans = plans;
        self
    }
    /// How waking subscribers are woken.
    pub fn wake_mode(mut self, mode: WakeMode) -> Self {
        self.wake_mode = mode;
        self
    }
    /// Shows every publication through this transport to `tap`.
    pub fn tap(mut self, tap: Arc<dyn Tap>) -> Self {
        self.tap = Some(tap);
        self
    }
    /// Creates the iceoryx2 node, removes what dead processes left behind, and starts the
    /// housekeeping thread.
    pub fn build(self) -> Result<Iceoryx2, TransportError> {
        quiet_iceoryx2_logs();
        let backend = |e: &dyn std::fmt::Display| TransportError::Backend {
            key: format!("node {}", self.name),
            source: e.to_string().into(),
        };
        let node_name = NodeName::new(&self.name).map_err(|e| backend(&format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| backend(&format!("{e:?}")))?;
        node.try_cleanup_dead_nodes();
        let inner = Arc::new(Inner {
            node: Mutex::new(node),
            plans: self.plans,
            default_plan: self.default_plan,
            wake_mode: self.wake_mode,
            tap: self.tap,
            publishers: Mutex::new(Vec::new()),
            polled: Mutex::new(Vec::new()),
            sent: AtomicU64::new(0),
            stop: AtomicBool::new(false),
        });
        let weak = Arc::downgrade(&inner);
        std::thread::Builder::new()
            .name("iceoryx2-housekeeping".into())
            .spawn(move || housekeeping(weak))
            .map_err(|e| backend(&e))?;
        Ok(Iceoryx2 { inner })
    }
}

pub(crate) fn quiet_iceoryx2_logs() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

fn housekeeping(inner: Weak<Inner>) {
    loop {
        std::thread::sleep(HOUSEKEEPING);
        let Some(inner) = inner.upgrade() else { return };
        if inner.stop.load(Ordering::Relaxed) {
            return;
        }
        let mut list = lock(&inner.publishers);
        list.retain(|p| match p.upgrade() {
            Some(p) => {
                p.refresh();
                true
            }
            None => false,
        });
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn random_id() -> u64 {
    use rand::RngExt;
    rand::rng().random()
}

fn backend(key: &TopicKey, what: &str, e: impl Debug) -> TransportError {
    TransportError::Backend {
        key: key.to_string(),
        source: format!("{what}: {e:?}").into(),
    }
}

impl Iceoryx2 {
    /// A builder for a transport whose iceoryx2 node is called `name` (shown by iceoryx2's
    /// tools; for example `<topology>.<node>`).
    pub fn builder(name: &str) -> Iceoryx2Builder {
        Iceoryx2Builder {
            name: name.to_owned(),
            plans: HashMap::new(),
            default_plan: TopicPlan::default(),
            wake_mode: WakeMode::Threads,
            tap: None,
        }
    }

    /// Calls the wake handle of every polled subscriber that was notified since the last call,
    /// in the order the subscribers were opened. Only for [`WakeMode::Polled`].
    pub fn poll_wakes(&self) {
        let mut list = lock(&self.inner.polled);
        list.retain(|(alive, listener, wake)| {
            if alive.strong_count() == 0 {
                return false;
            }
            let mut notified = false;
            let _ = listener.0.try_wait(|_| notified = true);
            if notified {
                wake.wake();
            }
            true
        });
    }

    /// Messages and blobs sent through this transport so far.
    pub fn sent(&self) -> u64 {
        self.inner.sent.load(Ordering::Relaxed)
    }

    fn plan(&self, key: &TopicKey) -> TopicPlan {
        self.inner
            .plans
            .get(key)
            .copied()
            .unwrap_or(self.inner.default_plan)
    }

    fn service_name(key: &TopicKey) -> Result<ServiceName, TransportError> {
        ServiceName::new(&service_name(key)).map_err(|e| backend(key, "service name", e))
    }

    /// Opens (or creates) the publish–subscribe service of `key` for payload `P`; `open` is
    /// the builder's `open_or_create` (separate for sized payloads and slices).
    fn pubsub<P, H>(
        &self,
        node: &Node<Svc>,
        key: &TopicKey,
        requested: &'static str,
        blob: bool,
        open: impl Fn(PubSubBuilder<P, H, Svc>) -> Result<PubSubFactory<Svc, P, H>, OpenOrCreateError>,
    ) -> Result<PubSubFactory<Svc, P, H>, TransportError>
    where
        P: Debug + IceoryxSend + ?Sized + 'static,
        H: Debug + ZeroCopySend + 'static,
    {
        let plan = self.plan(key);
        let name = Self::service_name(key)?;
        let attempt = || {
            open(
                node.service_builder(&name)
                    .publish_subscribe::<P>()
                    .user_header::<H>()
                    .enable_safe_overflow(true)
                    .history_size(1)
                    .subscriber_max_buffer_size(plan.depth.max(1))
                    .subscriber_max_borrowed_samples(if blob { MAX_LENT + 1 } else { 1 })
                    .max_subscribers(plan.subscribers.max(1))
                    .max_publishers(1)
                    .max_nodes(plan.subscribers.max(1) + 2),
            )
        };
        let result = attempt().or_else(|_| {
            // A dead process may still hold the service: clean up and try once more.
            node.try_cleanup_dead_nodes();
            attempt()
        });
        result.map_err(|e| match e {
            OpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes,
            ) => TransportError::TypeMismatch {
                key: key.to_string(),
                existing: if blob {
                    "a fixed message type"
                } else {
                    "another type"
                },
                requested,
            },
            e => backend(key, "opening the service", e),
        })
    }

    /// The service of a fixed-message topic.
    fn message_service<M: Message>(
        &self,
        node: &Node<Svc>,
        key: &TopicKey,
    ) -> Result<PubSubFactory<Svc, M, Envelope>, TransportError> {
        self.pubsub::<M, Envelope>(node, key, M::TYPE_NAME, false, |b| b.open_or_create())
    }

    /// The service of a blob topic.
    fn blob_service(
        &self,
        node: &Node<Svc>,
        key: &TopicKey,
    ) -> Result<PubSubFactory<Svc, [u8], BlobEnvelope>, TransportError> {
        self.pubsub::<[u8], BlobEnvelope>(node, key, BLOB_TYPE_NAME, true, |b| b.open_or_create())
    }

    /// `publisher`, shared with the housekeeping thread, which refreshes it while it is quiet.
    fn shared<P, H>(&self, publisher: Publisher<Svc, P, H>) -> Arc<Shared<P, H>>
    where
        P: Debug + IceoryxSend + ?Sized + 'static,
        H: Debug + ZeroCopySend + 'static,
    {
        let shared = Arc::new(Shared::new(publisher));
        lock(&self.inner.publishers).push(Arc::downgrade(&shared) as Weak<dyn Refresh>);
        shared
    }

    fn event(&self, key: &TopicKey) -> Result<EventFactory, TransportError> {
        let name = Self::service_name(key)?;
        let plan = self.plan(key);
        let node = lock(&self.inner.node);
        let attempt = || {
            node.service_builder(&name)
                .event()
                .max_listeners(plan.subscribers.max(1) + 2)
                .max_notifiers(4)
                .max_nodes(plan.subscribers.max(1) + 4)
                .open_or_create()
        };
        attempt()
            .or_else(|_| {
                node.try_cleanup_dead_nodes();
                attempt()
            })
            .map_err(|e| backend(key, "opening the wake-up service", e))
    }

    fn listen(
        &self,
        key: &TopicKey,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Option<WakeGuard>, TransportError> {
        let Some(wake) = wake else { return Ok(None) };
        let listener = Solo(
            self.event(key)?
                .listener_builder()
                .create()
                .map_err(|e| backend(key, "creating the listener", e))?,
        );
        let alive = Arc::new(());
        let stop = Arc::new(AtomicBool::new(false));
        match self.inner.wake_mode {
            WakeMode::Polled => {
                lock(&self.inner.polled).push((Arc::downgrade(&alive), listener, wake));
            }
            WakeMode::Threads => {
                let s = Arc::clone(&stop);
                std::thread::Builder::new()
                    .name(format!("wake {}", key.port))
                    .spawn(move || {
                        let listener = listener;
                        while !s.load(Ordering::Relaxed) {
                            let mut notified = false;
                            let waited = listener
                                .0
                                .timed_wait(|_| notified = true, Duration::from_millis(100));
                            match waited {
                                Ok(_) if notified => wake.wake(),
                                Ok(_) => {}
                                Err(_) => std::thread::sleep(Duration::from_millis(10)),
                            }
                        }
                    })
                    .map_err(|e| backend(key, "starting the wake-up thread", e))?;
            }
        }
        Ok(Some(WakeGuard {
            _alive: alive,
            stop,
        }))
    }

    /// Creates a publisher; if the topic still has one, it may be a dead process's: clean up
    /// and try once more before calling it a duplicate.
    fn retry_publisher<T>(
        node: &Node<Svc>,
        key: &TopicKey,
        create: impl Fn() -> Result<T, PublisherCreateError>,
    ) -> Result<T, TransportError> {
        let result = create().or_else(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => {
                node.try_cleanup_dead_nodes();
                create()
            }
            e => Err(e),
        });
        result.map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => {
                TransportError::DuplicatePublisher(key.to_string())
            }
            e => backend(key, "creating the publisher", e),
        })
    }

    fn notifier(&self, key: &TopicKey) -> Result<Solo<Notifier<Svc>>, TransportError> {
        let notifier = self
            .event(key)?
            .notifier_builder()
            .create()
            .map_err(|e| backend(key, "creating the notifier", e))?;
        Ok(Solo(notifier))
    }
}

impl Drop for Inner {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// Stops a subscriber's wake-up thread (or ends its polling) when the subscriber goes.
struct WakeGuard {
    _alive: Arc<()>,
    stop: Arc<AtomicBool>,
}

impl Drop for WakeGuard {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Tracks one subscriber's position in its publisher's sequence.
struct Gaps {
    queue: bool,
    joined_ns: u64,
    publisher: u64,
    last_seq: u64,
    dropped: u64,
}

impl Gaps {
    fn new(mode: InputMode) -> Self {
        Self {
            queue: matches!(mode, InputMode::Queue(_)),
            joined_ns: monotonic_ns(),
            publisher: 0,
            last_seq: 0,
            dropped: 0,
        }
    }

    /// Whether a sample with envelope `e` is to be delivered; counts what was overwritten.
    fn accept(&mut self, e: &Envelope) -> bool {
        if e.publisher != self.publisher {
            // First sample of a publisher instance (a restarted one included). If its first message
            // came after this subscriber joined, everything it sent is owed to a queue subscriber;
            // otherwise the baseline is the history sample or, if that was overwritten, this one.
            self.publisher = e.publisher;
            self.last_seq = if self.queue && e.origin_mono_ns >= self.joined_ns {
                0
            } else {
                e.seq.saturating_sub(1)
            };
        }
        if self.queue && e.stamp_mono_ns < self.joined_ns {
            // The history sample of a queue subscriber that joined later: not delivered.
            self.last_seq = e.seq;
            return false;
        }
        if e.seq <= self.last_seq {
            return false;
        }
        if self.queue {
            self.dropped += e.seq - self.last_seq - 1;
        }
        self.last_seq = e.seq;
        true
    }
}

fn depth(mode: InputMode) -> Result<usize, TransportError> {
    match mode {
        InputMode::Latest => Ok(1),
        InputMode::Queue(0) => Err(TransportError::ZeroDepth),
        InputMode::Queue(n) => Ok(n),
    }
}

struct Stamp {
    publisher: u64,
    origin: u64,
    seq: u64,
}

impl Stamp {
    fn new() -> Self {
        Self {
            publisher: random_id(),
            origin: 0,
            seq: 0,
        }
    }
    fn next(&mut self) -> Envelope {
        self.seq += 1;
        let now = monotonic_ns();
        if self.seq == 1 {
            self.origin = now;
        }
        Envelope {
            stamp_mono_ns: now,
            seq: self.seq,
            publisher: self.publisher,
            origin_mono_ns: self.origin,
        }
    }
}

#[path = "shm_ports.rs"]
mod ports;
use ports::{MessageReceiver, MessageSender, Refresh, Shared, Solo};

#[path = "shm_blob.rs"]
mod blob;
use blob::{BlobReceiver, BlobSender};

impl Transport for Iceoryx2 {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn publisher<M: Message>(&self, key: &TopicKey) -> Result<Box<dyn Sender<M>>, TransportError> {
        let publisher = {
            let node = lock(&self.inner.node);
            let service = self.message_service::<M>(&node, key)?;
            let create = || service.publisher_builder().max_loaned_samples(2).create();
            self.shared(Self::retry_publisher(&node, key, create)?)
        };
        Ok(Box::new(MessageSender {
            key: key.clone(),
            publisher,
            notifier: self.notifier(key)?,
            stamp: Stamp::new(),
            tap: self.inner.tap.clone(),
            inner: Arc::clone(&self.inner),
        }))
    }

    fn subscriber<M: Message>(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<M>>, TransportError> {
        let depth = depth(mode)?;
        let subscriber = {
            let node = lock(&self.inner.node);
            subscribe(&self.message_service::<M>(&node, key)?, key, depth)?
        };
        Ok(Box::new(MessageReceiver {
            subscriber: Solo(subscriber),
            gaps: Gaps::new(mode),
            _wake: self.listen(key, wake)?,
            failed: false,
        }))
    }

    fn blob_publisher(&self, key: &TopicKey) -> Result<Box<dyn Sender<Blob>>, TransportError> {
        let publisher = {
            let node = lock(&self.inner.node);
            let service = self.blob_service(&node, key)?;
            let create = || {
                service
                    .publisher_builder()
                    .initial_max_slice_len(4096)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(2)
                    .create()
            };
            self.shared(Self::retry_publisher(&node, key, create)?)
        };
        Ok(Box::new(BlobSender {
            key: key.clone(),
            publisher,
            notifier: self.notifier(key)?,
            stamp: Stamp::new(),
            tap: self.inner.tap.clone(),
            inner: Arc::clone(&self.inner),
        }))
    }

    fn blob_subscriber(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<Blob>>, TransportError> {
        let depth = depth(mode)?;
        let subscriber = {
            let node = lock(&self.inner.node);
            subscribe(&self.blob_service(&node, key)?, key, depth)?
        };
        Ok(Box::new(BlobReceiver {
            subscriber: Arc::new(Mutex::new(Solo(subscriber))),
            gaps: Gaps::new(mode),
            lent: Vec::new(),
            _wake: self.listen(key, wake)?,
        }))
    }
}

/// A subscriber of `service` with a buffer of `depth` samples.
fn subscribe<P, H>(
    service: &PubSubFactory<Svc, P, H>,
    key: &TopicKey,
    depth: usize,
) -> Result<Subscriber<Svc, P, H>, TransportError>
where
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    service
        .subscriber_builder()
        .buffer_size(depth)
        .create()
        .map_err(|e| backend(key, "creating the subscriber", e))
}

#[cfg(test)]
#[path = "shm_tests.rs"]
mod tests;
