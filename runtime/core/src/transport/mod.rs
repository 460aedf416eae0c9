//! Transports: how a message published on an output reaches the inputs wired to it.
//!
//! Actor code only sees [`Input`](crate::port::Input) and [`Output`](crate::port::Output);
//! behind them sits one of the transports (in-process here; iceoryx2 and zenoh implement the
//! same traits). Every implementation keeps the contract below, and the generic
//! [`conformance`] suite checks it, so the same assertions run against each of them.
//!
//! # The contract
//!
//! **Topics.** A topic is named by a [`TopicKey`] (topology, actor, port) and carries one message
//! type; it has exactly one publisher (the output port) and any number of subscribers (inputs).
//! Opening a publisher or subscriber with a type other than the topic's is an error
//! ([`TransportError::TypeMismatch`]), never a silent reinterpretation of bytes.
//!
//! **Ordering.** Messages from one publisher reach each subscriber in publication order. A
//! subscriber never sees a message twice and never sees an older message after a newer one.
//! Nothing is promised about the relative order of two different topics.
//!
//! **Latest value** ([`InputMode::Latest`]). The subscriber holds one slot. `try_recv` returns
//! the newest message published since the previous successful `try_recv`, or `None` if nothing
//! newer arrived; intermediate messages are overwritten, which is not a loss (it is what a
//! controller sampling a sensor wants) and is not counted as a drop.
//!
//! **Queue** ([`InputMode::Queue`]`(n)`, n ≥ 1). The subscriber holds up to `n` messages.
//! `try_recv` returns them oldest first. When a message arrives at a full queue the *oldest*
//! queued message is discarded and counted in [`Receiver::dropped`] (at the latest when
//! `try_recv` reads past the gap; a transport across processes learns of drops from sequence
//! numbers); the publisher is never
//! blocked by a slow subscriber (a realtime actor must not wait for a trainer).
//!
//! **Late joiners.** A latest-value subscriber that joins after messages were published sees the
//! last published message at its first `try_recv` (sample-and-hold across joins). A queue
//! subscriber sees only messages published after it joined.
//!
//! **Wake-ups.** A subscriber opened with a [`Wake`] handle gets `wake()` called after each
//! message is delivered to it, so that event-driven actors sleep instead of polling. Wakes may be
//! coalesced: one wake may stand for several messages; the receiver drains with `try_recv`.
//!
//! **Publishing** never blocks and never fails because of subscribers (slow, absent or gone);
//! it fails only when the transport itself is broken.
//!
//! **Blobs** follow the same rules with [`Blob`] values instead of fixed messages.

pub mod conformance;
pub mod fabric;
pub mod inproc;
pub mod shm;
pub mod zenoh;
pub mod zenoh_config;

use std::fmt;
use std::sync::Arc;

use crate::message::{Blob, Message};

/// Names a topic: one output port of one actor of one topology.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TopicKey {
    /// The topology's name (so that two topologies never share topics).
    pub topology: String,
    /// The publishing actor.
    pub actor: String,
    /// The output port.
    pub port: String,
}

impl TopicKey {
    /// The key of `topology`/`actor`/`port`.
    pub fn new(topology: &str, actor: &str, port: &str) -> Self {
        Self {
            topology: topology.to_owned(),
            actor: actor.to_owned(),
            port: port.to_owned(),
        }
    }
}

impl fmt::Display for TopicKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}/{}", self.topology, self.actor, self.port)
    }
}

/// How an input buffers what arrives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InputMode {
    /// Sample-and-hold: only the newest message matters.
    Latest,
    /// A bounded FIFO of the given depth (≥ 1); when full, the oldest is dropped and counted.
    Queue(usize),
}

impl fmt::Display for InputMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InputMode::Latest => write!(f, "latest"),
            InputMode::Queue(n) => write!(f, "queue({n})"),
        }
    }
}

/// Sees every message published through a transport, in order (trace digests, recorders).
pub trait Tap: Send + Sync {
    /// `bytes` is the message as bytes (for a blob: its format, a zero byte, then its data).
    fn published(&self, key: &TopicKey, type_name: &'static str, bytes: &[u8]);
}

/// Called by a transport when a message was delivered to a subscriber.
pub trait Wake: Send + Sync {
    /// Something arrived. Must not block, allocate or lock (it may run on a realtime thread).
    fn wake(&self);
}

/// The publishing end of a topic.
pub trait Sender<M>: Send {
    /// Publishes `msg` to every current subscriber.
    fn send(&mut self, msg: &M) -> Result<(), TransportError>;
}

/// The subscribing end of a topic.
/// [`Receiver::try_recv`] for a receiver that reads in place: the message `try_recv_with`
/// shows, copied out.
pub(crate) fn copied_out<M: Copy>(rx: &mut (impl Receiver<M> + ?Sized)) -> Option<M> {
    let mut got = None;
    rx.try_recv_with(&mut |m| got = Some(*m));
    got
}

pub trait Receiver<M>: Send {
    /// The next message under the input's mode (see the module docs), if any.
    fn try_recv(&mut self) -> Option<M>;
    /// Like [`try_recv`](Self::try_recv), but shows the message to `f` where it lies instead of
    /// returning a copy (iceoryx2: in shared memory, so a large message is copied only by
    /// `f`, if at all). Returns whether there was one. Same semantics, drops included.
    fn try_recv_with(&mut self, f: &mut dyn FnMut(&M)) -> bool {
        match self.try_recv() {
            Some(m) => {
                f(&m);
                true
            }
            None => false,
        }
    }
    /// Messages discarded so far because the queue was full.
    fn dropped(&self) -> u64;
}

/// A way of carrying messages between actors; see the module docs for the contract.
pub trait Transport: Send + Sync {
    /// Short name shown by `runtime check` (`in-process`, `iceoryx2`, `zenoh`).
    fn name(&self) -> &'static str;
    /// Opens the publisher of `key` for messages of type `M`.
    fn publisher<M: Message>(&self, key: &TopicKey) -> Result<Box<dyn Sender<M>>, TransportError>;
    /// Opens a subscriber of `key`.
    fn subscriber<M: Message>(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<M>>, TransportError>;
    /// Opens the publisher of a blob topic.
    fn blob_publisher(&self, key: &TopicKey) -> Result<Box<dyn Sender<Blob>>, TransportError>;
    /// Opens a subscriber of a blob topic.
    fn blob_subscriber(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<Blob>>, TransportError>;
}

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The topic exists with another message type.
    #[error("topic {key} carries `{existing}`, not `{requested}`")]
    TypeMismatch {
        /// The topic.
        key: String,
        /// The type it was created with.
        existing: &'static str,
        /// The type asked for.
        requested: &'static str,
    },
    /// A second publisher for a topic that already has one.
    #[error("topic {0} already has a publisher")]
    DuplicatePublisher(String),
    /// A queue depth of zero.
    #[error("queue depth must be at least 1")]
    ZeroDepth,
    /// The underlying middleware failed.
    #[error("transport failure on {key}")]
    Backend {
        /// The topic.
        key: String,
        /// What the middleware said.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}
