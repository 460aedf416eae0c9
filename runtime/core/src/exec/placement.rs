//! Which actors this process runs, and the fabric that connects them to the rest.
//!
//! A topology with one node runs whole in one process on the in-process transport. With
//! several nodes, each process (`runtime node FILE --node NAME`) builds only its own actors;
//! every topic with an end in another node of the host goes over iceoryx2, sized by a
//! [`TopicPlan`] that every process derives identically from the file.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use super::{RunError, Taps};
use crate::registry::Registry;
use crate::topology::{Carrier, Topology};
use crate::transport::fabric::Fabric;
use crate::transport::inproc::InProcess;
use crate::transport::shm::{Iceoryx2, TopicPlan, WakeMode};
use crate::transport::{InputMode, Tap, TopicKey};

/// The topics of `topology` that cross process boundaries, with their sizes.
pub fn shared_topics(topology: &Topology, registry: &Registry) -> HashMap<TopicKey, TopicPlan> {
    let mut plans: HashMap<TopicKey, TopicPlan> = HashMap::new();
    let crossing: HashSet<(&str, &str)> = topology
        .links
        .iter()
        .filter(|l| l.carrier != Carrier::InProcess)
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
    let mine = |actor: &str| topology.actor(actor).is_some_and(|a| a.node == node);
    if let Some(l) = topology
        .links
        .iter()
        .find(|l| l.carrier == Carrier::Zenoh && (mine(&l.from_actor) || mine(&l.to_actor)))
    {
        return Err(RunError::Transport(format!(
            "link {}.{} -> {}.{} crosses hosts, and this build has no zenoh transport yet",
            l.from_actor, l.from_port, l.to_actor, l.to_port
        )));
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
    Ok(Fabric::with_shm(local, shm, plans.into_keys().collect()))
}
