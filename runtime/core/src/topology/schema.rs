//! Layer 2: the shape of a topology file, as serde types with unknown fields rejected.
//!
//! These types mirror the file one to one and keep positions ([`Spanned`]) where later layers
//! need them for their errors. The checked, resolved form is [`super::Topology`].

use std::fmt;

use serde::Deserialize;
use serde::de::{IgnoredAny, MapAccess, Visitor};

use super::de::Spanned;

/// The top level of a topology file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Doc {
    pub name: Spanned<String>,
    #[serde(default)]
    pub seed: Option<Spanned<u64>>,
    #[serde(default)]
    pub clock: Option<Spanned<ClockMode>>,
    #[serde(default)]
    pub duration_s: Option<Spanned<f64>>,
    #[serde(default)]
    pub hosts: Named<HostDecl>,
    #[serde(default)]
    pub nodes: Named<NodeDecl>,
    pub actors: Spanned<Named<ActorDecl>>,
    #[serde(default)]
    pub connections: Vec<Spanned<String>>,
    #[serde(default)]
    pub record: Option<RecordDecl>,
    #[serde(default)]
    pub security: Option<Spanned<SecurityDecl>>,
    #[serde(default)]
    pub insecure: Option<Spanned<bool>>,
}

/// How links between hosts are protected.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SecurityDecl {
    /// Folder with `ca.pem`, `<host>.pem` and `<host>.key`.
    pub certificates: Spanned<String>,
    /// `actor.port` -> the hosts that may publish it.
    #[serde(default)]
    pub publishers: Named<Vec<Spanned<String>>>,
}

/// What to record, and where.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RecordDecl {
    /// The MCAP file (relative to the working directory); `--record` overrides it.
    #[serde(default)]
    pub path: Option<Spanned<String>>,
    /// Topics as `actor.port`; all when absent.
    #[serde(default)]
    pub topics: Option<Vec<Spanned<String>>>,
}

/// Which clock a topology runs on by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Real time, threads and tokio.
    #[default]
    Wall,
    /// Simulated time, deterministic, one thread.
    Sim,
}

/// A machine.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct HostDecl {
    #[serde(default)]
    pub listen: Vec<Spanned<String>>,
    #[serde(default)]
    pub connect: Vec<Spanned<String>>,
    #[serde(default)]
    pub mode: Option<Spanned<HostMode>>,
}

/// How a host takes part in the zenoh network.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HostMode {
    /// Talks to its peers directly.
    #[default]
    Peer,
    /// Routes for others.
    Router,
}

/// A process.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct NodeDecl {
    #[serde(default)]
    pub host: Option<Spanned<String>>,
    pub actors: Vec<Spanned<String>>,
    #[serde(default)]
    pub restart: Option<Spanned<RestartPolicy>>,
}

/// What a periodic thread actor does when it falls a whole period behind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Drop the missed periods (counted as overruns) and go on from the next deadline.
    #[default]
    Skip,
    /// Run the missed periods back to back until the actor is on time again.
    CatchUp,
}

/// What the supervisor does when a node's process ends.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Leave it down.
    #[default]
    Never,
    /// Restart it if it failed.
    OnFailure,
    /// Restart it whenever it ends.
    Always,
}

/// An actor.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ActorDecl {
    pub kind: Spanned<String>,
    #[serde(default)]
    pub class: Option<Spanned<ExecClass>>,
    #[serde(default)]
    pub rate_hz: Option<Spanned<f64>>,
    #[serde(default)]
    pub offset_ms: Option<Spanned<f64>>,
    #[serde(default)]
    pub on: Option<Spanned<OneOrMany>>,
    #[serde(default)]
    pub compute_time_ms: Option<Spanned<f64>>,
    #[serde(default)]
    pub priority: Option<Spanned<u8>>,
    #[serde(default)]
    pub cpu: Option<Spanned<usize>>,
    #[serde(default)]
    pub overrun: Option<Spanned<OverrunPolicy>>,
    #[serde(default)]
    #[allow(dead_code)] // read by layer 5 from the tree, with positions
    pub params: Option<IgnoredAny>,
}

/// Where an actor runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecClass {
    /// Own periodic thread; later: SCHED_FIFO, pinning, deadline monitoring.
    Realtime,
    /// Own thread, rate- or event-driven.
    #[default]
    Thread,
    /// A tokio task, for slow work (planning, training).
    Async,
}

impl fmt::Display for ExecClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ExecClass::Realtime => "realtime",
            ExecClass::Thread => "thread",
            ExecClass::Async => "async",
        })
    }
}

/// A string or a list of strings.
#[derive(Debug, Default)]
pub(crate) struct OneOrMany(pub Vec<String>);

impl<'de> Deserialize<'de> for OneOrMany {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = OneOrMany;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an input port name or a list of them")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<OneOrMany, E> {
                Ok(OneOrMany(vec![s.to_owned()]))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<OneOrMany, A::Error> {
                let mut v = Vec::new();
                while let Some(s) = seq.next_element::<String>()? {
                    v.push(s);
                }
                Ok(OneOrMany(v))
            }
        }
        d.deserialize_any(V)
    }
}

/// A mapping of names to declarations, in file order, with the names' positions.
#[derive(Debug)]
pub(crate) struct Named<T>(pub Vec<(Spanned<String>, T)>);

impl<T> Default for Named<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Named<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Named<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a mapping of names to declarations")
            }
            fn visit_unit<E: serde::de::Error>(self) -> Result<Named<T>, E> {
                Ok(Named(Vec::new()))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Named<T>, A::Error> {
                let mut v = Vec::new();
                while let Some(entry) = map.next_entry::<Spanned<String>, T>()? {
                    v.push(entry);
                }
                Ok(Named(v))
            }
        }
        d.deserialize_map(V(std::marker::PhantomData))
    }
}
