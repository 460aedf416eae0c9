//! Messages: fixed-size, `#[repr(C)]`, pointer-free values with a stable type name.
//!
//! Every message type is at once
//! - an iceoryx2 zero-copy payload (`ZeroCopySend`, `#[type_name]` = [`Message::TYPE_NAME`]),
//! - plain bytes for zenoh and for the trace digest (`bytemuck::Pod`: no padding, no pointers),
//! - a serde value with a JSON Schema, for recordings and reports.
//!
//! The [`message!`](crate::message!) macro declares a type with all of these at once, so that the
//! type name on the wire can never drift from the one in the code. Every message starts with a
//! [`Header`]. Layout rule: 8-byte aligned, size a multiple of 8 and no implicit padding (the `Pod`
//! derive refuses to compile otherwise), which lets the in-process transport copy messages as
//! words without locks.
//!
//! Variable-size data (weights, datasets, images) never goes through a message: see [`Blob`].

use std::fmt::Debug;
use std::sync::Arc;

use serde::{Serialize, de::DeserializeOwned};

/// Re-exported so that crates declaring messages need no direct iceoryx2 dependency.
pub use bytemuck;
pub use iceoryx2::prelude::ZeroCopySend;
pub use schemars;
pub use serde;

/// The header every message starts with.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("rt.Header")]
pub struct Header {
    /// Time of publication in nanoseconds since the start of the run (simulated or wall clock).
    pub stamp_ns: u64,
    /// Per-output sequence number, starting at 1; gaps mean lost messages.
    pub seq: u64,
    /// Stable 64-bit id of the publishing actor ([`source_id`] of its name).
    pub source: u64,
}

/// Stable id of an actor name (FNV-1a, 64 bit): the same on every machine and in every language.
pub const fn source_id(name: &str) -> u64 {
    let bytes = name.as_bytes();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(0x0100_0000_01b3);
        i += 1;
    }
    hash
}

/// A fixed-layout message. Implemented by [`message!`](crate::message!); do not implement by hand.
pub trait Message:
    Copy
    + Send
    + Sync
    + Debug
    + PartialEq
    + bytemuck::Pod
    + ZeroCopySend
    + Serialize
    + DeserializeOwned
    + schemars::JsonSchema
    + 'static
{
    /// The stable name on the wire, e.g. `rt.Vector3`; also the iceoryx2 type name.
    const TYPE_NAME: &'static str;
    /// The message's header.
    fn header(&self) -> &Header;
    /// The message's header, mutable (the output port stamps it).
    fn header_mut(&mut self) -> &mut Header;
    /// The fields in declaration order, with their byte offsets (the layout a client in another
    /// language reads; `runtime messages` prints it).
    const FIELDS: &'static [Field];
    /// The message viewed as bytes (for zenoh, digests and recordings).
    fn as_bytes(&self) -> &[u8] {
        bytemuck::bytes_of(self)
    }
    /// Reads a message from bytes of exactly the right length; `None` for any other length.
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        bytemuck::try_pod_read_unaligned(bytes).ok()
    }
}

/// A message of type `M` as JSON, read from its bytes (`None` if the length is wrong).
pub fn to_json<M: Message>(bytes: &[u8]) -> Option<serde_json::Value> {
    M::from_bytes(bytes).and_then(|m| serde_json::to_value(m).ok())
}

/// The JSON Schema of message type `M`.
pub fn json_schema<M: Message>() -> serde_json::Value {
    serde_json::to_value(schemars::schema_for!(M)).unwrap_or_default()
}

/// A blob as JSON, from the bytes a [`Tap`](crate::transport::Tap) sees (format, a zero byte,
/// data): its format, length and BLAKE3 digest; the data itself is not inlined.
pub fn blob_to_json(bytes: &[u8]) -> Option<serde_json::Value> {
    let zero = bytes.iter().position(|&b| b == 0)?;
    let (format, data) = (&bytes[..zero], &bytes[zero + 1..]);
    Some(serde_json::json!({
        "format": String::from_utf8_lossy(format),
        "len": data.len(),
        "blake3": blake3::hash(data).to_hex().to_string(),
    }))
}

/// The JSON Schema of [`blob_to_json`]'s output.
pub fn blob_json_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "Blob",
        "type": "object",
        "properties": {
            "format": { "type": "string" },
            "len": { "type": "integer", "minimum": 0 },
            "blake3": { "type": "string" }
        },
        "required": ["format", "len", "blake3"]
    })
}

/// One field of a message's layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// Its name.
    pub name: &'static str,
    /// Its Rust type as declared, e.g. `[f64; 3]`.
    pub ty: &'static str,
    /// Byte offset from the start of the message.
    pub offset: usize,
    /// Size in bytes.
    pub size: usize,
}

/// Declares a message type: `#[repr(C)]`, Pod, ZeroCopySend with the given type name, serde,
/// JSON Schema, `Default` (all zeros) and [`Message`]. The first field must be
/// `header: Header`.
///
/// ```
/// runtime_core::message! {
///     /// Wheel speeds of a differential drive.
///     pub struct WheelSpeeds = "demo.WheelSpeeds" {
///         pub header: runtime_core::Header,
///         /// Left and right, rad/s.
///         pub rad_s: [f64; 2],
///     }
/// }
/// ```
#[macro_export]
macro_rules! message {
    (
        $(#[$meta:meta])*
        pub struct $name:ident = $type_name:literal {
            $(#[$hmeta:meta])* pub header: $htype:ty,
            $( $(#[$fmeta:meta])* pub $field:ident : $ftype:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(
            Clone, Copy, Debug, PartialEq,
            $crate::message::serde::Serialize,
            $crate::message::serde::Deserialize,
            $crate::message::schemars::JsonSchema,
        )]
        #[serde(crate = "runtime_core::message::serde")]
        #[schemars(crate = "runtime_core::message::schemars")]
        #[repr(C)]
        pub struct $name {
            $(#[$hmeta])* pub header: $htype,
            $( $(#[$fmeta])* pub $field: $ftype, )*
        }

        const _: () = {
            const fn pod_field<T: $crate::message::bytemuck::Pod + $crate::message::ZeroCopySend>() {}
            pod_field::<$htype>();
            $( pod_field::<$ftype>(); )*
            // No implicit padding: the fields fill the struct exactly.
            assert!(
                ::core::mem::size_of::<$name>()
                    == ::core::mem::size_of::<$htype>() $( + ::core::mem::size_of::<$ftype>() )*,
                "message has padding; reorder or pad its fields explicitly"
            );
            assert!(::core::mem::align_of::<$name>() == 8, "messages must be 8-byte aligned");
        };

        // SAFETY: repr(C), every field is Pod and the size check above proves there is no padding.
        unsafe impl $crate::message::bytemuck::Zeroable for $name {}
        // SAFETY: as above.
        unsafe impl $crate::message::bytemuck::Pod for $name {}
        // SAFETY: repr(C), self-contained (no pointers), the type name is fixed by the declaration.
        unsafe impl $crate::message::ZeroCopySend for $name {
            unsafe fn type_name() -> &'static str {
                $type_name
            }
        }

        impl Default for $name {
            fn default() -> Self {
                $crate::message::bytemuck::Zeroable::zeroed()
            }
        }

        impl $crate::Message for $name {
            const TYPE_NAME: &'static str = $type_name;
            const FIELDS: &'static [$crate::message::Field] = &[
                $crate::message::Field {
                    name: "header",
                    ty: stringify!($htype),
                    offset: ::core::mem::offset_of!($name, header),
                    size: ::core::mem::size_of::<$htype>(),
                },
                $( $crate::message::Field {
                    name: stringify!($field),
                    ty: stringify!($ftype),
                    offset: ::core::mem::offset_of!($name, $field),
                    size: ::core::mem::size_of::<$ftype>(),
                }, )*
            ];
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
        }
    };
}

/// The largest vector a [`Vector`] or [`Command`] carries.
pub const MAX_DIM: usize = 16;
/// The largest state a [`Belief`] carries.
pub const MAX_BELIEF_DIM: usize = 8;

crate::message! {
    /// One number: a force, a set-point, an error norm.
    pub struct Scalar = "rt.Scalar" {
        pub header: Header,
        /// The value.
        pub value: f64,
    }
}

crate::message! {
    /// A 3-D vector: a position, a velocity, an error in a camera frame.
    pub struct Vector3 = "rt.Vector3" {
        pub header: Header,
        /// x, y, z.
        pub xyz: [f64; 3],
    }
}

crate::message! {
    /// A vector of up to [`MAX_DIM`] values; `len` says how many are used.
    pub struct Vector = "rt.Vector" {
        pub header: Header,
        /// Number of used entries in `values`.
        pub len: u64,
        /// The values; entries past `len` are zero.
        pub values: [f64; MAX_DIM],
    }
}

crate::message! {
    /// A pose: position and unit quaternion (w, x, y, z).
    pub struct Pose = "rt.Pose" {
        pub header: Header,
        /// Position in metres.
        pub position: [f64; 3],
        /// Orientation as a unit quaternion, w first.
        pub orientation: [f64; 4],
    }
}

/// What the values of a [`Command`] mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandMode {
    /// Velocities (motor or Cartesian).
    Velocity = 0,
    /// Positions.
    Position = 1,
    /// Forces or torques.
    Effort = 2,
    /// A Cartesian velocity, in a frame the system documents.
    Cartesian = 3,
}

crate::message! {
    /// An actuation command for up to [`MAX_DIM`] actuators.
    pub struct Command = "rt.Command" {
        pub header: Header,
        /// A [`CommandMode`] as `u32`.
        pub mode: u32,
        /// Number of used entries in `values`.
        pub len: u32,
        /// The set-points; entries past `len` are zero.
        pub values: [f64; MAX_DIM],
    }
}

crate::message! {
    /// A Gaussian belief: mean and covariance of a state of up to [`MAX_BELIEF_DIM`] dimensions.
    pub struct Belief = "rt.Belief" {
        pub header: Header,
        /// State dimension in use.
        pub dim: u64,
        /// The mean; entries past `dim` are zero.
        pub mean: [f64; MAX_BELIEF_DIM],
        /// Row-major covariance; rows and columns past `dim` are zero.
        pub covariance: [[f64; MAX_BELIEF_DIM]; MAX_BELIEF_DIM],
    }
}

/// What happened to an episode, in an [`EpisodeEvent`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum EpisodePhase {
    /// A new episode began (after a reset).
    Started = 0,
    /// The task was achieved.
    Succeeded = 1,
    /// The task failed (limit, fault).
    Failed = 2,
    /// The step limit ran out.
    TimedOut = 3,
}

crate::message! {
    /// Start or end of an episode of a study.
    pub struct EpisodeEvent = "rt.EpisodeEvent" {
        pub header: Header,
        /// Episode number, from 0.
        pub episode: u64,
        /// An [`EpisodePhase`] as `u32`.
        pub phase: u32,
        /// Which start condition or reference the episode used (system specific).
        pub variant: u32,
        /// Steps taken so far.
        pub steps: u64,
        /// A system-specific figure (final error, return).
        pub value: f64,
    }
}

impl Vector {
    /// A vector holding `values` (at most [`MAX_DIM`]; the rest is cut off).
    pub fn from_slice(values: &[f64]) -> Self {
        let mut v = Self::default();
        let n = values.len().min(MAX_DIM);
        v.values[..n].copy_from_slice(&values[..n]);
        v.len = n as u64;
        v
    }
    /// The used part of `values`.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..(self.len as usize).min(MAX_DIM)]
    }
}

impl Command {
    /// A command with `values` (at most [`MAX_DIM`]) in `mode`.
    pub fn new(mode: CommandMode, values: &[f64]) -> Self {
        let mut c = Self::default();
        let n = values.len().min(MAX_DIM);
        c.values[..n].copy_from_slice(&values[..n]);
        c.len = n as u32;
        c.mode = mode as u32;
        c
    }
    /// The used part of `values`.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..(self.len as usize).min(MAX_DIM)]
    }
}

/// The type name that blob ports carry in port specs and links.
pub const BLOB_TYPE_NAME: &str = "rt.Blob";

/// Variable-size data: a weights file, a dataset, an image. Cheap to clone (shared bytes).
#[derive(Clone, Debug, PartialEq)]
pub struct Blob {
    /// Stamped by the output port like a message header.
    pub header: Header,
    /// What the bytes are, e.g. `safetensors` or `trajectories/v1`.
    pub format: Arc<str>,
    /// The bytes.
    pub data: Bytes,
}

impl Blob {
    /// A blob of `format` holding `data`.
    pub fn new(format: &str, data: impl Into<Bytes>) -> Self {
        Self {
            header: Header::default(),
            format: format.into(),
            data: data.into(),
        }
    }
}

/// The bytes of a [`Blob`]: shared, immutable, cheap to clone. They live on the heap, or, for a
/// large blob received through iceoryx2, in the publisher's shared memory (zero-copy: the
/// sample is lent to the receiver until the last clone is dropped), or, for a blob received
/// through zenoh, in the network buffers it arrived in, in [`Pieces`]. Pieces are joined into
/// one buffer (once) when the bytes are first read as a slice; [`Bytes::len`],
/// [`Bytes::for_each_piece`], cloning and publishing the blob again never join them.
#[derive(Clone)]
pub struct Bytes(Held);

#[derive(Clone)]
enum Held {
    Whole(Arc<dyn AsRef<[u8]> + Send + Sync>),
    Pieces(Arc<dyn Pieces>),
}

/// Bytes held in several pieces, such as a network sample that arrived in fragments.
pub trait Pieces: Send + Sync + 'static {
    /// The total length.
    fn len(&self) -> usize;
    /// Whether there are no bytes.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Shows each piece, in order.
    fn for_each(&self, f: &mut dyn FnMut(&[u8]));
    /// All the bytes in one buffer, joined on the first call.
    fn joined(&self) -> &[u8];
    /// The holder itself, so that its transport can recognise it (and send it on unjoined).
    fn as_any(&self) -> &dyn std::any::Any;
}

impl Bytes {
    /// Bytes kept by `owner` (for example a shared-memory sample).
    pub fn from_owner(owner: Arc<dyn AsRef<[u8]> + Send + Sync>) -> Self {
        Self(Held::Whole(owner))
    }

    /// Bytes held in `pieces`, joined only when read as a slice.
    pub fn from_pieces(pieces: Arc<dyn Pieces>) -> Self {
        Self(Held::Pieces(pieces))
    }

    /// The length (never joins pieces).
    pub fn len(&self) -> usize {
        match &self.0 {
            Held::Whole(w) => (**w).as_ref().len(),
            Held::Pieces(p) => p.len(),
        }
    }

    /// Whether there are no bytes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Shows the bytes piece by piece, in order, where they lie (never joins pieces).
    pub fn for_each_piece(&self, f: &mut dyn FnMut(&[u8])) {
        match &self.0 {
            Held::Whole(w) => f((**w).as_ref()),
            Held::Pieces(p) => p.for_each(f),
        }
    }

    /// The holder of the pieces, if the bytes are held in pieces.
    pub fn pieces(&self) -> Option<&Arc<dyn Pieces>> {
        match &self.0 {
            Held::Whole(_) => None,
            Held::Pieces(p) => Some(p),
        }
    }
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match &self.0 {
            Held::Whole(w) => (**w).as_ref(),
            Held::Pieces(p) => p.joined(),
        }
    }
}

impl AsRef<[u8]> for Bytes {
    fn as_ref(&self) -> &[u8] {
        self
    }
}

impl Debug for Bytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Bytes({} bytes)", self.len())
    }
}

impl PartialEq for Bytes {
    fn eq(&self, other: &Self) -> bool {
        self[..] == other[..]
    }
}

impl From<Vec<u8>> for Bytes {
    fn from(v: Vec<u8>) -> Self {
        Self::from_owner(Arc::new(v))
    }
}

impl From<&[u8]> for Bytes {
    fn from(v: &[u8]) -> Self {
        Self::from_owner(Arc::new(v.to_vec()))
    }
}

impl From<Arc<[u8]>> for Bytes {
    fn from(v: Arc<[u8]>) -> Self {
        Self::from_owner(Arc::new(v))
    }
}

impl From<Box<[u8]>> for Bytes {
    fn from(v: Box<[u8]>) -> Self {
        Self::from_owner(Arc::new(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_round_trip_and_wrong_length_is_rejected() {
        let mut b = Belief {
            dim: 2,
            ..Default::default()
        };
        b.mean[0] = 1.5;
        b.covariance[1][1] = 0.25;
        b.header.seq = 9;
        let bytes = b.as_bytes().to_vec();
        assert_eq!(bytes.len(), std::mem::size_of::<Belief>());
        assert_eq!(Belief::from_bytes(&bytes), Some(b));
        assert_eq!(Belief::from_bytes(&bytes[1..]), None);
    }

    #[test]
    fn type_names_match_iceoryx2_names() {
        // SAFETY: type_name only returns the static name set by the derive.
        assert_eq!(
            unsafe { <Belief as ZeroCopySend>::type_name() },
            Belief::TYPE_NAME
        );
        assert_eq!(
            unsafe { <Scalar as ZeroCopySend>::type_name() },
            "rt.Scalar"
        );
    }

    #[test]
    fn serde_round_trip() {
        let c = Command::new(CommandMode::Velocity, &[1.0, -2.0, 3.0]);
        let json = serde_json::to_string(&c).expect("serialise");
        let back: Command = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back, c);
        assert_eq!(back.as_slice(), &[1.0, -2.0, 3.0]);
    }

    #[test]
    fn source_ids_are_stable() {
        assert_eq!(source_id(""), 0xcbf2_9ce4_8422_2325);
        assert_ne!(source_id("policy"), source_id("planner"));
    }
}
