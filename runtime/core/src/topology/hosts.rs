//! Hosts: what carries each link, and what a link between hosts needs to be safe.
//!
//! A link between two nodes of one host goes over iceoryx2; a link between hosts goes over
//! zenoh, and then the file must say how it is protected: `tls/` endpoints with a
//! `security:` section (certificates for mutual authentication, optional publisher
//! restrictions enforced by zenoh's access control), or `insecure: true` for plain TCP on a
//! trusted network. The same checks run after `--place NODE=HOST` moves a node.

use std::collections::HashMap;
use std::path::PathBuf;

use super::{Carrier, Topology};

/// The `security:` section of a topology.
#[derive(Clone, Debug, PartialEq)]
pub struct SecuritySpec {
    /// Folder with `ca.pem` and, per host, `<host>.pem` and `<host>.key` (see
    /// `runtime certs`); relative paths are taken from the working directory.
    pub certificates: PathBuf,
    /// Topics (`actor.port`) that only the listed hosts may publish.
    pub publishers: Vec<(String, Vec<String>)>,
}

/// The host of node `node`.
pub fn host_of<'a>(topology: &'a Topology, node: &str) -> Option<&'a str> {
    topology
        .nodes
        .iter()
        .find(|n| n.name == node)
        .map(|n| n.host.as_str())
}

/// Sets every link's carrier from the placement: same node in-process, same host iceoryx2,
/// otherwise zenoh.
pub fn assign_carriers(topology: &mut Topology) {
    let host_of_node: HashMap<&str, &str> = topology
        .nodes
        .iter()
        .map(|n| (n.name.as_str(), n.host.as_str()))
        .collect();
    let node_of: HashMap<&str, &str> = topology
        .actors
        .iter()
        .map(|a| (a.name.as_str(), a.node.as_str()))
        .collect();
    for l in &mut topology.links {
        let from = node_of.get(l.from_actor.as_str()).copied();
        let to = node_of.get(l.to_actor.as_str()).copied();
        l.carrier = if from == to {
            Carrier::InProcess
        } else if from.and_then(|n| host_of_node.get(n)) == to.and_then(|n| host_of_node.get(n)) {
            Carrier::Iceoryx2
        } else {
            Carrier::Zenoh
        };
    }
}

/// The protocol of an endpoint (`tls` in `tls/10.0.0.1:7447`).
pub fn protocol(endpoint: &str) -> &str {
    endpoint.split_once('/').map_or("", |(p, _)| p)
}

/// Why the links between hosts cannot run as placed, one sentence each (empty when they can).
pub fn crossing_problems(topology: &Topology) -> Vec<String> {
    let mut problems = Vec::new();
    let host = |actor: &str| {
        topology
            .actor(actor)
            .and_then(|a| host_of(topology, &a.node))
            .unwrap_or_default()
    };
    let spec = |name: &str| topology.hosts.iter().find(|h| h.name == name);
    let mut pairs: Vec<(&str, &str)> = Vec::new();
    for l in topology
        .links
        .iter()
        .filter(|l| l.carrier == Carrier::Zenoh)
    {
        let (a, b) = (host(&l.from_actor), host(&l.to_actor));
        let pair = if a < b { (a, b) } else { (b, a) };
        if !pairs.contains(&pair) {
            pairs.push(pair);
        }
    }
    for (a, b) in pairs {
        let (Some(ha), Some(hb)) = (spec(a), spec(b)) else {
            continue;
        };
        if ha.listen.is_empty() && hb.listen.is_empty() {
            problems.push(format!(
                "hosts `{a}` and `{b}` exchange messages but neither lists `listen:` endpoints"
            ));
            continue;
        }
        let endpoints: Vec<&String> = ha
            .listen
            .iter()
            .chain(&ha.connect)
            .chain(&hb.listen)
            .chain(&hb.connect)
            .collect();
        let plain: Vec<&&String> = endpoints.iter().filter(|e| protocol(e) != "tls").collect();
        if let Some(e) = plain.first() {
            if !topology.insecure {
                problems.push(format!(
                    "hosts `{a}` and `{b}` would exchange messages over `{e}` without TLS: use \
                     `tls/` endpoints and a `security:` section, or set `insecure: true`"
                ));
            }
        } else if topology.security.is_none() {
            problems.push(format!(
                "hosts `{a}` and `{b}` use `tls/` endpoints but there is no `security:` section \
                 naming the certificates"
            ));
        }
    }
    problems
}

/// Whether any link crosses hosts without TLS (a warning is printed when it runs).
pub fn runs_insecure(topology: &Topology) -> bool {
    topology.insecure
        && topology.links.iter().any(|l| l.carrier == Carrier::Zenoh)
        && topology
            .hosts
            .iter()
            .flat_map(|h| h.listen.iter().chain(&h.connect))
            .any(|e| protocol(e) != "tls")
}

impl Topology {
    /// Moves node `node` to host `host` (the `--place` override) and checks the links again.
    pub fn place(&mut self, node: &str, host: &str) -> Result<(), String> {
        if !self.hosts.iter().any(|h| h.name == host) {
            let known: Vec<&str> = self.hosts.iter().map(|h| h.name.as_str()).collect();
            return Err(format!(
                "--place {node}={host}: no host `{host}` (hosts: {})",
                known.join(", ")
            ));
        }
        let Some(spec) = self.nodes.iter_mut().find(|n| n.name == node) else {
            let known: Vec<&str> = self.nodes.iter().map(|n| n.name.as_str()).collect();
            return Err(format!(
                "--place {node}={host}: no node `{node}` (nodes: {})",
                known.join(", ")
            ));
        };
        spec.host = host.to_owned();
        assign_carriers(self);
        match crossing_problems(self).first() {
            Some(p) => Err(format!("--place {node}={host}: {p}")),
            None => Ok(()),
        }
    }
}
