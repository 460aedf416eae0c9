//! Layers 3 to 5 of topology checking (see [`super`]): names and wiring, placement, parameters.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::de::{Spanned, from_node};
use super::schema::{ActorDecl, Doc, ExecClass};
use super::yaml::{self, Node, Pos, Value};
use super::{
    ActorSpec, Carrier, Diagnostic, HostSpec, Link, NodeSpec, RecordSpec, SecuritySpec, Topology,
    Trigger, hosts,
};
use crate::port::Direction;
use crate::registry::{ParamsError, Registry, nearest};

/// Highest rate accepted: above this no executor keeps up and a typo is likelier.
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// Default simulated compute time of an async actor's tick.
pub const DEFAULT_COMPUTE_TIME: Duration = Duration::from_millis(10);
/// Name of the implicit node when a topology declares none.
pub const DEFAULT_NODE: &str = "main";
/// Name of the implicit host when a topology declares none.
pub const DEFAULT_HOST: &str = "local";

struct Diags<'a> {
    file: &'a Path,
    list: Vec<Diagnostic>,
}

impl Diags<'_> {
    fn push(&mut self, pos: Pos, message: impl Into<String>) {
        self.list.push(Diagnostic {
            file: self.file.to_owned(),
            pos,
            message: message.into(),
        });
    }
    fn layer_done(&mut self) -> Result<(), Vec<Diagnostic>> {
        if self.list.is_empty() {
            Ok(())
        } else {
            Err(std::mem::take(&mut self.list))
        }
    }
}

fn is_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

const NAME_RULE: &str = "letters, digits, `_` and `-`, at most 64 characters";

/// Runs every layer over `text`.
pub(crate) fn check(
    text: &str,
    file: &Path,
    registry: &Registry,
) -> Result<Topology, Vec<Diagnostic>> {
    let mut d = Diags {
        file,
        list: Vec::new(),
    };
    // Layer 1: text.
    let root = match yaml::parse(text) {
        Ok(Some(root)) => root,
        Ok(None) => {
            d.push(
                Pos { line: 1, col: 1 },
                "file is empty; expected a topology mapping with `name` and `actors`",
            );
            return Err(d.list);
        }
        Err(e) => {
            d.push(e.pos, e.message);
            return Err(d.list);
        }
    };
    if !matches!(root.value, Value::Map(_)) {
        d.push(
            root.pos,
            format!(
                "expected a topology mapping with `name` and `actors` at the top level, found {}",
                root.value.describe()
            ),
        );
        return Err(d.list);
    }
    // Layer 2: schema.
    let doc: Doc = match from_node(&root) {
        Ok(doc) => doc,
        Err(e) => {
            d.push(e.pos.unwrap_or(root.pos), e.message);
            return Err(d.list);
        }
    };
    // Layer 3: names and wiring.
    let (actors, links) = names_and_wiring(&doc, &root, registry, &mut d);
    d.layer_done()?;
    // Layer 4: placement.
    let (hosts, nodes, placement) = placement(&doc, &mut d);
    d.layer_done()?;
    let mut actors = actors;
    for a in &mut actors {
        a.node = placement
            .get(&a.name)
            .cloned()
            .unwrap_or_else(|| DEFAULT_NODE.to_owned());
    }
    // Layer 5: parameters.
    for a in &actors {
        let Some(kind) = registry.get(&a.kind) else {
            continue;
        };
        if let Err(e) = kind.check_params(&a.params) {
            let (pos, message) = match e {
                ParamsError::Shape(e) => (e.pos.unwrap_or(a.params.pos), e.message),
                ParamsError::Value(e) => {
                    let path: Vec<String> = e.field.split('.').map(str::to_owned).collect();
                    (
                        a.params.find_path(&path).map_or(a.params.pos, |n| n.pos),
                        e.to_string(),
                    )
                }
            };
            d.push(pos, format!("actor `{}` ({}): {message}", a.name, a.kind));
        }
    }
    d.layer_done()?;

    let record = doc.record.as_ref().map(|r| RecordSpec {
        path: r.path.as_ref().map(|p| PathBuf::from(&p.value)),
        topics: r
            .topics
            .as_ref()
            .map(|t| t.iter().map(|s| s.value.clone()).collect()),
    });
    if let Some(topics) = doc.record.as_ref().and_then(|r| r.topics.as_ref()) {
        for t in topics {
            let output = t.value.split_once('.').and_then(|(actor, port)| {
                let kind = actors.iter().find(|a| a.name == actor)?.kind.clone();
                registry
                    .get(&kind)?
                    .ports
                    .iter()
                    .find(|p| p.name == port && p.direction == Direction::Out)
            });
            if output.is_none() {
                d.push(
                    t.pos,
                    format!(
                        "`record` topic `{}` is not an output of an actor (expected `actor.port`)",
                        t.value
                    ),
                );
            }
        }
    }
    d.layer_done()?;
    let duration = doc
        .duration_s
        .as_ref()
        .map(|s| Duration::from_secs_f64(s.value));
    let security = security(&doc, &actors, registry, &mut d);
    let mut topology = Topology {
        record,
        security,
        insecure: doc.insecure.as_ref().is_some_and(|i| i.value),
        name: doc.name.value.clone(),
        seed: doc.seed.map_or(0, |s| s.value),
        clock: doc.clock.map_or_else(Default::default, |c| c.value),
        duration,
        hosts,
        nodes,
        actors,
        links,
        file: file.to_owned(),
    };
    hosts::assign_carriers(&mut topology);
    let at = doc
        .insecure
        .as_ref()
        .map(|i| i.pos)
        .or(doc.security.as_ref().map(|s| s.pos))
        .or(doc.hosts.0.first().map(|(n, _)| n.pos))
        .unwrap_or_default();
    for problem in hosts::crossing_problems(&topology) {
        d.push(at, problem);
    }
    d.layer_done()?;
    Ok(topology)
}

/// Reads the `security:` section: known hosts, outputs that exist.
fn security(
    doc: &Doc,
    actors: &[ActorSpec],
    registry: &Registry,
    d: &mut Diags<'_>,
) -> Option<SecuritySpec> {
    let sec = &doc.security.as_ref()?.value;
    let hosts: Vec<&str> = doc.hosts.0.iter().map(|(n, _)| n.value.as_str()).collect();
    let mut publishers = Vec::new();
    for (topic, allowed) in &sec.publishers.0 {
        let output = topic.value.split_once('.').and_then(|(actor, port)| {
            let kind = &actors.iter().find(|a| a.name == actor)?.kind;
            registry
                .get(kind)?
                .ports
                .iter()
                .find(|p| p.name == port && p.direction == Direction::Out)
        });
        if output.is_none() {
            d.push(
                topic.pos,
                format!(
                    "`security.publishers` topic `{}` is not an output of an actor (expected `actor.port`)",
                    topic.value
                ),
            );
        }
        for h in allowed {
            if !hosts.contains(&h.value.as_str()) {
                let hint = nearest(&h.value, hosts.iter().copied())
                    .map(|n| format!("; did you mean `{n}`?"))
                    .unwrap_or_default();
                d.push(h.pos, format!("unknown host `{}`{hint}", h.value));
            }
        }
        publishers.push((
            topic.value.clone(),
            allowed.iter().map(|h| h.value.clone()).collect(),
        ));
    }
    Some(SecuritySpec {
        certificates: PathBuf::from(&sec.certificates.value),
        publishers,
    })
}

fn positive_finite(d: &mut Diags<'_>, v: &Spanned<f64>, what: &str) -> bool {
    if v.value.is_finite() && v.value > 0.0 {
        true
    } else {
        d.push(
            v.pos,
            format!("`{what}` must be a finite number > 0, found {}", v.value),
        );
        false
    }
}

fn names_and_wiring(
    doc: &Doc,
    root: &Node,
    registry: &Registry,
    d: &mut Diags<'_>,
) -> (Vec<ActorSpec>, Vec<Link>) {
    if !is_name(&doc.name.value) {
        d.push(
            doc.name.pos,
            format!(
                "topology name `{}` is not valid: use {NAME_RULE}",
                doc.name.value
            ),
        );
    }
    if let Some(dur) = &doc.duration_s {
        positive_finite(d, dur, "duration_s");
    }
    if doc.actors.value.0.is_empty() {
        d.push(
            doc.actors.pos,
            "`actors` is empty; a topology needs at least one actor",
        );
    }
    let actors_node = root.get("actors");
    let mut actors = Vec::new();
    for (name, decl) in &doc.actors.value.0 {
        if !is_name(&name.value) {
            d.push(
                name.pos,
                format!("actor name `{}` is not valid: use {NAME_RULE}", name.value),
            );
        }
        let params = actors_node
            .and_then(|n| n.get(&name.value))
            .and_then(|n| n.get("params"))
            .filter(|p| !matches!(p.value, Value::Null))
            .cloned()
            .unwrap_or_else(|| Node::empty_map(name.pos));
        if let Some(spec) = actor_spec(&name.value, name.pos, decl, params, registry, d) {
            actors.push(spec);
        }
    }
    let links = wiring(doc, registry, d);
    (actors, links)
}

fn actor_spec(
    name: &str,
    pos: Pos,
    decl: &ActorDecl,
    params: Node,
    registry: &Registry,
    d: &mut Diags<'_>,
) -> Option<ActorSpec> {
    let Some(kind) = registry.get(&decl.kind.value) else {
        let hint = registry
            .nearest(&decl.kind.value)
            .map(|n| format!("; did you mean `{n}`?"))
            .unwrap_or_default();
        d.push(
            decl.kind.pos,
            format!(
                "unknown actor kind `{}`{hint} (`runtime kinds` lists them)",
                decl.kind.value
            ),
        );
        return None;
    };
    let class = decl.class.as_ref().map_or(ExecClass::Thread, |c| c.value);
    let trigger = match (&decl.rate_hz, &decl.on) {
        (Some(_), Some(on)) => {
            d.push(
                on.pos,
                format!("actor `{name}` has both `rate_hz` and `on`; give one of them"),
            );
            return None;
        }
        (None, None) => {
            d.push(
                pos,
                format!("actor `{name}` needs `rate_hz` (periodic) or `on` (event-driven)"),
            );
            return None;
        }
        (Some(rate), None) => {
            if !positive_finite(d, rate, "rate_hz") {
                return None;
            }
            if rate.value > MAX_RATE_HZ {
                d.push(
                    rate.pos,
                    format!(
                        "`rate_hz` {} is above the maximum of {MAX_RATE_HZ}",
                        rate.value
                    ),
                );
                return None;
            }
            let period = Duration::from_nanos((1e9 / rate.value).round() as u64);
            let offset = match &decl.offset_ms {
                None => Duration::ZERO,
                Some(o)
                    if o.value.is_finite()
                        && o.value >= 0.0
                        && o.value * 1e6 < period.as_nanos() as f64 =>
                {
                    Duration::from_secs_f64(o.value / 1000.0)
                }
                Some(o) => {
                    d.push(
                        o.pos,
                        format!(
                            "`offset_ms` must be >= 0 and less than the period ({} ms), found {}",
                            period.as_secs_f64() * 1e3,
                            o.value
                        ),
                    );
                    Duration::ZERO
                }
            };
            Trigger::Rate {
                hz: rate.value,
                period,
                offset,
            }
        }
        (None, Some(on)) => {
            if let Some(o) = &decl.offset_ms {
                d.push(
                    o.pos,
                    "`offset_ms` applies to periodic actors (`rate_hz`) only",
                );
            }
            if on.value.0.is_empty() {
                d.push(on.pos, "`on` is empty; name at least one input port");
            }
            for port in &on.value.0 {
                match kind.port(port) {
                    Some(p) if p.direction == Direction::In => {}
                    Some(_) => d.push(on.pos, format!("`on: {port}`: `{port}` is an output of `{name}`; `on` names an input port")),
                    None => {
                        let inputs = kind.ports.iter().filter(|p| p.direction == Direction::In).map(|p| p.name);
                        let hint = nearest(port, inputs).map(|n| format!("; did you mean `{n}`?")).unwrap_or_default();
                        d.push(on.pos, format!("`on: {port}`: kind `{}` has no input `{port}`{hint}", kind.name));
                    }
                }
            }
            Trigger::On(on.value.0.clone())
        }
    };
    if class == ExecClass::Realtime && !matches!(trigger, Trigger::Rate { .. }) {
        d.push(
            pos,
            format!("realtime actor `{name}` must be periodic: give `rate_hz`"),
        );
    }
    if let Some(p) = &decl.priority {
        if class != ExecClass::Realtime {
            d.push(p.pos, "`priority` applies to realtime actors only");
        } else if !(1..=99).contains(&p.value) {
            d.push(
                p.pos,
                format!("`priority` must be 1..=99 (SCHED_FIFO), found {}", p.value),
            );
        }
    }
    if let Some(o) = &decl.overrun
        && (class == ExecClass::Async || !matches!(trigger, Trigger::Rate { .. }))
    {
        d.push(
            o.pos,
            "`overrun` applies to periodic realtime and thread actors only",
        );
    }
    let compute_time = match &decl.compute_time_ms {
        None => DEFAULT_COMPUTE_TIME,
        Some(c) if class != ExecClass::Async => {
            d.push(c.pos, "`compute_time_ms` applies to async actors only");
            DEFAULT_COMPUTE_TIME
        }
        Some(c) if !(c.value.is_finite() && c.value >= 0.0) => {
            d.push(
                c.pos,
                format!(
                    "`compute_time_ms` must be a finite number >= 0, found {}",
                    c.value
                ),
            );
            DEFAULT_COMPUTE_TIME
        }
        Some(c) => Duration::from_secs_f64(c.value / 1000.0),
    };
    Some(ActorSpec {
        name: name.to_owned(),
        kind: kind.name.to_owned(),
        class,
        trigger,
        compute_time,
        priority: decl.priority.as_ref().map(|p| p.value),
        cpu: decl.cpu.as_ref().map(|c| c.value),
        overrun: decl.overrun.as_ref().map(|o| o.value).unwrap_or_default(),
        node: String::new(),
        params,
        pos,
    })
}

/// Splits `actor.port` into its halves.
fn endpoint(s: &str) -> Option<(&str, &str)> {
    let (a, p) = s.trim().split_once('.')?;
    (!a.is_empty() && !p.is_empty()).then_some((a, p))
}

fn wiring(doc: &Doc, registry: &Registry, d: &mut Diags<'_>) -> Vec<Link> {
    let kinds: HashMap<&str, &str> = doc
        .actors
        .value
        .0
        .iter()
        .map(|(n, a)| (n.value.as_str(), a.kind.value.as_str()))
        .collect();
    let mut links = Vec::new();
    let mut sources: HashMap<(String, String), Pos> = HashMap::new();
    for conn in &doc.connections {
        let Some((from, to)) = conn.value.split_once("->") else {
            d.push(
                conn.pos,
                format!(
                    "connection `{}` is not of the form `actor.output -> actor.input`",
                    conn.value
                ),
            );
            continue;
        };
        let (Some(from), Some(to)) = (endpoint(from), endpoint(to)) else {
            d.push(
                conn.pos,
                format!(
                    "connection `{}` is not of the form `actor.output -> actor.input`",
                    conn.value
                ),
            );
            continue;
        };
        // The input counts as connected as soon as its own end is valid, so that an error at
        // the other end is not echoed as "required but not connected".
        let to_is_input = kinds
            .get(to.0)
            .and_then(|k| registry.get(k))
            .and_then(|k| k.port(to.1))
            .is_some_and(|p| p.direction == Direction::In);
        let to_kind_unknown = kinds.get(to.0).is_some_and(|k| registry.get(k).is_none());
        if (to_is_input || to_kind_unknown)
            && let Some(first) = sources.insert((to.0.to_owned(), to.1.to_owned()), conn.pos)
        {
            d.push(
                conn.pos,
                format!(
                    "input `{}.{}` is already connected at {first}; an input has one source",
                    to.0, to.1
                ),
            );
            continue;
        }
        let ends = [
            (from, Direction::Out, "output"),
            (to, Direction::In, "input"),
        ];
        let mut resolved = Vec::new();
        for ((actor, port), direction, what) in ends {
            let Some(kind_name) = kinds.get(actor) else {
                let hint = nearest(actor, kinds.keys().copied())
                    .map(|n| format!("; did you mean `{n}`?"))
                    .unwrap_or_default();
                d.push(
                    conn.pos,
                    format!(
                        "connection `{}`: no actor named `{actor}`{hint}",
                        conn.value.trim()
                    ),
                );
                continue;
            };
            let Some(kind) = registry.get(kind_name) else {
                continue;
            }; // reported with the actor
            match kind.port(port) {
                Some(p) if p.direction == direction => resolved.push(p),
                Some(_) => d.push(
                    conn.pos,
                    format!(
                        "connection `{}`: `{actor}.{port}` is not an {what}",
                        conn.value.trim()
                    ),
                ),
                None => {
                    let candidates = kind
                        .ports
                        .iter()
                        .filter(|p| p.direction == direction)
                        .map(|p| p.name);
                    let names: Vec<&str> = candidates.clone().collect();
                    let hint = nearest(port, candidates)
                        .map(|n| format!("; did you mean `{n}`?"))
                        .unwrap_or_default();
                    d.push(
                        conn.pos,
                        format!(
                            "connection `{}`: kind `{kind_name}` of actor `{actor}` has no {what} `{port}`{hint} ({what}s: {})",
                            conn.value.trim(),
                            if names.is_empty() { "none".to_owned() } else { names.join(", ") }
                        ),
                    );
                }
            }
        }
        let [out, inp] = resolved[..] else { continue };
        if out.type_name != inp.type_name {
            d.push(
                conn.pos,
                format!(
                    "connection `{}`: message types differ: `{}.{}` publishes `{}` but `{}.{}` expects `{}`",
                    conn.value.trim(), from.0, from.1, out.type_name, to.0, to.1, inp.type_name
                ),
            );
            continue;
        }
        links.push(Link {
            from_actor: from.0.to_owned(),
            from_port: from.1.to_owned(),
            to_actor: to.0.to_owned(),
            to_port: to.1.to_owned(),
            type_name: out.type_name,
            carrier: Carrier::InProcess,
        });
    }
    for (name, decl) in &doc.actors.value.0 {
        let Some(kind) = registry.get(&decl.kind.value) else {
            continue;
        };
        for p in kind
            .ports
            .iter()
            .filter(|p| p.direction == Direction::In && p.required)
        {
            if !sources.contains_key(&(name.value.clone(), p.name.to_owned())) {
                d.push(
                    name.pos,
                    format!(
                        "input `{}.{}` ({}) is required but not connected",
                        name.value, p.name, p.type_name
                    ),
                );
            }
        }
    }
    links
}

type Placement = (Vec<HostSpec>, Vec<NodeSpec>, BTreeMap<String, String>);

fn placement(doc: &Doc, d: &mut Diags<'_>) -> Placement {
    let mut hosts = Vec::new();
    for (name, h) in &doc.hosts.0 {
        if !is_name(&name.value) {
            d.push(
                name.pos,
                format!("host name `{}` is not valid: use {NAME_RULE}", name.value),
            );
        }
        for e in h.listen.iter().chain(&h.connect) {
            if !e.value.contains('/') {
                d.push(e.pos, format!("endpoint `{}` is not of the form `protocol/address:port` (e.g. `tcp/127.0.0.1:7447`)", e.value));
            }
        }
        hosts.push(HostSpec {
            name: name.value.clone(),
            listen: h.listen.iter().map(|s| s.value.clone()).collect(),
            connect: h.connect.iter().map(|s| s.value.clone()).collect(),
            mode: h.mode.as_ref().map_or_else(Default::default, |m| m.value),
        });
    }
    let host_names: HashSet<&str> = doc.hosts.0.iter().map(|(n, _)| n.value.as_str()).collect();
    let actor_names: Vec<&str> = doc
        .actors
        .value
        .0
        .iter()
        .map(|(n, _)| n.value.as_str())
        .collect();
    let mut placed: BTreeMap<String, (String, Pos)> = BTreeMap::new();
    let mut nodes = Vec::new();
    for (name, n) in &doc.nodes.0 {
        if !is_name(&name.value) {
            d.push(
                name.pos,
                format!("node name `{}` is not valid: use {NAME_RULE}", name.value),
            );
        }
        let host = match &n.host {
            Some(h) if !host_names.contains(h.value.as_str()) => {
                let hint = nearest(&h.value, host_names.iter().copied())
                    .map(|n| format!("; did you mean `{n}`?"))
                    .unwrap_or_default();
                let declared = if host_names.is_empty() {
                    " (no `hosts:` are declared)".to_owned()
                } else {
                    String::new()
                };
                d.push(
                    h.pos,
                    format!(
                        "node `{}` is placed on unknown host `{}`{hint}{declared}",
                        name.value, h.value
                    ),
                );
                h.value.clone()
            }
            Some(h) => h.value.clone(),
            None if host_names.len() > 1 => {
                d.push(
                    name.pos,
                    format!(
                        "node `{}` needs a `host:` when several hosts are declared",
                        name.value
                    ),
                );
                String::new()
            }
            None => host_names
                .iter()
                .next()
                .map_or(DEFAULT_HOST, |h| h)
                .to_owned(),
        };
        if n.actors.is_empty() {
            d.push(name.pos, format!("node `{}` holds no actors", name.value));
        }
        for a in &n.actors {
            if !actor_names.contains(&a.value.as_str()) {
                let hint = nearest(&a.value, actor_names.iter().copied())
                    .map(|n| format!("; did you mean `{n}`?"))
                    .unwrap_or_default();
                d.push(
                    a.pos,
                    format!(
                        "node `{}` lists unknown actor `{}`{hint}",
                        name.value, a.value
                    ),
                );
            } else if let Some((other, first)) =
                placed.insert(a.value.clone(), (name.value.clone(), a.pos))
            {
                d.push(
                    a.pos,
                    format!(
                        "actor `{}` is placed in two nodes: `{other}` (at {first}) and `{}`",
                        a.value, name.value
                    ),
                );
            }
        }
        nodes.push(NodeSpec {
            name: name.value.clone(),
            host,
            actors: n.actors.iter().map(|a| a.value.clone()).collect(),
            restart: n
                .restart
                .as_ref()
                .map_or_else(Default::default, |r| r.value),
        });
    }
    if doc.nodes.0.is_empty() {
        let host = hosts
            .first()
            .map_or(DEFAULT_HOST.to_owned(), |h| h.name.clone());
        if hosts.len() > 1 {
            d.push(
                doc.actors.pos,
                "several hosts are declared but no `nodes:` place the actors on them",
            );
        }
        nodes.push(NodeSpec {
            name: DEFAULT_NODE.to_owned(),
            host,
            actors: actor_names.iter().map(|a| (*a).to_owned()).collect(),
            restart: Default::default(),
        });
        for a in &actor_names {
            placed.insert((*a).to_owned(), (DEFAULT_NODE.to_owned(), Pos::default()));
        }
    } else {
        for (name, _) in &doc.actors.value.0 {
            if !placed.contains_key(&name.value) {
                d.push(
                    name.pos,
                    format!(
                        "actor `{}` is placed in no node; list it under one node's `actors`",
                        name.value
                    ),
                );
            }
        }
    }
    if hosts.is_empty() {
        hosts.push(HostSpec {
            name: DEFAULT_HOST.to_owned(),
            listen: vec![],
            connect: vec![],
            mode: Default::default(),
        });
    }
    let placement = placed.into_iter().map(|(a, (n, _))| (a, n)).collect();
    (hosts, nodes, placement)
}
