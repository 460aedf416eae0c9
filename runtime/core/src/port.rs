//! Ports: the typed inputs and outputs an actor takes by name when it is built.
//!
//! A kind declares its ports statically ([`PortSpec`]), so that `runtime check` can verify the
//! wiring of a topology without building anything. At build time [`Ports`] hands out
//! [`Input`]s and [`Output`]s backed by whichever transport carries each link; the actor cannot
//! tell which. An output stamps every message's [`Header`](crate::Header) (time, sequence,
//! source); an input keeps the last value it saw (sample-and-hold) whatever its mode.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use crate::clock::Clock;
use crate::message::{
    BLOB_TYPE_NAME, Blob, Field, Header, Message, blob_json_schema, blob_to_json, json_schema,
    source_id, to_json,
};
use crate::status::live::ActorLive;
use crate::transport::fabric::Fabric;
use crate::transport::inproc::InProcess;
use crate::transport::{InputMode, Receiver, Sender, TopicKey, Transport, TransportError, Wake};

/// Which way a port points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Receives messages.
    In,
    /// Publishes messages.
    Out,
}

/// A port as a kind declares it.
#[derive(Clone, Copy, Debug)]
pub struct PortSpec {
    /// Name used in connections (`actor.port`).
    pub name: &'static str,
    /// In or out.
    pub direction: Direction,
    /// The message type name ([`Message::TYPE_NAME`] or [`BLOB_TYPE_NAME`]).
    pub type_name: &'static str,
    /// For inputs: latest value or queue.
    pub mode: InputMode,
    /// For inputs: whether the topology must connect it.
    pub required: bool,
    /// One line on what flows through it.
    pub doc: &'static str,
    /// The message layout (empty for blobs).
    pub fields: &'static [Field],
    /// The message size in bytes (zero for blobs).
    pub size: usize,
    /// The message's bytes as JSON (recordings).
    pub to_json: fn(&[u8]) -> Option<serde_json::Value>,
    /// The JSON Schema of what `to_json` returns.
    pub json_schema: fn() -> serde_json::Value,
    /// Takes this output from `ports` as one that publishes JSON values (replay).
    pub json_output: JsonOutputFn,
}

/// Takes an output from a kind's ports as a [`JsonOutput`].
pub type JsonOutputFn = fn(&mut Ports, &str) -> Result<Box<dyn JsonOutput>, BuildError>;

/// An output that publishes messages given as JSON (replaying a recording).
pub trait JsonOutput: Send {
    /// Publishes the message `value` describes (its header is stamped anew, as always).
    fn publish_json(&mut self, value: &serde_json::Value) -> Result<(), String>;
}

impl<M: Message> JsonOutput for Output<M> {
    fn publish_json(&mut self, value: &serde_json::Value) -> Result<(), String> {
        let msg: M = serde_json::from_value(value.clone()).map_err(|e| e.to_string())?;
        self.publish(msg).map_err(|e| e.to_string())
    }
}

fn json_output<M: Message>(
    ports: &mut Ports,
    name: &str,
) -> Result<Box<dyn JsonOutput>, BuildError> {
    Ok(Box::new(ports.output::<M>(name)?))
}

fn blob_json_output(_: &mut Ports, name: &str) -> Result<Box<dyn JsonOutput>, BuildError> {
    Err(BuildError::Invalid(format!(
        "blob output `{name}` cannot be replayed: recordings keep only a blob's digest"
    )))
}

impl PortSpec {
    /// A required latest-value input of `M`.
    pub const fn latest<M: Message>(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            direction: Direction::In,
            type_name: M::TYPE_NAME,
            mode: InputMode::Latest,
            required: true,
            doc,
            fields: M::FIELDS,
            size: size_of::<M>(),
            to_json: to_json::<M>,
            json_schema: json_schema::<M>,
            json_output: json_output::<M>,
        }
    }
    /// A required queue input of `M` with `depth` slots.
    pub const fn queue<M: Message>(name: &'static str, depth: usize, doc: &'static str) -> Self {
        Self {
            name,
            direction: Direction::In,
            type_name: M::TYPE_NAME,
            mode: InputMode::Queue(depth),
            required: true,
            doc,
            fields: M::FIELDS,
            size: size_of::<M>(),
            to_json: to_json::<M>,
            json_schema: json_schema::<M>,
            json_output: json_output::<M>,
        }
    }
    /// An output of `M`.
    pub const fn output<M: Message>(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            direction: Direction::Out,
            type_name: M::TYPE_NAME,
            mode: InputMode::Latest,
            required: false,
            doc,
            fields: M::FIELDS,
            size: size_of::<M>(),
            to_json: to_json::<M>,
            json_schema: json_schema::<M>,
            json_output: json_output::<M>,
        }
    }
    /// A required blob input.
    pub const fn blob_input(name: &'static str, mode: InputMode, doc: &'static str) -> Self {
        Self {
            name,
            direction: Direction::In,
            type_name: BLOB_TYPE_NAME,
            mode,
            required: true,
            doc,
            fields: &[],
            size: 0,
            to_json: blob_to_json,
            json_schema: blob_json_schema,
            json_output: blob_json_output,
        }
    }
    /// A blob output.
    pub const fn blob_output(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            direction: Direction::Out,
            type_name: BLOB_TYPE_NAME,
            mode: InputMode::Latest,
            required: false,
            doc,
            fields: &[],
            size: 0,
            to_json: blob_to_json,
            json_schema: blob_json_schema,
            json_output: blob_json_output,
        }
    }
    /// The same input, but the topology may leave it unconnected.
    pub const fn optional(mut self) -> Self {
        self.required = false;
        self
    }
}

/// Why an actor could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The actor asked for a port its kind does not declare.
    #[error("port `{0}` is not declared by this kind")]
    UndeclaredPort(String),
    /// The actor asked for a port with another type or direction than declared.
    #[error("port `{port}` is declared as {declared}, but was taken as {requested}")]
    PortMismatch {
        /// The port.
        port: String,
        /// What the kind declares.
        declared: String,
        /// What the code asked for.
        requested: String,
    },
    /// The same port taken twice.
    #[error("port `{0}` was taken twice")]
    PortTakenTwice(String),
    /// The transport refused.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The parameters are unusable in a way only building found out.
    #[error("{0}")]
    Invalid(String),
}

/// Defers an async actor's publications to its simulated completion time (deterministic mode).
#[derive(Default)]
pub(crate) struct Deferral {
    active: std::sync::atomic::AtomicBool,
    pending: Mutex<Vec<Box<dyn FnOnce() + Send>>>,
}

impl Deferral {
    pub(crate) fn set_active(&self, on: bool) {
        self.active.store(on, std::sync::atomic::Ordering::Release);
    }
    fn is_active(&self) -> bool {
        self.active.load(std::sync::atomic::Ordering::Acquire)
    }
    fn defer(&self, publish: Box<dyn FnOnce() + Send>) {
        self.pending
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(publish);
    }
    /// Publishes everything deferred, in the order it was published.
    pub(crate) fn flush(&self) {
        let pending =
            std::mem::take(&mut *self.pending.lock().unwrap_or_else(PoisonError::into_inner));
        for publish in pending {
            publish();
        }
    }
}

/// How one input of an actor is wired.
#[derive(Clone, Debug)]
pub(crate) struct InputWiring {
    /// The topic it reads, or `None` if left unconnected (optional inputs).
    pub source: Option<TopicKey>,
    /// Whether a message on it triggers the actor (`on:`).
    pub triggers: bool,
}

/// The ports of one actor being built; see the module docs.
pub struct Ports {
    topology: String,
    actor: String,
    specs: &'static [PortSpec],
    inputs: HashMap<String, InputWiring>,
    transport: Fabric,
    clock: Clock,
    wake: Option<Arc<dyn Wake>>,
    deferral: Option<Arc<Deferral>>,
    taken: Vec<&'static str>,
    live: Option<Arc<ActorLive>>,
}

impl Ports {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        topology: &str,
        actor: &str,
        specs: &'static [PortSpec],
        inputs: HashMap<String, InputWiring>,
        transport: Fabric,
        clock: Clock,
        wake: Option<Arc<dyn Wake>>,
        deferral: Option<Arc<Deferral>>,
    ) -> Self {
        Self {
            topology: topology.into(),
            actor: actor.into(),
            specs,
            inputs,
            transport,
            clock,
            wake,
            deferral,
            taken: Vec::new(),
            live: None,
        }
    }

    /// The topology's (run) name.
    pub fn topology_name(&self) -> &str {
        &self.topology
    }

    /// The actor's name.
    pub fn actor_name(&self) -> &str {
        &self.actor
    }

    /// Counts the drops of the inputs taken from here into `live` (the status of a run).
    pub(crate) fn counting_into(mut self, live: Arc<ActorLive>) -> Self {
        self.live = Some(live);
        self
    }

    fn input_from<T>(&self, rx: Option<Box<dyn Receiver<T>>>, mode: InputMode) -> Input<T> {
        let drops = match (&self.live, mode, &rx) {
            (Some(live), InputMode::Queue(_), Some(_)) => Some(live.drop_gauge()),
            _ => None,
        };
        Input {
            rx,
            held: None,
            drops,
        }
    }

    /// Ports for testing one actor alone: inputs read the topics of `inputs` (port → topic),
    /// outputs publish to `topology/actor/port`, all on `transport`.
    pub fn for_test(
        topology: &str,
        actor: &str,
        specs: &'static [PortSpec],
        inputs: &[(&str, TopicKey)],
        transport: InProcess,
        clock: Clock,
    ) -> Self {
        let inputs = inputs
            .iter()
            .map(|(port, key)| {
                (
                    (*port).to_owned(),
                    InputWiring {
                        source: Some(key.clone()),
                        triggers: false,
                    },
                )
            })
            .collect();
        Self::new(
            topology,
            actor,
            specs,
            inputs,
            Fabric::local(transport),
            clock,
            None,
            None,
        )
    }

    fn take(
        &mut self,
        name: &str,
        direction: Direction,
        type_name: &'static str,
    ) -> Result<&'static PortSpec, BuildError> {
        let spec = self
            .specs
            .iter()
            .find(|s| s.name == name)
            .ok_or_else(|| BuildError::UndeclaredPort(name.into()))?;
        if spec.direction != direction || spec.type_name != type_name {
            return Err(BuildError::PortMismatch {
                port: name.into(),
                declared: format!("{:?} {}", spec.direction, spec.type_name),
                requested: format!("{direction:?} {type_name}"),
            });
        }
        if self.taken.contains(&spec.name) {
            return Err(BuildError::PortTakenTwice(name.into()));
        }
        self.taken.push(spec.name);
        Ok(spec)
    }

    fn wiring(&self, name: &str) -> (Option<TopicKey>, Option<Arc<dyn Wake>>) {
        match self.inputs.get(name) {
            Some(w) => (
                w.source.clone(),
                if w.triggers { self.wake.clone() } else { None },
            ),
            None => (None, None),
        }
    }

    fn key(&self, port: &str) -> TopicKey {
        TopicKey::new(&self.topology, &self.actor, port)
    }

    /// Takes input `name` of message type `M`.
    pub fn input<M: Message>(&mut self, name: &str) -> Result<Input<M>, BuildError> {
        let spec = self.take(name, Direction::In, M::TYPE_NAME)?;
        let (source, wake) = self.wiring(name);
        let rx = match source {
            Some(key) => Some(self.transport.subscriber::<M>(&key, spec.mode, wake)?),
            None => None,
        };
        Ok(self.input_from(rx, spec.mode))
    }

    /// Takes output `name` of message type `M`.
    pub fn output<M: Message>(&mut self, name: &str) -> Result<Output<M>, BuildError> {
        self.take(name, Direction::Out, M::TYPE_NAME)?;
        let sender = self.transport.publisher::<M>(&self.key(name))?;
        Ok(Output {
            stamp: Stamp::new(&self.actor, self.clock.clone()),
            sender: self.sender_slot(sender),
        })
    }

    /// Takes blob input `name`.
    pub fn blob_input(&mut self, name: &str) -> Result<Input<Blob>, BuildError> {
        let spec = self.take(name, Direction::In, BLOB_TYPE_NAME)?;
        let (source, wake) = self.wiring(name);
        let rx = match source {
            Some(key) => Some(self.transport.blob_subscriber(&key, spec.mode, wake)?),
            None => None,
        };
        Ok(self.input_from(rx, spec.mode))
    }

    /// Takes blob output `name`.
    pub fn blob_output(&mut self, name: &str) -> Result<Output<Blob>, BuildError> {
        self.take(name, Direction::Out, BLOB_TYPE_NAME)?;
        let sender = self.transport.blob_publisher(&self.key(name))?;
        Ok(Output {
            stamp: Stamp::new(&self.actor, self.clock.clone()),
            sender: self.sender_slot(sender),
        })
    }

    fn sender_slot<T>(&self, sender: Box<dyn Sender<T>>) -> SenderSlot<T> {
        match &self.deferral {
            None => SenderSlot::Direct(sender),
            Some(d) => SenderSlot::Deferred(Arc::new(Mutex::new(sender)), Arc::clone(d)),
        }
    }
}

/// A typed input; see the module docs.
pub struct Input<T> {
    rx: Option<Box<dyn Receiver<T>>>,
    held: Option<T>,
    /// Where the run's status reads this input's drop count (queue inputs).
    drops: Option<Arc<AtomicU64>>,
}

impl<T: Clone> Input<T> {
    /// The next new message under the input's mode (queue: oldest first; latest: newest, once).
    pub fn recv(&mut self) -> Option<T> {
        self.take_one().then(|| self.held.clone()).flatten()
    }

    /// The most recent value ever received (sample-and-hold), after taking in what is new.
    pub fn latest(&mut self) -> Option<&T> {
        while self.take_one() {}
        self.held.as_ref()
    }

    /// Takes the next new message into the held value (one copy, straight from where the
    /// transport keeps it); whether there was one.
    fn take_one(&mut self) -> bool {
        let Some(rx) = self.rx.as_mut() else {
            return false;
        };
        let held = &mut self.held;
        let got = rx.try_recv_with(&mut |m| match held {
            Some(h) => h.clone_from(m),
            None => *held = Some(m.clone()),
        });
        if let Some(d) = &self.drops {
            d.store(rx.dropped(), Ordering::Relaxed);
        }
        got
    }

    /// Whether the topology connected this input.
    pub fn is_connected(&self) -> bool {
        self.rx.is_some()
    }

    /// Messages the transport dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.rx.as_ref().map_or(0, |rx| rx.dropped())
    }

    /// Forgets the held value (for `reset`).
    pub fn clear(&mut self) {
        while self.take_one() {}
        self.held = None;
    }
}

struct Stamp {
    source: u64,
    seq: u64,
    clock: Clock,
}

impl Stamp {
    fn new(actor: &str, clock: Clock) -> Self {
        Self {
            source: source_id(actor),
            seq: 0,
            clock,
        }
    }
    fn next(&mut self) -> Header {
        self.seq += 1;
        Header {
            stamp_ns: self.clock.now().as_nanos(),
            seq: self.seq,
            source: self.source,
        }
    }
}

enum SenderSlot<T> {
    Direct(Box<dyn Sender<T>>),
    Deferred(Arc<Mutex<Box<dyn Sender<T>>>>, Arc<Deferral>),
}

/// Something an output can stamp: a message or a blob.
pub trait Stamped: Clone + Send + 'static {
    /// The header to stamp.
    fn header_mut(&mut self) -> &mut Header;
}

impl<M: Message> Stamped for M {
    fn header_mut(&mut self) -> &mut Header {
        Message::header_mut(self)
    }
}

impl Stamped for Blob {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

/// A typed output; see the module docs.
pub struct Output<T> {
    stamp: Stamp,
    sender: SenderSlot<T>,
}

impl<T: Stamped> Output<T> {
    /// Stamps `msg` (time, sequence, source) and publishes it.
    pub fn publish(&mut self, mut msg: T) -> Result<(), TransportError> {
        *msg.header_mut() = self.stamp.next();
        match &mut self.sender {
            SenderSlot::Direct(sender) => sender.send(&msg),
            SenderSlot::Deferred(sender, deferral) if deferral.is_active() => {
                let sender = Arc::clone(sender);
                let clock = self.stamp.clock.clone();
                deferral.defer(Box::new(move || {
                    // Delivered at the simulated completion time, and stamped with it.
                    msg.header_mut().stamp_ns = clock.now().as_nanos();
                    let mut sender = sender.lock().unwrap_or_else(PoisonError::into_inner);
                    if let Err(e) = sender.send(&msg) {
                        tracing::warn!("deferred publish failed: {e}");
                    }
                }));
                Ok(())
            }
            SenderSlot::Deferred(sender, _) => sender
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .send(&msg),
        }
    }

    /// Messages published so far.
    pub fn published(&self) -> u64 {
        self.stamp.seq
    }
}
