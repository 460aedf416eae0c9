//! What `runtime check` prints about a valid topology.

use std::fmt::Write;

use runtime_core::topology::{Topology, Trigger};

/// Actors (class, trigger, node) and links (type, transport) as aligned text.
pub fn render(t: &Topology) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "topology `{}` (seed {}, clock {:?}, {} hosts, {} nodes)",
        t.name,
        t.seed,
        t.clock,
        t.hosts.len(),
        t.nodes.len()
    );
    let _ = writeln!(s, "\nactors:");
    let _ = writeln!(
        s,
        "  {:<18} {:<24} {:<9} {:<22} {:<12}",
        "name", "kind", "class", "runs", "node@host"
    );
    for a in &t.actors {
        let runs = match &a.trigger {
            Trigger::Rate { hz, .. } => format!("{hz} Hz"),
            Trigger::On(ports) => format!("on {}", ports.join(", ")),
        };
        let host = t
            .nodes
            .iter()
            .find(|n| n.name == a.node)
            .map_or("?", |n| n.host.as_str());
        let _ = writeln!(
            s,
            "  {:<18} {:<24} {:<9} {:<22} {}@{}",
            a.name,
            a.kind,
            a.class.to_string(),
            runs,
            a.node,
            host
        );
    }
    let _ = writeln!(s, "\nlinks:");
    if t.links.is_empty() {
        let _ = writeln!(s, "  (none)");
    }
    for l in &t.links {
        let from = format!("{}.{}", l.from_actor, l.from_port);
        let to = format!("{}.{}", l.to_actor, l.to_port);
        let _ = writeln!(
            s,
            "  {from:<26} -> {to:<26} {:<18} via {}",
            l.type_name, l.carrier
        );
    }
    let zenoh: Vec<String> = t
        .nodes
        .iter()
        .filter_map(|n| {
            let c = runtime_core::exec::hosts::session_config(t, &n.name, None)?;
            let listen = if c.listen.is_empty() {
                "-".to_owned()
            } else {
                c.listen.join(" ")
            };
            let connect = if c.connect.is_empty() {
                "-".to_owned()
            } else {
                c.connect.join(" ")
            };
            let tls = if c.tls.is_some() {
                "TLS, access control"
            } else {
                "no TLS"
            };
            Some(format!(
                "  {:<12} listen {listen}; connect {connect} ({tls})",
                n.name
            ))
        })
        .collect();
    if !zenoh.is_empty() {
        let _ = writeln!(
            s,
            "
zenoh (links between hosts):"
        );
        for line in zenoh {
            let _ = writeln!(s, "{line}");
        }
    }
    s
}
