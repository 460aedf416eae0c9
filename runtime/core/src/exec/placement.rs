//! Which actors this process runs, and the fabric that connects them to the rest.
//!
//! A topology with one node runs whole in one process on the in-process transport. With
//! several nodes, each process (`runtime node FILE --node NAME`) builds only its own actors;
//! every topic with an end in another node of the host goes over iceoryx2, sized by a
//! [`TopicPlan`] that every process derives identically from the file, and every topic with an
//! end on another host goes over zenoh (see [`super::hosts`]).

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use super::{RunError, RunOptions, Taps, hosts};
use crate::registry::Registry;
use crate::topology::{Carrier, Topology};
use crate::transport::fabric::{Fabric, ZenohRoutes};
use crate::transport::inproc::InProcess;
use crate::transport::shm::{Iceoryx2, TopicPlan, WakeMode};
use crate::transport::zenoh::Zenoh;
use crate::transport::{InputMode, Tap, TopicKey};

/// The topics of `topology` that cross process boundaries, with their sizes.
pub fn shared_topics(topology: &Topology, registry: &Registry) -> HashMap<TopicKey, TopicPlan> {
    let mut plans: HashMap<TopicKey, TopicPlan> = HashMap::new();
    let crossing: HashSet<(&str, &str)> = topology
        .links
        .iter()
        .filter(|l| l.carrier == Carrier::Iceoryx2)
        .map(|l| (l.from_actor.as_str(), l.from_port.as_str()))
        .collect();
    for link in &topology.links {
        if !crossing.contains(&(link.from_actor.as_str(), link.from_port.as_str())) {
            continue;
        }
        let depth = topology
            .actor(&link.to_actor)
            .and_then(|a| registry.get(&a.kind))
            .and_then(|k| k.ports.iter().find(|p| p.name == link.to_port))
            .map_or(1, |p| match p.mode {
                InputMode::Latest => 1,
                InputMode::Queue(n) => n,
            });
        let key = TopicKey::new(&topology.name, &link.from_actor, &link.from_port);
        let plan = plans.entry(key).or_insert(TopicPlan {
            depth: 1,
            subscribers: 2,
        });
        plan.depth = plan.depth.max(depth);
        // Room for a restarted subscriber beside its not yet cleaned-up predecessor.
        plan.subscribers += 2;
    }
    plans
}

/// Builds the fabric of node `node` of `topology` (every topic in-process when `node` is
/// `None`), showing each publication to `taps`.
pub fn fabric(
    topology: &Topology,
    registry: &Registry,
    node: Option<&str>,
    taps: Vec<Arc<dyn Tap>>,
    wake_mode: WakeMode,
    options: &RunOptions,
) -> Result<Fabric, RunError> {
    let tap: Option<Arc<dyn Tap>> = (!taps.is_empty()).then(|| Arc::new(Taps(taps)) as _);
    let local = match &tap {
        Some(t) => InProcess::with_tap(Arc::clone(t)),
        None => InProcess::new(),
    };
    let Some(node) = node else {
        return Ok(Fabric::local(local));
    };
    if !topology.nodes.iter().any(|n| n.name == node) {
        return Err(RunError::UnknownNode(node.to_owned()));
    }
    let plans = shared_topics(topology, registry);
    let mut builder = Iceoryx2::builder(&format!("{}.{node}", topology.name))
        .plans(plans.clone())
        .wake_mode(wake_mode);
    if let Some(t) = tap {
        builder = builder.tap(t);
    }
    let shm = builder
        .build()
        .map_err(|e| RunError::Transport(e.to_string()))?;
    let fabric = Fabric::with_shm(local, shm, plans.into_keys().collect());
    let Some(config) = hosts::session_config(topology, node, options.certificates.as_deref())
    else {
        return Ok(fabric);
    };
    if crate::topology::hosts::runs_insecure(topology) {
        tracing::warn!(
            "links between hosts run WITHOUT TLS (`insecure: true`): anyone on the network can \
             read and inject messages"
        );
    }
    let routes = zenoh_routes(topology, registry, node, &config, wake_mode)?;
    Ok(fabric.with_zenoh(routes))
}

/// Opens node `node`'s zenoh session and lists what it sends to and reads from other hosts.
fn zenoh_routes(
    topology: &Topology,
    registry: &Registry,
    node: &str,
    config: &crate::transport::zenoh_config::SessionConfig,
    wake_mode: WakeMode,
) -> Result<ZenohRoutes, RunError> {
    let failed = |e: String| RunError::Transport(format!("node `{node}`: {e}"));
    if let Some(tls) = &config.tls {
        for file in [&tls.ca, &tls.cert, &tls.key] {
            if !file.is_file() {
                return Err(failed(format!(
                    "certificate file {} is missing: make the certificates with `runtime certs \
                     --out DIR --topology FILE` and name DIR under `security.certificates` or \
                     with --certs",
                    file.display()
                )));
            }
        }
    }
    let zconfig = config.build().map_err(failed)?;
    let node_of = |actor: &str| topology.actor(actor).map(|a| a.node.as_str());
    let (mut export, mut import) = (HashSet::new(), HashSet::new());
    let mut modes: HashMap<TopicKey, bool> = HashMap::new();
    for l in topology
        .links
        .iter()
        .filter(|l| l.carrier == Carrier::Zenoh)
    {
        let key = TopicKey::new(&topology.name, &l.from_actor, &l.from_port);
        if node_of(&l.from_actor) == Some(node) {
            export.insert(key.clone());
        }
        if node_of(&l.to_actor) == Some(node) {
            import.insert(key.clone());
        }
        let latest = topology
            .actor(&l.to_actor)
            .and_then(|a| registry.get(&a.kind))
            .and_then(|k| k.ports.iter().find(|p| p.name == l.to_port))
            .is_some_and(|p| p.mode == InputMode::Latest);
        *modes.entry(key).or_insert(true) &= latest;
    }
    // A deterministic run must lose nothing: every topic waits rather than drops there.
    let droppable = modes
        .into_iter()
        .filter(|(_, l)| *l && wake_mode == WakeMode::Threads)
        .map(|(k, _)| k);
    let mut zenoh = Zenoh::open(zconfig)
        .map_err(|e| failed(format!("{e}: {}", error_chain(&e))))?
        .droppable(droppable);
    if wake_mode == WakeMode::Polled {
        zenoh = zenoh.polled();
    }
    let presence = hosts::Presence::declare(zenoh.session(), topology, node).map_err(failed)?;
    Ok(ZenohRoutes {
        zenoh,
        export,
        import,
        keep: Some(Box::new(presence)),
    })
}

fn error_chain(e: &dyn std::error::Error) -> String {
    let mut out = Vec::new();
    let mut source = e.source();
    while let Some(s) = source {
        out.push(s.to_string());
        source = s.source();
    }
    out.join(": ")
}
