//! Topology files: which actors exist, how they are wired, where they run.
//!
//! Loading goes through layers, and nothing runs until all of them pass:
//! 1. **text** ([`yaml`]): size cap, UTF-8, YAML syntax, alias and depth limits, duplicate keys;
//! 2. **schema** ([`schema`]): the file's shape, unknown fields rejected;
//! 3. **names and wiring** ([`validate`]): kinds, ports, message types, rates, triggers;
//! 4. **placement**: every actor in exactly one node, nodes on known hosts, the transport of
//!    each link (same node: in-process; same host: iceoryx2; across hosts: zenoh);
//! 5. **parameters**: each actor's `params:` read into its kind's typed parameters.
//!
//! Every error is a [`Diagnostic`] naming file, line and column; a layer reports all of its
//! errors at once.

pub mod de;
pub mod hosts;
pub mod schema;
pub mod validate;
pub mod yaml;

use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use hosts::SecuritySpec;
pub use schema::{ClockMode, ExecClass, HostMode, OverrunPolicy, RestartPolicy};
pub use yaml::{Node, Pos};

use crate::registry::Registry;

/// Largest topology file accepted, in bytes.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// A checked topology, ready to instantiate.
#[derive(Clone, Debug)]
pub struct Topology {
    /// Its name (part of every topic name).
    pub name: String,
    /// Seed of every actor's random generator.
    pub seed: u64,
    /// The clock it runs on unless told otherwise.
    pub clock: ClockMode,
    /// How long a run lasts unless told otherwise (`None`: until stopped).
    pub duration: Option<Duration>,
    /// The machines.
    pub hosts: Vec<HostSpec>,
    /// The processes.
    pub nodes: Vec<NodeSpec>,
    /// The actors, in file order.
    pub actors: Vec<ActorSpec>,
    /// The connections.
    pub links: Vec<Link>,
    /// What to record (`record:`), if anything.
    pub record: Option<RecordSpec>,
    /// How links between hosts are protected (`security:`), if at all.
    pub security: Option<SecuritySpec>,
    /// Whether links between hosts may run without TLS (`insecure: true`).
    pub insecure: bool,
    /// The file it came from.
    pub file: PathBuf,
}

/// The `record:` section of a topology.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordSpec {
    /// Where to write, unless `--record` says otherwise.
    pub path: Option<PathBuf>,
    /// Topics (`actor.port`); `None` records every topic.
    pub topics: Option<Vec<String>>,
}

/// A machine of a topology.
#[derive(Clone, Debug, PartialEq)]
pub struct HostSpec {
    /// Its name.
    pub name: String,
    /// zenoh endpoints it listens on.
    pub listen: Vec<String>,
    /// zenoh endpoints it connects to.
    pub connect: Vec<String>,
    /// Peer or router.
    pub mode: HostMode,
}

/// A process of a topology.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeSpec {
    /// Its name.
    pub name: String,
    /// The host it runs on.
    pub host: String,
    /// The actors it holds.
    pub actors: Vec<String>,
    /// What happens when it dies.
    pub restart: RestartPolicy,
}

/// When an actor ticks.
#[derive(Clone, Debug, PartialEq)]
pub enum Trigger {
    /// Periodically.
    Rate {
        /// Ticks per second.
        hz: f64,
        /// 1 / hz, rounded to nanoseconds.
        period: Duration,
        /// Time of the first tick (a phase within the period).
        offset: Duration,
    },
    /// When a message arrives on one of these inputs.
    On(Vec<String>),
}

/// An actor of a topology.
#[derive(Clone, Debug)]
pub struct ActorSpec {
    /// Its name.
    pub name: String,
    /// Its kind (a registry name).
    pub kind: String,
    /// Its execution class.
    pub class: ExecClass,
    /// When it ticks.
    pub trigger: Trigger,
    /// Simulated duration of one tick of an async actor in deterministic mode.
    pub compute_time: Duration,
    /// Realtime priority (SCHED_FIFO 1..=99), if asked for.
    pub priority: Option<u8>,
    /// CPU to pin to, if asked for.
    pub cpu: Option<usize>,
    /// What a periodic thread actor does when it falls a period behind.
    pub overrun: OverrunPolicy,
    /// The node holding it.
    pub node: String,
    /// Its raw, checked parameters.
    pub params: Node,
    /// Where it is declared.
    pub pos: Pos,
}

/// What carries a link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Carrier {
    /// Both ends in one process.
    InProcess,
    /// Different processes on one host: shared memory.
    Iceoryx2,
    /// Different hosts.
    Zenoh,
}

impl fmt::Display for Carrier {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Carrier::InProcess => "in-process",
            Carrier::Iceoryx2 => "iceoryx2",
            Carrier::Zenoh => "zenoh",
        })
    }
}

/// One connection `from_actor.from_port -> to_actor.to_port`.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// Publishing actor.
    pub from_actor: String,
    /// Its output port.
    pub from_port: String,
    /// Receiving actor.
    pub to_actor: String,
    /// Its input port.
    pub to_port: String,
    /// The message type both ends agree on.
    pub type_name: &'static str,
    /// What carries it.
    pub carrier: Carrier,
}

impl Topology {
    /// The actor named `name`.
    pub fn actor(&self, name: &str) -> Option<&ActorSpec> {
        self.actors.iter().find(|a| a.name == name)
    }
}

/// One problem in a topology file.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnostic {
    /// The file.
    pub file: PathBuf,
    /// Where.
    pub pos: Pos,
    /// What is wrong, and what was expected.
    pub message: String,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.file.display(), self.pos, self.message)
    }
}

/// Why a topology could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TopologyError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a valid topology.
    #[error("{}", display_all(.0))]
    Invalid(Vec<Diagnostic>),
}

fn display_all(diags: &[Diagnostic]) -> String {
    let lines: Vec<String> = diags.iter().map(|d| format!("error: {d}")).collect();
    lines.join("\n")
}

impl TopologyError {
    /// The diagnostics, if the file was read but is invalid.
    pub fn diagnostics(&self) -> &[Diagnostic] {
        match self {
            TopologyError::Invalid(d) => d,
            TopologyError::Io { .. } => &[],
        }
    }
}

/// Loads and checks the topology in `path` against the kinds of `registry`.
pub fn load(path: &Path, registry: &Registry) -> Result<Topology, TopologyError> {
    let io = |source| TopologyError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    let first = |message: String| {
        TopologyError::Invalid(vec![Diagnostic {
            file: path.to_owned(),
            pos: Pos { line: 1, col: 1 },
            message,
        }])
    };
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(first(format!(
            "file is larger than {} KiB; a topology file is small text",
            MAX_FILE_BYTES / 1024
        )));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        first(format!(
            "file is not UTF-8 text (invalid byte at offset {}); expected a YAML topology",
            e.utf8_error().valid_up_to()
        ))
    })?;
    if text.contains('\0') {
        return Err(first(
            "file contains NUL bytes; expected a YAML topology".into(),
        ));
    }
    parse_str(&text, path, registry)
}

/// Checks a topology given as text; `file` is used in diagnostics only.
pub fn parse_str(text: &str, file: &Path, registry: &Registry) -> Result<Topology, TopologyError> {
    validate::check(text, file, registry).map_err(TopologyError::Invalid)
}
