//! The registry of actor kinds: what `kind:` in a topology may name.
//!
//! Each entry knows its ports and parameter schema without building anything, so a topology is
//! checked completely (wiring, types, parameters) before a single actor exists.

use std::collections::BTreeMap;

use crate::actor::{Actor, DynActor, ParamError, Params};
use crate::port::{BuildError, PortSpec, Ports};
use crate::topology::de::{DeError, from_node};
use crate::topology::yaml::Node;

/// Why a kind's parameters were refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// Wrong shape: unknown field, wrong type, missing field.
    #[error(transparent)]
    Shape(DeError),
    /// Right shape, unacceptable value.
    #[error(transparent)]
    Value(ParamError),
}

type BuildFn = fn(&Node, &mut Ports) -> Result<Box<dyn DynActor>, BuildError>;

/// One registered kind.
pub struct KindInfo {
    /// The name topologies use, e.g. `demo.pid`.
    pub name: &'static str,
    /// One line on what the kind does.
    pub doc: &'static str,
    /// Its ports.
    pub ports: &'static [PortSpec],
    /// JSON Schema of its parameters.
    pub params_schema: fn() -> schemars::Schema,
    check: fn(&Node) -> Result<(), ParamsError>,
    build: BuildFn,
}

impl KindInfo {
    /// Checks parameters without building.
    pub fn check_params(&self, params: &Node) -> Result<(), ParamsError> {
        (self.check)(params)
    }

    /// Builds an actor of this kind.
    pub fn build(&self, params: &Node, ports: &mut Ports) -> Result<Box<dyn DynActor>, BuildError> {
        (self.build)(params, ports)
    }

    /// The port named `name`, if declared.
    pub fn port(&self, name: &str) -> Option<&'static PortSpec> {
        self.ports.iter().find(|p| p.name == name)
    }
}

fn parse_params<P: Params>(node: &Node) -> Result<P, ParamsError> {
    let params: P = from_node(node).map_err(ParamsError::Shape)?;
    params.validate().map_err(ParamsError::Value)?;
    Ok(params)
}

/// The kinds a runtime knows.
#[derive(Default)]
pub struct Registry {
    kinds: BTreeMap<&'static str, KindInfo>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers actor type `A` under `name`.
    ///
    /// # Panics
    /// If `name` is registered twice or `A` declares two ports with one name: both are
    /// programming errors caught by the first test that builds the registry.
    pub fn register<A: Actor>(&mut self, name: &'static str, doc: &'static str) -> &mut Self {
        for (i, p) in A::PORTS.iter().enumerate() {
            assert!(
                !A::PORTS[..i].iter().any(|q| q.name == p.name),
                "kind {name}: port `{}` declared twice",
                p.name
            );
        }
        let info = KindInfo {
            name,
            doc,
            ports: A::PORTS,
            params_schema: || schemars::schema_for!(A::Params),
            check: |node| parse_params::<A::Params>(node).map(|_| ()),
            build: |node, ports| {
                let params = parse_params::<A::Params>(node)
                    .map_err(|e| BuildError::Invalid(e.to_string()))?;
                Ok(Box::new(A::build(params, ports)?))
            },
        };
        assert!(
            self.kinds.insert(name, info).is_none(),
            "kind {name} registered twice"
        );
        self
    }

    /// The kind named `name`.
    pub fn get(&self, name: &str) -> Option<&KindInfo> {
        self.kinds.get(name)
    }

    /// All kinds, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = &KindInfo> {
        self.kinds.values()
    }

    /// The registered name closest to `name`, if any is close enough to be a likely typo.
    pub fn nearest(&self, name: &str) -> Option<&'static str> {
        nearest(name, self.kinds.keys().copied())
    }
}

/// The candidate closest to `name` by edit distance, if close enough to be a likely typo.
pub fn nearest<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .into_iter()
        .map(|c| (strsim::damerau_levenshtein(name, c), c))
        .filter(|(d, c)| *d <= (c.len().max(name.len()) / 3).max(2))
        .min()
        .map(|(_, c)| c)
}
