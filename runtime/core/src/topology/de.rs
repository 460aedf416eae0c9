//! serde deserialization from the positioned YAML tree, with the position of every error.
//!
//! Any `Deserialize` type (the topology schema, a kind's parameters) reads from a [`Node`]; an
//! error raised while reading a node carries that node's position, so "unknown field" points at
//! the key and "invalid type" at the value. [`Spanned`] captures a value's position for checks
//! that run after deserialization (wiring, placement).

use std::fmt;

use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};

use super::yaml::{Node, Pos, Value};

/// A deserialization error and where it happened.
#[derive(Clone, Debug, PartialEq)]
pub struct DeError {
    /// The innermost node the error was raised in.
    pub pos: Option<Pos>,
    /// serde's message ("unknown field `x`, expected one of ...").
    pub message: String,
}

impl fmt::Display for DeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for DeError {}

impl de::Error for DeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        Self {
            pos: None,
            message: msg.to_string(),
        }
    }
}

/// Reads a `T` from `node`.
pub fn from_node<'de, T: Deserialize<'de>>(node: &'de Node) -> Result<T, DeError> {
    T::deserialize(NodeDe(node))
}

const SPANNED: &str = "$__runtime_spanned";
const SPANNED_FIELDS: &[&str] = &["$__line", "$__col", "$__value"];

/// A value with the position it was read from.
#[derive(Clone, Debug, PartialEq)]
pub struct Spanned<T> {
    /// Where the value starts.
    pub pos: Pos,
    /// The value.
    pub value: T,
}

impl<T> std::ops::Deref for Spanned<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.value
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Spanned<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct SpannedVisitor<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for SpannedVisitor<T> {
            type Value = Spanned<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a value with a source position")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Spanned<T>, A::Error> {
                let line: Option<(String, usize)> = map.next_entry()?;
                let col: Option<(String, usize)> = map.next_entry()?;
                let value: Option<(String, T)> = map.next_entry()?;
                match (line, col, value) {
                    (Some((_, line)), Some((_, col)), Some((_, value))) => Ok(Spanned {
                        pos: Pos { line, col },
                        value,
                    }),
                    _ => Err(de::Error::custom(
                        "spanned values only read from topology files",
                    )),
                }
            }
        }
        deserializer.deserialize_struct(
            SPANNED,
            SPANNED_FIELDS,
            SpannedVisitor(std::marker::PhantomData),
        )
    }
}

/// Deserializer over one node.
#[derive(Clone, Copy)]
struct NodeDe<'a>(&'a Node);

impl NodeDe<'_> {
    fn at<T>(&self, result: Result<T, DeError>) -> Result<T, DeError> {
        result.map_err(|mut e| {
            e.pos.get_or_insert(self.0.pos);
            e
        })
    }

    fn unexpected(&self) -> de::Unexpected<'_> {
        match &self.0.value {
            Value::Null => de::Unexpected::Unit,
            Value::Bool(b) => de::Unexpected::Bool(*b),
            Value::Int(i) => de::Unexpected::Signed(*i),
            Value::Float(f) => de::Unexpected::Float(*f),
            Value::Str(s) => de::Unexpected::Str(s),
            Value::Seq(_) => de::Unexpected::Seq,
            Value::Map(_) => de::Unexpected::Map,
        }
    }
}

impl<'de> Deserializer<'de> for NodeDe<'de> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        let r = match &self.0.value {
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Int(i) => visitor.visit_i64(*i),
            Value::Float(f) => visitor.visit_f64(*f),
            Value::Str(s) => visitor.visit_borrowed_str(s),
            Value::Seq(items) => visitor.visit_seq(Items {
                items: items.iter(),
            }),
            Value::Map(entries) => visitor.visit_map(Entries {
                entries: entries.iter(),
                value: None,
            }),
        };
        self.at(r)
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        let r = match self.0.value {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        };
        self.at(r)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        if name == SPANNED {
            let r = visitor.visit_map(SpannedAccess {
                node: self.0,
                step: 0,
            });
            return self.at(r);
        }
        let _ = fields;
        match self.0.value {
            Value::Map(_) => self.deserialize_any(visitor),
            _ => self.at(Err(de::Error::invalid_type(self.unexpected(), &visitor))),
        }
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        let r = match &self.0.value {
            Value::Str(s) => visitor.visit_enum(s.as_str().into_deserializer()),
            Value::Map(entries) if entries.len() == 1 => {
                visitor.visit_enum(OneEntryEnum(&entries[0]))
            }
            _ => Err(de::Error::invalid_type(self.unexpected(), &visitor)),
        };
        self.at(r)
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, DeError> {
        let r = visitor.visit_newtype_struct(self);
        self.at(r)
    }

    fn deserialize_unit<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        self.deserialize_any(visitor)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf unit_struct seq tuple tuple_struct map identifier ignored_any
    }
}

struct Items<'a> {
    items: std::slice::Iter<'a, Node>,
}

impl<'de> SeqAccess<'de> for Items<'de> {
    type Error = DeError;
    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, DeError> {
        self.items
            .next()
            .map(|n| seed.deserialize(NodeDe(n)))
            .transpose()
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

struct Entries<'a> {
    entries: std::slice::Iter<'a, (Node, Node)>,
    value: Option<&'a Node>,
}

impl<'de> MapAccess<'de> for Entries<'de> {
    type Error = DeError;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, DeError> {
        match self.entries.next() {
            None => Ok(None),
            Some((k, v)) => {
                self.value = Some(v);
                seed.deserialize(NodeDe(k)).map(Some)
            }
        }
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, DeError> {
        let node = self
            .value
            .take()
            .ok_or_else(|| de::Error::custom("value without a key"))?;
        seed.deserialize(NodeDe(node))
    }
}

struct SpannedAccess<'a> {
    node: &'a Node,
    step: usize,
}

impl<'de> MapAccess<'de> for SpannedAccess<'de> {
    type Error = DeError;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, DeError> {
        match SPANNED_FIELDS.get(self.step) {
            None => Ok(None),
            Some(field) => seed.deserialize((*field).into_deserializer()).map(Some),
        }
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, DeError> {
        self.step += 1;
        match self.step {
            1 => seed.deserialize(self.node.pos.line.into_deserializer()),
            2 => seed.deserialize(self.node.pos.col.into_deserializer()),
            _ => seed.deserialize(NodeDe(self.node)),
        }
    }
}

struct OneEntryEnum<'a>(&'a (Node, Node));

impl<'de> de::EnumAccess<'de> for OneEntryEnum<'de> {
    type Error = DeError;
    type Variant = NodeDe<'de>;
    fn variant_seed<V: DeserializeSeed<'de>>(
        self,
        seed: V,
    ) -> Result<(V::Value, NodeDe<'de>), DeError> {
        let variant = seed.deserialize(NodeDe(&self.0.0))?;
        Ok((variant, NodeDe(&self.0.1)))
    }
}

impl<'de> de::VariantAccess<'de> for NodeDe<'de> {
    type Error = DeError;
    fn unit_variant(self) -> Result<(), DeError> {
        Deserialize::deserialize(self)
    }
    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value, DeError> {
        seed.deserialize(self)
    }
    fn tuple_variant<V: Visitor<'de>>(self, _len: usize, visitor: V) -> Result<V::Value, DeError> {
        self.deserialize_any(visitor)
    }
    fn struct_variant<V: Visitor<'de>>(
        self,
        _fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        self.deserialize_any(visitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::yaml::parse;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        kp: f64,
        #[serde(default)]
        ki: f64,
        name: Spanned<String>,
        mode: Option<Mode>,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "snake_case")]
    enum Mode {
        Fast,
        Slow,
    }

    fn node(text: &str) -> Node {
        parse(text).expect("yaml").expect("doc")
    }

    #[test]
    fn reads_structs_with_positions() {
        let n = node("kp: 2\nname: pid\nmode: slow\n");
        let g: Gains = from_node(&n).expect("gains");
        assert_eq!(g.kp, 2.0);
        assert_eq!(g.ki, 0.0);
        assert_eq!(g.name.value, "pid");
        assert_eq!(g.name.pos, Pos { line: 2, col: 7 });
        assert_eq!(g.mode, Some(Mode::Slow));
    }

    #[test]
    fn unknown_fields_point_at_the_key() {
        let n = node("kp: 2\nname: pid\n  \nkd: 1\n");
        let e = from_node::<Gains>(&n).expect_err("unknown field");
        assert_eq!(e.pos, Some(Pos { line: 4, col: 1 }));
        assert!(e.message.contains("unknown field `kd`"), "{}", e.message);
    }

    #[test]
    fn wrong_types_point_at_the_value() {
        let n = node("kp: fast\nname: pid\n");
        let e = from_node::<Gains>(&n).expect_err("type");
        assert_eq!(e.pos, Some(Pos { line: 1, col: 5 }));
        assert!(
            e.message
                .contains("invalid type: string \"fast\", expected f64"),
            "{}",
            e.message
        );
    }

    #[test]
    fn unknown_variants_are_named() {
        let n = node("kp: 1\nname: pid\nmode: medium\n");
        let e = from_node::<Gains>(&n).expect_err("variant");
        assert_eq!(e.pos, Some(Pos { line: 3, col: 7 }));
        assert!(
            e.message.contains("unknown variant `medium`"),
            "{}",
            e.message
        );
    }

    #[test]
    fn missing_fields_point_at_the_mapping() {
        let n = node("x:\n  kp: 1\n");
        let inner = n.get("x").expect("x");
        let e = from_node::<Gains>(inner).expect_err("missing");
        assert_eq!(e.pos, Some(Pos { line: 2, col: 3 }));
        assert!(e.message.contains("missing field `name`"), "{}", e.message);
    }
}
