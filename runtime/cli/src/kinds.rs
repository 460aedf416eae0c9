//! What `runtime kinds` prints: every kind with its ports and parameters.
//!
//! Parameters come from each kind's JSON Schema (schemars), so the listing cannot drift from
//! what the topology loader accepts.

use std::fmt::Write;

use runtime_core::port::Direction;
use runtime_core::registry::{KindInfo, Registry};
use serde_json::Value;

/// All kinds, or only `only`.
pub fn render(registry: &Registry, only: Option<&str>) -> String {
    let mut s = String::new();
    for kind in registry.iter().filter(|k| only.is_none_or(|o| o == k.name)) {
        render_kind(&mut s, kind);
    }
    s
}

fn render_kind(s: &mut String, kind: &KindInfo) {
    let _ = writeln!(s, "{} — {}", kind.name, kind.doc);
    let _ = writeln!(s, "  ports:");
    for p in kind.ports {
        let (dir, mode) = match p.direction {
            Direction::In => (
                "in ",
                format!("{}{}", p.mode, if p.required { "" } else { ", optional" }),
            ),
            Direction::Out => ("out", String::new()),
        };
        let _ = writeln!(
            s,
            "    {dir} {:<16} {:<18} {:<16} {}",
            p.name, p.type_name, mode, p.doc
        );
    }
    let schema = (kind.params_schema)();
    let schema = schema.as_value();
    let props = schema.get("properties").and_then(Value::as_object);
    let required: Vec<&str> = schema
        .get("required")
        .and_then(Value::as_array)
        .map(|r| r.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let _ = writeln!(s, "  params:");
    match props {
        Some(props) if !props.is_empty() => {
            for (name, p) in props {
                let ty = type_of(p);
                let default = match p.get("default") {
                    Some(d) => format!("default {d}"),
                    None if required.contains(&name.as_str()) => "required".to_owned(),
                    None => "optional".to_owned(),
                };
                let doc = p.get("description").and_then(Value::as_str).unwrap_or("");
                let _ = writeln!(s, "    {name:<20} {ty:<14} {default:<16} {doc}");
            }
        }
        _ => {
            let _ = writeln!(s, "    (none)");
        }
    }
    s.push('\n');
}

fn type_of(p: &Value) -> String {
    match p.get("type") {
        Some(Value::String(t)) => t.clone(),
        Some(Value::Array(ts)) => ts
            .iter()
            .filter_map(Value::as_str)
            .filter(|t| *t != "null")
            .collect::<Vec<_>>()
            .join("|"),
        _ if p.get("$ref").is_some() => "object".to_owned(),
        _ if p.get("enum").is_some() => "enum".to_owned(),
        _ => "any".to_owned(),
    }
}
