//! A topology drawn as a graph: Graphviz DOT or Mermaid, for `runtime graph`.
//!
//! Actors are boxes grouped by node (process); edges are links labelled with their message
//! type, and drawn dashed when they cross processes or hosts.

use std::fmt::Write;

use crate::topology::{Carrier, Topology, Trigger};

fn label(t: &Topology, actor: &str) -> String {
    let Some(a) = t.actor(actor) else {
        return actor.to_owned();
    };
    let when = match &a.trigger {
        Trigger::Rate { hz, .. } => format!("{hz} Hz"),
        Trigger::On(ports) => format!("on {}", ports.join(", ")),
    };
    format!("{}\\n{} · {} · {}", a.name, a.kind, a.class, when)
}

/// Graphviz DOT.
pub fn dot(t: &Topology) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "digraph \"{}\" {{\n  rankdir=LR;\n  node [shape=box, fontname=\"monospace\"];",
        t.name
    );
    for node in &t.nodes {
        let _ = writeln!(
            s,
            "  subgraph \"cluster_{}\" {{\n    label=\"node {} @ {}\";",
            node.name, node.name, node.host
        );
        for a in &node.actors {
            let _ = writeln!(s, "    \"{a}\" [label=\"{}\"];", label(t, a));
        }
        let _ = writeln!(s, "  }}");
    }
    for l in &t.links {
        let style = if l.carrier == Carrier::InProcess {
            "solid"
        } else {
            "dashed"
        };
        let _ = writeln!(
            s,
            "  \"{}\" -> \"{}\" [label=\"{} → {}\\n{} ({})\", style={style}];",
            l.from_actor, l.to_actor, l.from_port, l.to_port, l.type_name, l.carrier
        );
    }
    s.push_str("}\n");
    s
}

/// Mermaid flowchart.
pub fn mermaid(t: &Topology) -> String {
    let mut s = String::from("flowchart LR\n");
    for node in &t.nodes {
        let _ = writeln!(
            s,
            "  subgraph {}[\"node {} @ {}\"]",
            node.name, node.name, node.host
        );
        for a in &node.actors {
            let _ = writeln!(s, "    {a}[\"{}\"]", label(t, a).replace("\\n", "<br/>"));
        }
        let _ = writeln!(s, "  end");
    }
    for l in &t.links {
        let arrow = if l.carrier == Carrier::InProcess {
            "-->"
        } else {
            "-.->"
        };
        let _ = writeln!(
            s,
            "  {} {arrow}|\"{}→{} {}\"| {}",
            l.from_actor, l.from_port, l.to_port, l.type_name, l.to_actor
        );
    }
    s
}
