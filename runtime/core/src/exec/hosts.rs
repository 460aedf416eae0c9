//! The zenoh side of a node: its session, its endpoints, and who it waits for.
//!
//! zenoh peers do not relay for each other, so every node that exchanges messages with another
//! host opens its own session with direct links to the nodes it talks to. Endpoints follow
//! from the file, identically on every machine: the k-th such node of a host (file order,
//! from 0) listens on its host's `listen:` endpoints with the port raised by k, and connects
//! to its partners on hosts listed *earlier* in `hosts:` (so each pair has one link). A
//! host's `connect:` endpoints (a router, say) are added as written.
//!
//! Each node declares a liveliness token `rt/<topology>/@node/<node>` and watches its
//! partners' tokens, so it can say whom it is waiting for and when they join or leave.

use std::collections::{BTreeSet, HashSet};
use std::path::Path;
use std::sync::{Arc, Mutex};

use serde_json::{Value, json};
use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::topology::hosts::host_of;
use crate::topology::{Carrier, HostMode, Topology};
use crate::transport::TopicKey;
use crate::transport::zenoh::key_expr;
use crate::transport::zenoh_config::{Mode, SessionConfig, TlsFiles};

/// The nodes that exchange messages with node `node` across hosts, with their hosts.
pub fn partners(topology: &Topology, node: &str) -> BTreeSet<(String, String)> {
    let node_of = |actor: &str| topology.actor(actor).map(|a| a.node.as_str());
    let mut out = BTreeSet::new();
    for l in topology
        .links
        .iter()
        .filter(|l| l.carrier == Carrier::Zenoh)
    {
        let (from, to) = (node_of(&l.from_actor), node_of(&l.to_actor));
        let other = match (from, to) {
            (Some(f), Some(t)) if f == node => t,
            (Some(f), Some(t)) if t == node => f,
            _ => continue,
        };
        let host = host_of(topology, other).unwrap_or_default();
        out.insert((other.to_owned(), host.to_owned()));
    }
    out
}

/// The nodes of `host` that need a zenoh session, in file order.
fn zenoh_nodes<'a>(topology: &'a Topology, host: &str) -> Vec<&'a str> {
    topology
        .nodes
        .iter()
        .filter(|n| n.host == host && !partners(topology, &n.name).is_empty())
        .map(|n| n.name.as_str())
        .collect()
}

/// `endpoint` with its port raised by `by` (`tcp/10.0.0.1:7447` + 1 = `tcp/10.0.0.1:7448`).
pub fn offset_port(endpoint: &str, by: u16) -> Option<String> {
    let (main, params) = match endpoint.split_once('#') {
        Some((m, p)) => (m, Some(p)),
        None => (endpoint, None),
    };
    let (addr, port) = main.rsplit_once(':')?;
    let port: u16 = port.parse().ok()?;
    let moved = format!("{addr}:{}", port.checked_add(by)?);
    Some(match params {
        Some(p) => format!("{moved}#{p}"),
        None => moved,
    })
}

/// The endpoints node `node` listens on.
pub fn listen_endpoints(topology: &Topology, node: &str) -> Vec<String> {
    let Some(host) = host_of(topology, node) else {
        return Vec::new();
    };
    let Some(k) = zenoh_nodes(topology, host).iter().position(|n| *n == node) else {
        return Vec::new();
    };
    let spec = topology.hosts.iter().find(|h| h.name == host);
    spec.map(|h| {
        h.listen
            .iter()
            .filter_map(|e| offset_port(e, k as u16))
            .collect()
    })
    .unwrap_or_default()
}

/// The session configuration of node `node`, or `None` when it talks to no other host.
/// `certificates` overrides the folder named in the file.
pub fn session_config(
    topology: &Topology,
    node: &str,
    certificates: Option<&Path>,
) -> Option<SessionConfig> {
    let partners = partners(topology, node);
    if partners.is_empty() {
        return None;
    }
    let host = host_of(topology, node)?;
    let spec = topology.hosts.iter().find(|h| h.name == host)?;
    let host_rank = |h: &str| topology.hosts.iter().position(|s| s.name == h);
    let mut connect: Vec<String> = spec.connect.clone();
    for (other, other_host) in &partners {
        if host_rank(other_host) < host_rank(host) {
            connect.extend(listen_endpoints(topology, other));
        }
    }
    let mut config = SessionConfig::peer(listen_endpoints(topology, node), connect);
    config.mode = match spec.mode {
        HostMode::Peer => Mode::Peer,
        HostMode::Router => Mode::Router,
    };
    secure(&mut config, topology, host, certificates);
    Some(config)
}

/// Adds `host`'s certificates and the topology's access control to `config`, if the topology
/// has a `security:` section.
fn secure(
    config: &mut SessionConfig,
    topology: &Topology,
    host: &str,
    certificates: Option<&Path>,
) {
    if let Some(sec) = &topology.security {
        let dir = certificates.unwrap_or(&sec.certificates);
        config.tls = Some(TlsFiles {
            ca: dir.join("ca.pem"),
            cert: dir.join(format!("{host}.pem")),
            key: dir.join(format!("{host}.key")),
        });
        config.access_control = Some(access_control(topology));
    }
}

/// The host whose `runtime up` coordinates a deterministic run: that of the first node.
pub fn coordinator_host(topology: &Topology) -> &str {
    topology.nodes.first().map_or("", |n| n.host.as_str())
}

/// The session of the lockstep coordinator on `host`: it connects to every node of the other
/// hosts.
pub fn coordinator_config(
    topology: &Topology,
    host: &str,
    certificates: Option<&Path>,
) -> SessionConfig {
    let connect = topology
        .nodes
        .iter()
        .filter(|n| n.host != host)
        .flat_map(|n| listen_endpoints(topology, &n.name))
        .collect();
    let mut config = SessionConfig::peer(Vec::new(), connect);
    secure(&mut config, topology, host, certificates);
    config
}

/// zenoh access control for `topology`: only its hosts' certificates may take part, and each
/// topic under `security.publishers` is accepted only from the hosts listed for it.
pub fn access_control(topology: &Topology) -> Value {
    let name = &topology.name;
    let hosts: Vec<&str> = topology.hosts.iter().map(|h| h.name.as_str()).collect();
    let everything = [
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "declare_queryable",
        "reply",
        "liveliness_token",
        "declare_liveliness_subscriber",
        "liveliness_query",
    ];
    let mut rules = vec![json!({
        "id": "topology",
        "permission": "allow",
        "flows": ["ingress", "egress"],
        "messages": everything,
        "key_exprs": [
            format!("rt/{name}/**"),
            format!("rt/{name}/*/*/@pub/*"),
            format!("rt/{name}/@node/*"),
            format!("rt/{name}/@lockstep/**"),
            format!("rt/{name}/@coordinator"),
            format!("rt/{name}/@status/*"),
        ],
    })];
    let subjects: Vec<Value> = hosts
        .iter()
        .map(|h| json!({ "id": h, "cert_common_names": [h], "link_protocols": ["tls"] }))
        .collect();
    let mut policies = vec![json!({ "id": "hosts", "rules": ["topology"], "subjects": hosts })];
    for (i, (topic, allowed)) in topology
        .security
        .iter()
        .flat_map(|s| &s.publishers)
        .enumerate()
    {
        let Some((actor, port)) = topic.split_once('.') else {
            continue;
        };
        let denied: Vec<&str> = hosts
            .iter()
            .copied()
            .filter(|h| !allowed.iter().any(|a| a == h))
            .collect();
        if denied.is_empty() {
            continue;
        }
        let key = key_expr(&TopicKey::new(name, actor, port));
        let id = format!("publish-{i}");
        rules.push(json!({
            "id": id,
            "permission": "deny",
            "flows": ["ingress"],
            "messages": ["put", "reply", "declare_queryable"],
            "key_exprs": [key.clone(), format!("{key}/@pub/*")],
        }));
        policies.push(json!({ "id": format!("{id}-hosts"), "rules": [id], "subjects": denied }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// This node's presence on the network: its token, and a watch on its partners.
pub struct Presence {
    _token: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
    joined: Arc<Mutex<HashSet<String>>>,
}

impl Presence {
    /// Declares node `node` and starts logging its partners' arrivals and departures.
    pub fn declare(
        session: &zenoh::Session,
        topology: &Topology,
        node: &str,
    ) -> Result<Self, String> {
        let name = &topology.name;
        let token = session
            .liveliness()
            .declare_token(format!("rt/{name}/@node/{node}"))
            .wait()
            .map_err(|e| format!("zenoh liveliness: {e}"))?;
        let partners = partners(topology, node);
        for (other, host) in &partners {
            tracing::info!("waiting for remote node `{other}` on host `{host}`");
        }
        let joined: Arc<Mutex<HashSet<String>>> = Arc::default();
        let seen = Arc::clone(&joined);
        let prefix = format!("rt/{name}/@node/");
        let watch = session
            .liveliness()
            .declare_subscriber(format!("rt/{name}/@node/*"))
            .history(true)
            .callback(move |s| {
                let Some(other) = s.key_expr().as_str().strip_prefix(&prefix) else {
                    return;
                };
                let Some((_, host)) = partners.iter().find(|(n, _)| n == other) else {
                    return;
                };
                let mut seen = seen.lock().unwrap_or_else(|p| p.into_inner());
                match s.kind() {
                    SampleKind::Put if seen.insert(other.to_owned()) => {
                        tracing::info!("remote node `{other}` on host `{host}` connected");
                    }
                    SampleKind::Delete if seen.remove(other) => {
                        tracing::warn!("remote node `{other}` on host `{host}` disconnected");
                    }
                    _ => {}
                }
            })
            .wait()
            .map_err(|e| format!("zenoh liveliness: {e}"))?;
        Ok(Self {
            _token: token,
            _watch: watch,
            joined,
        })
    }

    /// The partners connected now.
    pub fn joined(&self) -> HashSet<String> {
        self.joined
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}
