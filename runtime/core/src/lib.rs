//! The runtime's core: run robot control systems as graphs of actors.
//!
//! Map of the crate:
//! - [`message`]: fixed-layout messages (zero-copy for iceoryx2, bytes for zenoh) and blobs.
//! - [`actor`]: the [`Actor`] trait, its [`Context`] (time, seeded randomness, run requests).
//! - [`port`]: typed [`Input`]s and [`Output`]s and the port declarations of a kind.
//! - [`registry`]: the actor kinds a topology may name.
//! - [`transport`]: the transport contract, the in-process and iceoryx2 transports, the fabric
//!   that routes topics between them, the conformance suite.
//! - [`topology`]: topology files — YAML with positions, validation in layers.
//! - [`exec`]: the deterministic, wall-clock and lockstep executors; which actors a process runs.
//! - [`record`], [`report`]: recordings of topics to MCAP; reports (figures as data, tables).
//! - [`clock`], [`trace`]: time as actors see it; the trace digest of deterministic runs.
//! - [`metrics`]: wall-clock measurements for reports, kept out of messages.
//! - [`status`]: live per-actor counters, published for `runtime status`.
//! - [`graph`]: a topology as Graphviz DOT or Mermaid.

// Lets `message!` name this crate as `runtime_core` both here and downstream.
extern crate self as runtime_core;

pub mod actor;
pub mod clock;
pub mod exec;
pub mod graph;
pub mod message;
pub mod metrics;
pub mod port;
pub mod record;
pub mod registry;
pub mod report;
pub mod status;
pub mod swap;
pub mod topology;
pub mod trace;
pub mod transport;

pub use actor::{Actor, ActorError, Context, ParamError, Params};
pub use clock::{Clock, Time};
pub use message::{Blob, Header, Message};
pub use port::{BuildError, Input, Output, PortSpec, Ports};
pub use registry::Registry;
pub use topology::Topology;
