//! The zenoh transport: topics between hosts.
//!
//! Each topic is the zenoh key expression `rt/<topology>/<actor>/<port>` (see [`key_expr`]).
//! A sample's payload is the message's bytes exactly as in memory (`#[repr(C)]`, little-endian,
//! no padding: the layout `runtime messages` documents) or, for a blob, its format, a zero byte
//! and its data. Its encoding is `application/octet-stream;<type name>`, and its attachment is
//! an [`Attachment`] of 17 bytes. The contract of [`super`] maps onto zenoh like this:
//!
//! - **Publishing** declares one zenoh publisher per output. Fixed messages are sent `express`
//!   (no batching) at priority `DataHigh`, blobs at priority `Data`. A topic read only by
//!   latest-value inputs is [droppable](Zenoh::droppable): under congestion zenoh drops a
//!   message (a newer one supersedes it) rather than make the sender wait. Every other topic
//!   uses congestion control `Block`, so queues and blobs lose nothing on the way; a saturated
//!   link then makes the sender wait (zenoh closes a link stuck for 5 s). A link that is down
//!   never blocks: there is no route to wait for.
//! - **Receiving**: each process declares one zenoh subscriber per topic and input kind (a
//!   *hub*) that feeds an in-process topic, from which the local inputs read with the
//!   in-process transport's semantics (lock-free latest slot, bounded queues that drop the
//!   oldest and count, wake-ups). Samples are accepted in sequence order per publisher instance:
//!   a duplicate or older one is discarded; gaps in a queue hub's sequence (lost on the network)
//!   are counted as drops. A fixed message travels through the hub as zenoh's sample itself
//!   and is decoded once, by the input that reads it (in place when it is one aligned piece);
//!   a received blob's data stays in zenoh's sample, forwarded as it came, and is joined out of
//!   its fragments into a buffer recycled from a small pool (fresh megabytes would cost more in
//!   page faults than the copy) only when read as one slice. See `hub`.
//! - **Joining**: every publisher declares a queryable `<key>/@pub/<id>` that answers with
//!   its type (the reply's encoding) and its last value, marked as a *replay*. A new hub
//!   declares its subscriber, then queries every publisher of its key and waits for the
//!   answers: a reply travels behind the subscriber's declaration on the same link, so once it
//!   is in, that publisher routes to the hub, and `subscriber()` returning means "joined" as in
//!   the other transports. A latest-value hub takes the replay (late joiners see the last
//!   value); a queue hub ignores it (it sees only what was published after it joined).
//! - **Types**: a publisher of another type found when joining is refused
//!   ([`TransportError::Backend`] naming both types); a sample whose encoding names another
//!   type is discarded and counted ([`Zenoh::rejected`]), never reinterpreted. Within one
//!   process, a second type or a second publisher is refused like in the other transports.
//!
//! A process holds one zenoh session; its configuration (mode, endpoints, TLS, access control)
//! comes from the topology's host (see [`crate::exec::hosts`]).

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::Sample;

use self::hub::{
    Arrived, Graveyard, HubReceiver, Intake, MessageHubReceiver, Received, arrive, decode_blob,
};
pub use self::hub::{
    GRAVEYARD_DEPTH, RECYCLED_BUFFERS, RECYCLED_MAX_BYTES, RECYCLED_MIN_BYTES, SPARE_BUFFERS,
};
use super::inproc::InProcess;
use super::{InputMode, Receiver, Sender, Tap, TopicKey, Transport, TransportError, Wake};
use crate::message::{BLOB_TYPE_NAME, Blob, Message};

/// The zenoh key expression of a topic: `rt/<topology>/<actor>/<port>`.
pub fn key_expr(key: &TopicKey) -> String {
    format!("rt/{}/{}/{}", key.topology, key.actor, key.port)
}

/// How long joining waits for the publishers of a topic to answer.
pub const JOIN_TIMEOUT: Duration = Duration::from_secs(3);
/// How long joining waits before asking again when no publisher answered.
pub const JOIN_SETTLE: Duration = Duration::from_millis(20);

/// The encoding every sample of a topic carrying `type_name` has.
pub fn encoding(type_name: &str) -> Encoding {
    Encoding::APPLICATION_OCTET_STREAM.with_schema(type_name.to_owned())
}

/// The attachment of every sample: who sent it, its place in that sender's sequence, and
/// whether it is a replay for a late joiner.
///
/// Layout (17 bytes, little-endian): `publisher: u64` (random per publisher instance),
/// `seq: u64` (from 1), `flags: u8` (bit 0: replay).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// Random id of the publisher instance (a restarted publisher has a new one).
    pub publisher: u64,
    /// Sequence number within that instance, from 1.
    pub seq: u64,
    /// A re-send of the last value for a late joiner.
    pub replay: bool,
}

impl Attachment {
    /// Its length on the wire.
    pub const LEN: usize = 17;

    /// The attachment as bytes.
    pub fn to_bytes(self) -> [u8; Self::LEN] {
        let mut b = [0; Self::LEN];
        b[..8].copy_from_slice(&self.publisher.to_le_bytes());
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16] = u8::from(self.replay);
        b
    }

    /// Reads an attachment; `None` unless `b` is one.
    pub fn from_bytes(b: &[u8]) -> Option<Self> {
        if b.len() != Self::LEN || b[16] > 1 {
            return None;
        }
        Some(Self {
            publisher: u64::from_le_bytes(b[..8].try_into().ok()?),
            seq: u64::from_le_bytes(b[8..16].try_into().ok()?),
            replay: b[16] == 1,
        })
    }
}

fn random_id() -> u64 {
    use rand::RngExt;
    rand::rng().random()
}

fn backend(key: &TopicKey, e: impl std::fmt::Display) -> TransportError {
    TransportError::Backend {
        key: key.to_string(),
        source: e.to_string().into(),
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Counters of what a zenoh transport refused or lost.
#[derive(Default)]
struct Counters {
    rejected: AtomicU64,
    warned: AtomicBool,
}

impl Counters {
    fn reject(&self, key: &str, why: &str) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
        if !self.warned.swap(true, Ordering::Relaxed) {
            tracing::warn!("zenoh: discarded a sample on {key}: {why} (further ones are counted)");
        }
    }
}

/// The zenoh transport of one process.
#[derive(Clone)]
pub struct Zenoh {
    inner: Arc<Inner>,
}

struct Inner {
    /// Publishers are declared on this session.
    session: zenoh::Session,
    /// Subscribers are declared on this one (the same session, except in loopback tests).
    sub_session: zenoh::Session,
    /// Claims publishers and topic types (plain keys) and fans received samples out to the
    /// local inputs (hub keys).
    local: InProcess,
    hubs: Mutex<HashMap<(TopicKey, bool), Hub>>,
    /// Topics that only latest-value inputs read: under congestion, drop rather than wait.
    droppable: Mutex<HashSet<TopicKey>>,
    /// What lockstep runs need: counts per topic, publishers, deferred wake-ups.
    sync: sync::SyncState,
    tap: Option<Arc<dyn Tap>>,
    counters: Arc<Counters>,
}

/// One zenoh subscriber feeding an in-process topic.
struct Hub {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    gaps: Arc<AtomicU64>,
    /// Messages its inputs have read, released (and their buffers kept) on the receive thread.
    graveyard: Arc<Graveyard>,
}

impl Zenoh {
    /// Opens a zenoh session with `config`.
    pub fn open(config: zenoh::Config) -> Result<Self, TransportError> {
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| TransportError::Backend {
                key: "zenoh session".into(),
                source: e.to_string().into(),
            })?;
        Ok(Self::from_sessions(session.clone(), session, None))
    }

    /// A transport that publishes on `session` and subscribes on `sub_session`, showing each
    /// publication to `tap`.
    pub fn from_sessions(
        session: zenoh::Session,
        sub_session: zenoh::Session,
        tap: Option<Arc<dyn Tap>>,
    ) -> Self {
        Self {
            inner: Arc::new(Inner {
                session,
                sub_session,
                local: InProcess::new(),
                hubs: Mutex::new(HashMap::new()),
                droppable: Mutex::default(),
                sync: sync::SyncState::default(),
                tap,
                counters: Arc::default(),
            }),
        }
    }

    /// The same transport, showing each publication to `tap`.
    pub fn with_tap(self, tap: Arc<dyn Tap>) -> Self {
        let inner = &self.inner;
        Self::from_sessions(inner.session.clone(), inner.sub_session.clone(), Some(tap))
    }

    /// Marks `keys` as read only by latest-value inputs: their publishers drop a message when
    /// the network queue is full instead of waiting (the next message supersedes it anyway).
    pub fn droppable(self, keys: impl IntoIterator<Item = TopicKey>) -> Self {
        lock(&self.inner.droppable).extend(keys);
        self
    }

    /// The zenoh session (liveliness, status, lockstep control use it too).
    pub fn session(&self) -> &zenoh::Session {
        &self.inner.session
    }

    /// Samples discarded because of a wrong type, length or attachment.
    pub fn rejected(&self) -> u64 {
        self.inner.counters.rejected.load(Ordering::Relaxed)
    }

    fn hub_key(key: &TopicKey, latest: bool) -> TopicKey {
        let kind = if latest { "latest" } else { "queue" };
        TopicKey::new(&key.topology, &key.actor, &format!("{}#{kind}", key.port))
    }

    /// Makes sure the hub of `key` for `latest`/queue inputs exists, feeding its in-process
    /// topic through the sender `make_feed` opens, and returns its gap counter and graveyard.
    fn ensure_hub<T: Send + 'static>(
        &self,
        key: &TopicKey,
        latest: bool,
        type_name: &'static str,
        make_feed: impl FnOnce() -> Result<Box<dyn Sender<T>>, TransportError>,
        decode: fn(&ZBytes, &Graveyard) -> Option<T>,
    ) -> Result<(Arc<AtomicU64>, Arc<Graveyard>), TransportError> {
        let mut hubs = lock(&self.inner.hubs);
        if let Some(hub) = hubs.get(&(key.clone(), latest)) {
            return Ok((Arc::clone(&hub.gaps), Arc::clone(&hub.graveyard)));
        }
        let feed = make_feed()?;
        let gaps = Arc::new(AtomicU64::new(0));
        let graveyard: Arc<Graveyard> = Arc::default();
        let received = self.inner.sync.received_counter(key);
        let topic = key_expr(key);
        let intake = Arc::new(Mutex::new(Intake {
            name: topic.clone(),
            expected: encoding(type_name),
            latest,
            last: (0, 0),
            feed,
            decode,
            gaps: Arc::clone(&gaps),
            counters: Arc::clone(&self.inner.counters),
            received,
            graveyard: Arc::clone(&graveyard),
        }));
        let live = Arc::clone(&intake);
        let subscriber = self
            .inner
            .sub_session
            .declare_subscriber(topic.clone())
            .callback(move |s: Sample| lock(&live).take(&s))
            .wait()
            .map_err(|e| backend(key, e))?;
        // Join: every publisher answers behind our declaration, with its type and last value.
        // A publisher declared a moment ago may not be known here yet: ask once more after a
        // short settle time when nobody answered.
        for attempt in 0..2 {
            let answered = self.join(&topic, key, type_name, &intake)?;
            if answered > 0 || attempt == 1 {
                break;
            }
            std::thread::sleep(JOIN_SETTLE);
        }
        hubs.insert(
            (key.clone(), latest),
            Hub {
                _subscriber: subscriber,
                gaps: Arc::clone(&gaps),
                graveyard: Arc::clone(&graveyard),
            },
        );
        Ok((gaps, graveyard))
    }

    /// Queries the publishers of `topic`, feeds their last values to `intake`, and returns how
    /// many answered.
    fn join<T>(
        &self,
        topic: &str,
        key: &TopicKey,
        type_name: &'static str,
        intake: &Mutex<Intake<T>>,
    ) -> Result<usize, TransportError> {
        let replies = self
            .inner
            .sub_session
            .get(format!("{topic}/@pub/*"))
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(JOIN_TIMEOUT)
            .wait()
            .map_err(|e| backend(key, e))?;
        let mut answered = 0;
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            answered += 1;
            let found = sample.encoding();
            if found != &encoding(type_name) {
                return Err(backend(
                    key,
                    format!("a publisher on the network sends `{found}`, not `{type_name}`"),
                ));
            }
            if !sample.payload().is_empty() {
                lock(intake).take(sample);
            }
        }
        Ok(answered)
    }

    fn declare_publisher(
        &self,
        key: &TopicKey,
        type_name: &'static str,
        blob: bool,
    ) -> Result<ZenohSender, TransportError> {
        let topic = key_expr(key);
        let builder = self
            .inner
            .session
            .declare_publisher(topic.clone())
            .encoding(encoding(type_name));
        let congestion = if lock(&self.inner.droppable).contains(key) {
            CongestionControl::Drop
        } else {
            CongestionControl::Block
        };
        let builder = builder.congestion_control(congestion);
        let builder = if blob {
            builder.priority(Priority::Data)
        } else {
            builder.priority(Priority::DataHigh).express(true)
        };
        let publisher = Arc::new(builder.wait().map_err(|e| backend(key, e))?);
        let topic_sent = self.inner.sync.register_publisher(key, &publisher);
        let last: Arc<Mutex<Option<(ZBytes, u64)>>> = Arc::default();
        let id = random_id();
        let answer_last = Arc::clone(&last);
        let answer_encoding = encoding(type_name);
        let queryable = self
            .inner
            .session
            .declare_queryable(format!("{topic}/@pub/{id:016x}"))
            .callback(move |query| {
                let (payload, seq) = lock(&answer_last)
                    .clone()
                    .unwrap_or_else(|| (ZBytes::new(), 0));
                let att = Attachment {
                    publisher: id,
                    seq,
                    replay: true,
                };
                let reply = query
                    .reply(query.key_expr().clone(), payload)
                    .encoding(answer_encoding.clone())
                    .attachment(ZBytes::from(att.to_bytes()))
                    .wait();
                if let Err(e) = reply {
                    tracing::debug!("zenoh: could not answer a join query: {e}");
                }
            })
            .wait()
            .map_err(|e| backend(key, e))?;
        Ok(ZenohSender {
            key: key.clone(),
            type_name,
            publisher,
            _queryable: queryable,
            last,
            id,
            seq: 0,
            topic_sent,
            tap: self.inner.tap.clone(),
        })
    }
}

/// The sending half shared by fixed messages and blobs.
struct ZenohSender {
    key: TopicKey,
    type_name: &'static str,
    publisher: Arc<zenoh::pubsub::Publisher<'static>>,
    _queryable: zenoh::query::Queryable<()>,
    last: Arc<Mutex<Option<(ZBytes, u64)>>>,
    id: u64,
    seq: u64,
    topic_sent: Arc<AtomicU64>,
    tap: Option<Arc<dyn Tap>>,
}

impl ZenohSender {
    fn put(&mut self, payload: ZBytes) -> Result<(), TransportError> {
        self.seq += 1;
        let att = Attachment {
            publisher: self.id,
            seq: self.seq,
            replay: false,
        };
        *lock(&self.last) = Some((payload.clone(), self.seq));
        self.publisher
            .put(payload)
            .attachment(ZBytes::from(att.to_bytes()))
            .wait()
            .map_err(|e| backend(&self.key, e))?;
        self.topic_sent.fetch_add(1, Ordering::Release);
        Ok(())
    }
}

struct MessageSender<M> {
    inner: ZenohSender,
    _claim: Box<dyn Sender<M>>,
}

impl<M: Message> Sender<M> for MessageSender<M> {
    fn send(&mut self, msg: &M) -> Result<(), TransportError> {
        if let Some(tap) = &self.inner.tap {
            tap.published(&self.inner.key, self.inner.type_name, msg.as_bytes());
        }
        self.inner.put(ZBytes::from(msg.as_bytes()))
    }
}

struct BlobSender {
    inner: ZenohSender,
    _claim: Box<dyn Sender<Blob>>,
}

/// `format`, a zero byte, then the data (shared, not copied).
fn blob_payload(blob: &Blob) -> ZBytes {
    // A blob received from zenoh, unchanged: its sample again, not a copy.
    if let Some(sample) = blob
        .data
        .pieces()
        .and_then(|p| p.as_any().downcast_ref::<Received>())
        .and_then(|r| r.sample_for(&blob.format))
    {
        return sample;
    }
    let mut writer = ZBytes::writer();
    let mut head = blob.format.as_bytes().to_vec();
    head.push(0);
    writer.append(ZBytes::from(head));
    writer.append(ZBytes::from(bytes::Bytes::from_owner(blob.data.clone())));
    writer.finish()
}

impl Sender<Blob> for BlobSender {
    fn send(&mut self, blob: &Blob) -> Result<(), TransportError> {
        let payload = blob_payload(blob);
        if let Some(tap) = &self.inner.tap {
            tap.published(&self.inner.key, BLOB_TYPE_NAME, &payload.to_bytes());
        }
        self.inner.put(payload)
    }
}

impl Transport for Zenoh {
    fn name(&self) -> &'static str {
        "zenoh"
    }

    fn publisher<M: Message>(&self, key: &TopicKey) -> Result<Box<dyn Sender<M>>, TransportError> {
        let claim = self.inner.local.publisher::<M>(key)?;
        let inner = self.declare_publisher(key, M::TYPE_NAME, false)?;
        Ok(Box::new(MessageSender {
            inner,
            _claim: claim,
        }))
    }

    fn subscriber<M: Message>(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<M>>, TransportError> {
        // Claims the topic's type (refuses a second one) and checks the mode.
        drop(self.inner.local.subscriber::<M>(key, mode, None)?);
        let latest = mode == InputMode::Latest;
        let hub = Self::hub_key(key, latest);
        let wake = self.inner.sync.wrap_wake(wake);
        let local = &self.inner.local;
        let rx = local.shared_subscriber::<Arrived>(&hub, M::TYPE_NAME, mode, wake)?;
        let feed = || local.shared_publisher::<Arrived>(&hub, M::TYPE_NAME);
        let (gaps, graveyard) = self.ensure_hub(key, latest, M::TYPE_NAME, feed, arrive::<M>)?;
        let rx = HubReceiver::new(rx, gaps, mode);
        Ok(Box::new(MessageHubReceiver::<M>::new(rx, graveyard)))
    }

    fn blob_publisher(&self, key: &TopicKey) -> Result<Box<dyn Sender<Blob>>, TransportError> {
        let claim = self.inner.local.blob_publisher(key)?;
        let inner = self.declare_publisher(key, BLOB_TYPE_NAME, true)?;
        Ok(Box::new(BlobSender {
            inner,
            _claim: claim,
        }))
    }

    fn blob_subscriber(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<Blob>>, TransportError> {
        drop(self.inner.local.blob_subscriber(key, mode, None)?);
        let latest = mode == InputMode::Latest;
        let hub = Self::hub_key(key, latest);
        let wake = self.inner.sync.wrap_wake(wake);
        let rx = self.inner.local.blob_subscriber(&hub, mode, wake)?;
        let feed = || self.inner.local.blob_publisher(&hub);
        let (gaps, _) = self.ensure_hub(key, latest, BLOB_TYPE_NAME, feed, decode_blob)?;
        Ok(Box::new(HubReceiver::new(rx, gaps, mode)))
    }
}

#[path = "zenoh_hub.rs"]
mod hub;
#[path = "zenoh_sync.rs"]
mod sync;

#[cfg(test)]
#[path = "zenoh_tests.rs"]
pub(crate) mod tests;
