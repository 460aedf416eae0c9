//! Helpers shared by the workspace-level tests: paths, loading, a [`Probe`] that records what a
//! run published, and small test-only actor kinds ([`test_registry`]).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use runtime_core::message::Scalar;
use runtime_core::topology::{self, Topology};
use runtime_core::transport::{Tap, TopicKey};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Message, Output, Params, PortSpec, Ports,
    Registry,
};
use serde::Deserialize;

/// A global allocator that counts the allocations (and reallocations) a thread makes while
/// `counting()` is true on it; a test binary installs one with `#[global_allocator]` and reads
/// [`CountingAllocator::count`].
pub struct CountingAllocator {
    counting: fn() -> bool,
    count: AtomicU64,
}

impl CountingAllocator {
    /// An allocator counting while `counting()` holds.
    pub const fn new(counting: fn() -> bool) -> Self {
        Self {
            counting,
            count: AtomicU64::new(0),
        }
    }

    /// Allocations counted so far.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Starts the count again from zero.
    pub fn reset(&self) {
        self.count.store(0, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator; the counter is a relaxed atomic and `counting`
// must not allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if (self.counting)() {
            self.count.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if (self.counting)() {
            self.count.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Appends the probe's messages of type `M` on `topic` (`actor.port`) to `out` as a recording
/// of them reads back (what the systems' report code takes).
pub fn recorded<M: Message + serde::Serialize>(
    probe: &Probe,
    topic: &str,
    out: &mut Vec<runtime_core::record::Recorded>,
) {
    let (actor, port) = topic.split_once('.').expect("actor.port");
    for m in probe.messages::<M>(actor, port) {
        out.push(runtime_core::record::Recorded {
            topic: format!("/{actor}/{port}"),
            type_name: M::TYPE_NAME.to_owned(),
            log_time: m.header().stamp_ns,
            json: serde_json::to_value(m).expect("json"),
        });
    }
}

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_owned()
}

/// Loads `relative` (from the workspace root) with every kind of the `actors` crate.
pub fn load(relative: &str) -> Topology {
    let path = root().join(relative);
    topology::load(&path, &actors::registry()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Loads a topology given as text, with every kind of the `actors` crate.
pub fn load_str(text: &str) -> Result<Topology, topology::TopologyError> {
    topology::parse_str(text, Path::new("inline.yaml"), &actors::registry())
}

/// Runs `relative` (from the workspace root) deterministically for up to `seconds` of
/// simulated time with a [`Probe`] on every publication: what the systems' end-to-end tests
/// assert on.
pub fn run_probed(relative: &str, seconds: u64) -> (runtime_core::exec::RunReport, Arc<Probe>) {
    let t = load(relative);
    let probe = Probe::new();
    let options = runtime_core::exec::RunOptions {
        taps: vec![probe.clone()],
        ..runtime_core::exec::RunOptions::for_duration(std::time::Duration::from_secs(seconds))
    };
    let report = runtime_core::exec::sim::run(&t, &actors::registry(), &options)
        .unwrap_or_else(|e| panic!("{relative}: {e}"));
    (report, probe)
}

/// One recorded publication.
#[derive(Clone, Debug)]
pub struct Record {
    /// Publishing actor.
    pub actor: String,
    /// Output port.
    pub port: String,
    /// The message bytes.
    pub bytes: Vec<u8>,
}

/// A tap that keeps every publication of the run.
#[derive(Default)]
pub struct Probe(Mutex<Vec<Record>>);

impl Probe {
    /// A probe to pass in `RunOptions::taps`.
    pub fn new() -> Arc<Self> {
        Arc::default()
    }

    /// Every message published on `actor.port`, decoded as `M`, in order.
    pub fn messages<M: Message>(&self, actor: &str, port: &str) -> Vec<M> {
        let records = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        records
            .iter()
            .filter(|r| r.actor == actor && r.port == port)
            .map(|r| M::from_bytes(&r.bytes).expect("message of the expected type"))
            .collect()
    }

    /// The study's finished episodes (`study.episode` events past `Started`), each with the
    /// `study.setup` of the same episode number (`episode_of` reads it from a setup).
    pub fn episodes<S: Message>(
        &self,
        episode_of: impl Fn(&S) -> u64,
    ) -> Vec<(S, runtime_core::message::EpisodeEvent)> {
        use runtime_core::message::{EpisodeEvent, EpisodePhase};
        let setups = self.messages::<S>("study", "setup");
        self.messages::<EpisodeEvent>("study", "episode")
            .into_iter()
            .filter(|e| e.phase != EpisodePhase::Started as u32)
            .map(|e| {
                let setup = setups
                    .iter()
                    .find(|s| episode_of(s) == e.episode)
                    .unwrap_or_else(|| panic!("no setup of episode {}", e.episode));
                (*setup, e)
            })
            .collect()
    }

    /// Every publication, in order.
    pub fn all(&self) -> Vec<Record> {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}

impl Tap for Probe {
    fn published(&self, key: &TopicKey, _type_name: &'static str, bytes: &[u8]) {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(Record {
                actor: key.actor.clone(),
                port: key.port.clone(),
                bytes: bytes.to_vec(),
            });
    }
}

// Test-only kinds: an actor is testable with a few lines and no system around it.

#[derive(Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}
impl Params for NoParams {}

/// Publishes its tick count.
pub struct Ticker {
    out: Output<Scalar>,
}

impl Actor for Ticker {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[PortSpec::output::<Scalar>("count", "ticks so far")];
    fn build(_: NoParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            out: ports.output("count")?,
        })
    }
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.out.publish(Scalar {
            value: ctx.ticks() as f64,
            ..Default::default()
        })?;
        Ok(())
    }
}

/// Echoes every input it receives (used as an async actor with a compute time).
pub struct Echo {
    input: Input<Scalar>,
    out: Output<Scalar>,
}

impl Actor for Echo {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<Scalar>("input", 64, "values"),
        PortSpec::output::<Scalar>("echo", "the same values"),
    ];
    fn build(_: NoParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            input: ports.input("input")?,
            out: ports.output("echo")?,
        })
    }
    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        while let Some(m) = self.input.recv() {
            self.out.publish(m)?;
        }
        Ok(())
    }
}

/// Fails every other tick and panics at its fifth.
pub struct Faulty;

impl Actor for Faulty {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[];
    fn build(_: NoParams, _: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self)
    }
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        match ctx.ticks() {
            4 => panic!("deliberate panic in a test actor"),
            n if n % 2 == 1 => Err(ActorError::failed("deliberate failure")),
            _ => Ok(()),
        }
    }
}

/// The `actors` kinds plus the test-only kinds.
pub fn test_registry() -> Registry {
    let mut r = actors::registry();
    r.register::<Ticker>("test.ticker", "publishes its tick count")
        .register::<Echo>("test.echo", "echoes its input")
        .register::<Faulty>("test.faulty", "fails and panics")
        .register::<StopMarker>("test.stop_marker", "publishes 42 from its stop hook")
        .register::<Sipper>("test.sipper", "takes one queued message per tick");
    r
}

/// Takes one message per tick from a queue of four, so a faster publisher overflows it.
pub struct Sipper {
    input: Input<Scalar>,
}

impl Actor for Sipper {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[PortSpec::queue::<Scalar>("input", 4, "values")];
    fn build(_: NoParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            input: ports.input("input")?,
        })
    }
    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        let _ = self.input.recv();
        Ok(())
    }
}

/// Publishes 42 from its stop hook, so tests can see that stop hooks ran.
pub struct StopMarker {
    out: Output<Scalar>,
}

impl Actor for StopMarker {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[PortSpec::output::<Scalar>("stopped", "42 when stopped")];
    fn build(_: NoParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            out: ports.output("stopped")?,
        })
    }
    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        Ok(())
    }
    fn stop(&mut self, _ctx: &mut Context) {
        let _ = self.out.publish(Scalar {
            value: 42.0,
            ..Default::default()
        });
    }
}
