//! A YAML tree with source positions, built from saphyr's event parser.
//!
//! Why not deserialize straight from the text: every error the runtime reports about a topology
//! must name a line and column, also for checks that run long after parsing (wiring, placement,
//! per-kind parameters). Keeping the positioned tree lets every layer point back at the source.
//!
//! Hostile input is bounded here, before anything else sees it: the file size is capped by the
//! caller, nesting depth by [`MAX_DEPTH`], and alias expansion by [`MAX_NODES`] (a "billion
//! laughs" file fails fast instead of exhausting memory). Duplicate mapping keys are an error, as
//! the YAML spec requires.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fmt;

use saphyr_parser::{Event, Parser, ScalarStyle, Span};

/// Deepest nesting of sequences and mappings accepted.
pub const MAX_DEPTH: usize = 64;
/// Most nodes a document may hold once aliases are expanded.
pub const MAX_NODES: usize = 200_000;

/// A position in the source: 1-based line and column.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Pos {
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub col: usize,
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.col)
    }
}

impl Pos {
    fn of(span: &Span) -> Self {
        Self {
            line: span.start.line(),
            col: span.start.col() + 1,
        }
    }
}

/// A YAML node and where it starts.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Where the node starts in the source.
    pub pos: Pos,
    /// What it holds.
    pub value: Value,
}

/// The value of a node, with scalars resolved by the YAML 1.2 core schema.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// `null`, `~` or nothing.
    Null,
    /// `true` / `false`.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A float (including `.inf` and `.nan`, which validation rejects where they make no sense).
    Float(f64),
    /// A string.
    Str(String),
    /// A sequence.
    Seq(Vec<Node>),
    /// A mapping, in source order.
    Map(Vec<(Node, Node)>),
}

impl Value {
    /// What kind of value this is, for error messages.
    pub fn describe(&self) -> &'static str {
        match self {
            Value::Null => "null",
            Value::Bool(_) => "a boolean",
            Value::Int(_) => "an integer",
            Value::Float(_) => "a number",
            Value::Str(_) => "a string",
            Value::Seq(_) => "a sequence",
            Value::Map(_) => "a mapping",
        }
    }
}

impl Node {
    /// The value under `key` if this is a mapping that has it.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries
                .iter()
                .find(|(k, _)| matches!(&k.value, Value::Str(s) if s == key))
                .map(|(_, v)| v),
            _ => None,
        }
    }

    /// An empty mapping at `pos` (what absent parameters deserialize from).
    pub fn empty_map(pos: Pos) -> Self {
        Self {
            pos,
            value: Value::Map(Vec::new()),
        }
    }

    /// The node reached by a path of mapping keys and sequence indices, e.g. `gains.kp`.
    pub fn find_path(&self, path: &[String]) -> Option<&Node> {
        let mut node = self;
        for step in path {
            node = match &node.value {
                Value::Map(_) => node.get(step)?,
                Value::Seq(items) => items.get(step.parse::<usize>().ok()?)?,
                _ => return None,
            };
        }
        Some(node)
    }

    /// The key node of `key` in this mapping (for errors about the key itself).
    pub fn key_node(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries
                .iter()
                .find(|(k, _)| matches!(&k.value, Value::Str(s) if s == key))
                .map(|(k, _)| k),
            _ => None,
        }
    }

    fn count(&self) -> usize {
        1 + match &self.value {
            Value::Seq(items) => items.iter().map(Node::count).sum(),
            Value::Map(entries) => entries.iter().map(|(k, v)| k.count() + v.count()).sum(),
            _ => 0,
        }
    }
}

/// Why a text is not an acceptable YAML document.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct YamlError {
    /// Where the problem is.
    pub pos: Pos,
    /// What is wrong.
    pub message: String,
}

fn err(pos: Pos, message: impl Into<String>) -> YamlError {
    YamlError {
        pos,
        message: message.into(),
    }
}

enum Frame {
    Seq {
        pos: Pos,
        anchor: usize,
        items: Vec<Node>,
    },
    Map {
        pos: Pos,
        anchor: usize,
        entries: Vec<(Node, Node)>,
        key: Option<Node>,
    },
}

/// Parses one YAML document. `Ok(None)` for a text with no document (empty or only comments).
pub fn parse(text: &str) -> Result<Option<Node>, YamlError> {
    let mut stack: Vec<Frame> = Vec::new();
    let mut anchors: HashMap<usize, (Node, usize)> = HashMap::new();
    let mut total = 0usize;
    let mut root: Option<Node> = None;
    let mut documents = 0usize;

    for event in Parser::new_from_str(text) {
        let (event, span) = event.map_err(|e| {
            let m = e.marker();
            err(
                Pos {
                    line: m.line(),
                    col: m.col() + 1,
                },
                format!("YAML syntax error: {}", e.info()),
            )
        })?;
        let pos = Pos::of(&span);
        let (node, anchor) = match event {
            Event::StreamStart | Event::StreamEnd | Event::DocumentEnd | Event::Nothing => continue,
            Event::DocumentStart(_) => {
                documents += 1;
                if documents > 1 {
                    return Err(err(pos, "a topology file holds exactly one YAML document"));
                }
                continue;
            }
            Event::Alias(id) => {
                let (node, size) = anchors
                    .get(&id)
                    .ok_or_else(|| err(pos, "alias to an unknown anchor"))?;
                total += size;
                if total > MAX_NODES {
                    return Err(err(
                        pos,
                        format!("document expands to more than {MAX_NODES} nodes (alias bomb?)"),
                    ));
                }
                let mut node = node.clone();
                node.pos = pos;
                (node, 0)
            }
            Event::Scalar(text, style, anchor, tag) => {
                if let Some(tag) = tag {
                    return Err(err(
                        pos,
                        format!(
                            "YAML tags are not supported (found `{}{}`)",
                            tag.handle, tag.suffix
                        ),
                    ));
                }
                (
                    Node {
                        pos,
                        value: resolve_scalar(text, style),
                    },
                    anchor,
                )
            }
            Event::SequenceStart(anchor, ref tag) | Event::MappingStart(anchor, ref tag) => {
                if tag.is_some() {
                    return Err(err(pos, "YAML tags are not supported"));
                }
                if stack.len() >= MAX_DEPTH {
                    return Err(err(pos, format!("nesting deeper than {MAX_DEPTH} levels")));
                }
                stack.push(if matches!(event, Event::SequenceStart(..)) {
                    Frame::Seq {
                        pos,
                        anchor,
                        items: Vec::new(),
                    }
                } else {
                    Frame::Map {
                        pos,
                        anchor,
                        entries: Vec::new(),
                        key: None,
                    }
                });
                continue;
            }
            Event::SequenceEnd => match stack.pop() {
                Some(Frame::Seq { pos, anchor, items }) => (
                    Node {
                        pos,
                        value: Value::Seq(items),
                    },
                    anchor,
                ),
                _ => return Err(err(pos, "unbalanced sequence")),
            },
            Event::MappingEnd => match stack.pop() {
                Some(Frame::Map {
                    pos,
                    anchor,
                    entries,
                    ..
                }) => (
                    Node {
                        pos,
                        value: Value::Map(entries),
                    },
                    anchor,
                ),
                _ => return Err(err(pos, "unbalanced mapping")),
            },
        };
        total += 1;
        if total > MAX_NODES {
            return Err(err(
                node.pos,
                format!("document has more than {MAX_NODES} nodes"),
            ));
        }
        if anchor != 0 {
            let size = node.count();
            anchors.insert(anchor, (node.clone(), size));
        }
        match stack.last_mut() {
            None => root = Some(node),
            Some(Frame::Seq { items, .. }) => items.push(node),
            Some(Frame::Map { entries, key, .. }) => match key.take() {
                None => {
                    if !matches!(node.value, Value::Str(_) | Value::Int(_) | Value::Bool(_)) {
                        return Err(err(
                            node.pos,
                            format!(
                                "mapping keys must be plain scalars, not {}",
                                node.value.describe()
                            ),
                        ));
                    }
                    if let Some((first, _)) = entries.iter().find(|(k, _)| k.value == node.value) {
                        return Err(err(
                            node.pos,
                            format!(
                                "duplicate key `{}` (first defined at {})",
                                key_text(&node),
                                first.pos
                            ),
                        ));
                    }
                    *key = Some(node);
                }
                Some(k) => entries.push((k, node)),
            },
        }
    }
    Ok(root)
}

fn key_text(node: &Node) -> Cow<'_, str> {
    match &node.value {
        Value::Str(s) => Cow::Borrowed(s),
        Value::Int(i) => Cow::Owned(i.to_string()),
        Value::Bool(b) => Cow::Owned(b.to_string()),
        other => Cow::Borrowed(other.describe()),
    }
}

fn resolve_scalar(text: Cow<'_, str>, style: ScalarStyle) -> Value {
    if style != ScalarStyle::Plain {
        return Value::Str(text.into_owned());
    }
    match text.as_ref() {
        "" | "~" | "null" | "Null" | "NULL" => return Value::Null,
        "true" | "True" | "TRUE" => return Value::Bool(true),
        "false" | "False" | "FALSE" => return Value::Bool(false),
        ".inf" | ".Inf" | ".INF" | "+.inf" | "+.Inf" | "+.INF" => {
            return Value::Float(f64::INFINITY);
        }
        "-.inf" | "-.Inf" | "-.INF" => return Value::Float(f64::NEG_INFINITY),
        ".nan" | ".NaN" | ".NAN" => return Value::Float(f64::NAN),
        _ => {}
    }
    let t = text.as_ref();
    let unsigned = t.strip_prefix(['-', '+']).unwrap_or(t);
    let negative = t.starts_with('-');
    let radix = |digits: &str, r: u32| {
        i64::from_str_radix(digits, r)
            .ok()
            .map(|v| Value::Int(if negative { -v } else { v }))
    };
    if let Some(hex) = unsigned.strip_prefix("0x") {
        if let Some(v) = radix(hex, 16) {
            return v;
        }
    } else if let Some(oct) = unsigned.strip_prefix("0o") {
        if let Some(v) = radix(oct, 8) {
            return v;
        }
    } else if !unsigned.is_empty()
        && unsigned.bytes().all(|b| b.is_ascii_digit())
        && let Ok(v) = t.parse::<i64>()
    {
        return Value::Int(v);
    }
    let looks_numeric = unsigned
        .bytes()
        .next()
        .is_some_and(|b| b.is_ascii_digit() || b == b'.')
        && unsigned
            .bytes()
            .all(|b| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'-' | b'+'));
    if looks_numeric && let Ok(v) = t.parse::<f64>() {
        return Value::Float(v);
    }
    Value::Str(text.into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc(text: &str) -> Node {
        parse(text).expect("valid").expect("a document")
    }

    #[test]
    fn scalars_resolve_by_the_core_schema() {
        let n = doc("a: 1\nb: -2.5\nc: true\nd: ~\ne: '3'\nf: hello\ng: .inf\nh: 0x10\ni: 1e3\n");
        assert_eq!(n.get("a").map(|n| &n.value), Some(&Value::Int(1)));
        assert_eq!(n.get("b").map(|n| &n.value), Some(&Value::Float(-2.5)));
        assert_eq!(n.get("c").map(|n| &n.value), Some(&Value::Bool(true)));
        assert_eq!(n.get("d").map(|n| &n.value), Some(&Value::Null));
        assert_eq!(n.get("e").map(|n| &n.value), Some(&Value::Str("3".into())));
        assert_eq!(
            n.get("f").map(|n| &n.value),
            Some(&Value::Str("hello".into()))
        );
        assert_eq!(
            n.get("g").map(|n| &n.value),
            Some(&Value::Float(f64::INFINITY))
        );
        assert_eq!(n.get("h").map(|n| &n.value), Some(&Value::Int(16)));
        assert_eq!(n.get("i").map(|n| &n.value), Some(&Value::Float(1000.0)));
    }

    #[test]
    fn positions_are_one_based() {
        let n = doc("top:\n  inner: 5\n");
        let inner = n.get("top").and_then(|t| t.get("inner")).expect("inner");
        assert_eq!(inner.pos, Pos { line: 2, col: 10 });
        assert_eq!(
            n.get("top")
                .and_then(|t| t.key_node("inner"))
                .map(|k| k.pos),
            Some(Pos { line: 2, col: 3 })
        );
    }

    #[test]
    fn duplicate_keys_are_rejected() {
        let e = parse("a: 1\nb: 2\na: 3\n").expect_err("duplicate");
        assert_eq!(e.pos.line, 3);
        assert!(e.message.contains("duplicate key `a`"), "{}", e.message);
    }

    #[test]
    fn alias_bombs_fail_fast() {
        let mut text = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..12 {
            let prev = format!("*a{}", i - 1);
            text.push_str(&format!("a{i}: &a{i} [{}]\n", vec![prev; 10].join(", ")));
        }
        let e = parse(&text).expect_err("bomb");
        assert!(e.message.contains("alias bomb"), "{}", e.message);
    }

    #[test]
    fn deep_nesting_is_rejected() {
        let text = format!("{}{}", "[".repeat(100), "]".repeat(100));
        let e = parse(&text).expect_err("deep");
        assert!(e.message.contains("nesting deeper"), "{}", e.message);
        // Far deeper input is stopped by the parser itself, without exhausting the stack.
        let text = "[".repeat(1_000_000);
        assert!(parse(&text).is_err());
    }

    #[test]
    fn aliases_expand_within_budget() {
        let n = doc("base: &b {k: 1}\nother: *b\n");
        assert_eq!(
            n.get("other").and_then(|o| o.get("k")).map(|k| &k.value),
            Some(&Value::Int(1))
        );
    }

    #[test]
    fn empty_text_has_no_document() {
        assert_eq!(parse("# only a comment\n").expect("ok"), None);
        assert_eq!(parse("").expect("ok"), None);
    }
}
