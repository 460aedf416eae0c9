//! A weights offer: a safetensors file whose metadata says what it is.
//!
//! The metadata (`__metadata__` of the safetensors header) carries:
//! - `model`: which model of the receiving actor it is for (`cdl`, `anode`, ...);
//! - `architecture`: the network's shape in words (`gru 2x50 l3 -> cartesian`); it must equal
//!   the receiver's exactly;
//! - `version`: a number, newer than the version the receiver runs;
//! - `digest`: BLAKE3 over the tensor table (names, dtypes, shapes, offsets, sorted by name) and
//!   the data, in hex — a truncated or altered file no longer matches it;
//! - `signature` (where security is on): Ed25519 over the model, architecture, version and
//!   digest, by a key the receiver trusts (see [`keys`](super::keys)).
//!
//! [`seal`] writes the digest (and signature) into a file; [`inspect`] checks them. Both read
//! the header themselves, bounds-checked, so that no input can make them panic or allocate more
//! than the file's own size.

use std::collections::BTreeMap;

use serde_json::{Map, Value};

use super::keys::{SigningKey, TrustedKey};

/// Largest safetensors header read, bytes (a header of a few thousand tensors is far smaller).
const MAX_HEADER: u64 = 16 << 20;

/// Why an offer was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// Not a well-formed safetensors file (truncated, garbage, bad header).
    #[error("not a safetensors file: {0}")]
    Malformed(String),
    /// A metadata field is missing or not valid.
    #[error("metadata `{field}`: {problem}")]
    Metadata {
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The digest does not match the contents.
    #[error("digest mismatch: the file says {claimed}, its contents hash to {actual}")]
    Digest {
        /// In the metadata.
        claimed: String,
        /// Computed.
        actual: String,
    },
    /// Security is on and the offer is unsigned.
    #[error("unsigned, and this actor only takes weights signed by {0}")]
    Unsigned(String),
    /// The signature does not verify.
    #[error("bad signature: not signed by {0}, or altered after signing")]
    BadSignature(String),
    /// No model of that name here.
    #[error("no model named `{0}` here")]
    UnknownModel(String),
    /// The architecture differs.
    #[error("architecture `{found}`, expected `{expected}`")]
    Architecture {
        /// In the offer.
        found: String,
        /// This actor's.
        expected: String,
    },
    /// Not newer than what runs (or waits).
    #[error("version {offered} is not newer than {current}")]
    NotNewer {
        /// In the offer.
        offered: u64,
        /// In use or accepted.
        current: u64,
    },
    /// The weights themselves (shapes, dtypes, values) were refused by the model's loader.
    #[error("{0}")]
    Weights(String),
    /// The candidate's actions in shadow mode were not finite or not in bounds.
    #[error("in shadow mode the candidate's action was {0}")]
    ShadowAction(&'static str),
    /// The candidate's actions in shadow mode differed too much from the live policy's.
    #[error(
        "in shadow mode the candidate's action differed from the live policy's by {difference:.4} (limit {limit})"
    )]
    ShadowDiverged {
        /// Largest difference seen.
        difference: f64,
        /// The gate's limit.
        limit: f64,
    },
}

impl Refusal {
    /// A short code for events (messages carry numbers, not text).
    pub fn code(&self) -> u64 {
        match self {
            Refusal::Malformed(_) => 1,
            Refusal::Metadata { .. } => 2,
            Refusal::Digest { .. } => 3,
            Refusal::Unsigned(_) => 4,
            Refusal::BadSignature(_) => 5,
            Refusal::UnknownModel(_) => 6,
            Refusal::Architecture { .. } => 7,
            Refusal::NotNewer { .. } => 8,
            Refusal::Weights(_) => 9,
            Refusal::ShadowAction(_) => 10,
            Refusal::ShadowDiverged { .. } => 11,
        }
    }
}

/// What an offer says about itself, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Offer {
    /// The model it is for.
    pub model: String,
    /// Its architecture.
    pub architecture: String,
    /// Its version.
    pub version: u64,
    /// BLAKE3 of its contents.
    pub digest: [u8; 32],
    /// Whether a trusted key signed it.
    pub signed: bool,
}

/// A parsed safetensors header.
struct Header {
    tensors: BTreeMap<String, Value>,
    metadata: BTreeMap<String, String>,
    data_start: usize,
}

fn malformed(what: impl Into<String>) -> Refusal {
    Refusal::Malformed(what.into())
}

fn parse_header(bytes: &[u8]) -> Result<Header, Refusal> {
    let Some(len) = bytes.get(..8) else {
        return Err(malformed(format!("{} bytes, too short", bytes.len())));
    };
    let mut n = [0u8; 8];
    n.copy_from_slice(len);
    let n = u64::from_le_bytes(n);
    if n > MAX_HEADER || n > (bytes.len() as u64).saturating_sub(8) {
        return Err(malformed(format!(
            "header of {n} bytes in a file of {}",
            bytes.len()
        )));
    }
    let data_start = 8 + n as usize;
    let json: Map<String, Value> = serde_json::from_slice(&bytes[8..data_start])
        .map_err(|e| malformed(format!("header: {e}")))?;
    let mut tensors = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    let data_len = (bytes.len() - data_start) as u64;
    for (name, v) in json {
        if name == "__metadata__" {
            let Value::Object(m) = v else {
                return Err(malformed("`__metadata__` is not a map"));
            };
            for (k, v) in m {
                let Value::String(s) = v else {
                    return Err(malformed(format!("metadata `{k}` is not a string")));
                };
                metadata.insert(k, s);
            }
            continue;
        }
        let offsets = v
            .get("data_offsets")
            .and_then(Value::as_array)
            .and_then(|a| Some((a.first()?.as_u64()?, a.get(1)?.as_u64()?)));
        match offsets {
            Some((a, b)) if a <= b && b <= data_len => {}
            _ => return Err(malformed(format!("tensor `{name}`: bad data offsets"))),
        }
        tensors.insert(name, v);
    }
    Ok(Header {
        tensors,
        metadata,
        data_start,
    })
}

/// BLAKE3 over the tensor table (sorted by name) and the data; metadata is not part of it.
fn content_digest(bytes: &[u8], h: &Header) -> [u8; 32] {
    let mut hasher = blake3::Hasher::new();
    hasher.update(b"runtime weights digest v1\0");
    for (name, v) in &h.tensors {
        hasher.update(name.as_bytes());
        hasher.update(b"\0");
        for field in ["dtype", "shape", "data_offsets"] {
            hasher.update(
                v.get(field)
                    .map(Value::to_string)
                    .unwrap_or_default()
                    .as_bytes(),
            );
            hasher.update(b"\0");
        }
    }
    hasher.update(&bytes[h.data_start..]);
    *hasher.finalize().as_bytes()
}

/// The message a signature covers.
fn signed_message(model: &str, architecture: &str, version: u64, digest: &[u8; 32]) -> Vec<u8> {
    format!(
        "runtime weights v1\n{model}\n{architecture}\n{version}\n{}",
        hex(digest)
    )
    .into_bytes()
}

/// Lower-case hex.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) || !s.is_ascii() {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

fn field<'a>(h: &'a Header, name: &'static str) -> Result<&'a str, Refusal> {
    h.metadata
        .get(name)
        .map(String::as_str)
        .ok_or(Refusal::Metadata {
            field: name,
            problem: "missing".into(),
        })
}

/// Checks an offer's header, digest and (when `trust` is given) signature. The tensors
/// themselves are the model loader's to check.
pub fn inspect(bytes: &[u8], trust: Option<&TrustedKey>) -> Result<Offer, Refusal> {
    let h = parse_header(bytes)?;
    let model = field(&h, "model")?.to_owned();
    let architecture = field(&h, "architecture")?.to_owned();
    let version: u64 = field(&h, "version")?
        .parse()
        .map_err(|_| Refusal::Metadata {
            field: "version",
            problem: "not a whole number".into(),
        })?;
    let actual = content_digest(bytes, &h);
    let claimed = field(&h, "digest")?;
    if unhex(claimed).as_deref() != Some(&actual[..]) {
        return Err(Refusal::Digest {
            claimed: claimed.to_owned(),
            actual: hex(&actual),
        });
    }
    let signed = match trust {
        None => false,
        Some(key) => {
            let Some(sig) = h.metadata.get("signature") else {
                return Err(Refusal::Unsigned(key.name().to_owned()));
            };
            let sig = unhex(sig).unwrap_or_default();
            if !key.verify(
                &signed_message(&model, &architecture, version, &actual),
                &sig,
            ) {
                return Err(Refusal::BadSignature(key.name().to_owned()));
            }
            true
        }
    };
    Ok(Offer {
        model,
        architecture,
        version,
        digest: actual,
        signed,
    })
}

/// Writes the digest (and, with `key`, a signature) into a safetensors file's metadata,
/// optionally setting its version first. `model` and `architecture` must be there already.
pub fn seal(
    bytes: &[u8],
    version: Option<u64>,
    key: Option<&SigningKey>,
) -> Result<Vec<u8>, Refusal> {
    let h = parse_header(bytes)?;
    let mut metadata = h.metadata.clone();
    if let Some(v) = version {
        metadata.insert("version".into(), v.to_string());
    }
    let digest = content_digest(bytes, &h);
    metadata.insert("digest".into(), hex(&digest));
    metadata.remove("signature");
    if let Some(key) = key {
        let get = |f: &'static str| {
            metadata.get(f).cloned().ok_or(Refusal::Metadata {
                field: f,
                problem: "missing".into(),
            })
        };
        let v: u64 = get("version")?.parse().map_err(|_| Refusal::Metadata {
            field: "version",
            problem: "not a whole number".into(),
        })?;
        let sig = key.sign(&signed_message(
            &get("model")?,
            &get("architecture")?,
            v,
            &digest,
        ));
        metadata.insert("signature".into(), hex(&sig));
    }
    let mut json: Map<String, Value> = h.tensors.into_iter().collect();
    json.insert(
        "__metadata__".into(),
        Value::Object(
            metadata
                .into_iter()
                .map(|(k, v)| (k, Value::String(v)))
                .collect(),
        ),
    );
    let mut header = serde_json::to_vec(&json).map_err(|e| malformed(e.to_string()))?;
    // safetensors pads the header with spaces to 8 bytes, so that the data stays aligned.
    while !header.len().is_multiple_of(8) {
        header.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + bytes.len() - h.data_start);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&bytes[h.data_start..]);
    Ok(out)
}

/// The metadata of a safetensors file (for tools that show what a file is).
pub fn metadata(bytes: &[u8]) -> Result<BTreeMap<String, String>, Refusal> {
    Ok(parse_header(bytes)?.metadata)
}

/// A tensor's shape and values.
pub type Tensor = (Vec<usize>, Vec<f32>);

/// The `F32` tensors of a safetensors file: name → (shape, values), bounds-checked. For small
/// models and tools; a model's own loader checks names and shapes against its architecture.
pub fn tensors_f32(bytes: &[u8]) -> Result<BTreeMap<String, Tensor>, Refusal> {
    let h = parse_header(bytes)?;
    let data = &bytes[h.data_start..];
    let mut out = BTreeMap::new();
    for (name, v) in &h.tensors {
        if v.get("dtype").and_then(Value::as_str) != Some("F32") {
            return Err(Refusal::Weights(format!(
                "tensor `{name}`: dtype is not F32"
            )));
        }
        let shape: Vec<usize> = v
            .get("shape")
            .and_then(Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|d| d.as_u64().map(|d| d as usize))
                    .collect()
            })
            .unwrap_or_default();
        let (a, b) = v
            .get("data_offsets")
            .and_then(Value::as_array)
            .and_then(|o| Some((o.first()?.as_u64()? as usize, o.get(1)?.as_u64()? as usize)))
            .ok_or_else(|| malformed(format!("tensor `{name}`: bad data offsets")))?;
        let count = shape.iter().try_fold(1usize, |n, d| n.checked_mul(*d));
        if count.and_then(|c| c.checked_mul(4)) != Some(b - a) {
            return Err(Refusal::Weights(format!(
                "tensor `{name}`: shape {shape:?} does not match its {} bytes",
                b - a
            )));
        }
        let values = data[a..b]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.insert(name.clone(), (shape, values));
    }
    Ok(out)
}

/// Writes `F32` tensors (name, shape, values) and metadata as a safetensors file (for tests
/// and tools; trainers use their framework's writer).
pub fn write_f32(tensors: &[(&str, Vec<usize>, &[f32])], metadata: &[(&str, &str)]) -> Vec<u8> {
    let mut json = Map::new();
    let mut data = Vec::new();
    let mut sorted: Vec<_> = tensors.iter().collect();
    sorted.sort_by_key(|t| t.0);
    for (name, shape, values) in sorted {
        let start = data.len();
        for v in values.iter() {
            data.extend_from_slice(&v.to_le_bytes());
        }
        json.insert(
            (*name).to_owned(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    if !metadata.is_empty() {
        json.insert(
            "__metadata__".into(),
            Value::Object(
                metadata
                    .iter()
                    .map(|(k, v)| ((*k).to_owned(), Value::String((*v).to_owned())))
                    .collect(),
            ),
        );
    }
    let mut header = serde_json::to_vec(&json).unwrap_or_default();
    while !header.len().is_multiple_of(8) {
        header.push(b' ');
    }
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&header);
    out.extend_from_slice(&data);
    out
}
