//! Recording: publications written to an MCAP file that Foxglove and the MCAP tools open.
//!
//! The [`Recorder`] is a [`Tap`]: the publishing thread only copies the message's bytes into a
//! bounded lock-free queue (on the wall clock it never waits: when the queue is full the message
//! is counted as lost, not the publisher slowed; a deterministic run waits instead, see
//! [`Recorder::wait_when_full`]); a writer thread turns them into JSON with each type's JSON
//! Schema and writes MCAP chunks. Every completed chunk is flushed to the file at once, so a run
//! killed mid-way leaves a file readable up to its last chunk ([`read`] reads such files).
//!
//! Each topic `ACTOR.PORT` is the MCAP channel `/ACTOR/PORT`, message encoding `json`, with a
//! schema named by the message type (`jsonschema` encoding). The log time is the message's
//! header stamp (simulated or wall-clock nanoseconds since the start of the run).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_queue::ArrayQueue;

use crate::message::BLOB_TYPE_NAME;
use crate::registry::Registry;
use crate::transport::{Tap, TopicKey};

/// Messages buffered between publishers and the writer thread.
pub const QUEUE: usize = 65_536;
/// Target size of one MCAP chunk; each is flushed to the file when complete.
pub const CHUNK_BYTES: u64 = 64 << 10;

/// How to turn one message type into JSON.
#[derive(Clone, Copy)]
pub struct Codec {
    /// Bytes to JSON.
    pub to_json: fn(&[u8]) -> Option<serde_json::Value>,
    /// The JSON Schema of the result.
    pub json_schema: fn() -> serde_json::Value,
}

/// Every message type the registry's kinds use, by type name.
pub fn codecs(registry: &Registry) -> HashMap<&'static str, Codec> {
    registry
        .iter()
        .flat_map(|k| k.ports.iter())
        .map(|p| {
            (
                p.type_name,
                Codec {
                    to_json: p.to_json,
                    json_schema: p.json_schema,
                },
            )
        })
        .collect()
}

struct Entry {
    topic: String,
    type_name: &'static str,
    bytes: Vec<u8>,
}

/// Why a recording could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP library refused.
    #[error("{}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// Why.
        source: mcap::McapError,
    },
}

/// Writes selected topics to an MCAP file; see the module docs.
pub struct Recorder {
    queue: Arc<ArrayQueue<Entry>>,
    wait_when_full: AtomicBool,
    topics: Option<HashSet<String>>,
    lost: AtomicU64,
    done: Arc<AtomicBool>,
    writer: Mutex<Option<JoinHandle<Result<u64, RecordError>>>>,
    path: PathBuf,
}

impl Recorder {
    /// Starts recording into `path`: every topic, or only those named in `topics` (`actor.port`).
    pub fn create(
        path: &Path,
        codecs: HashMap<&'static str, Codec>,
        topics: Option<HashSet<String>>,
    ) -> Result<Arc<Self>, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_owned(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(concat!("runtime ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|source| RecordError::Mcap {
                path: path.to_owned(),
                source,
            })?;
        let queue = Arc::new(ArrayQueue::new(QUEUE));
        let done = Arc::new(AtomicBool::new(false));
        let (q, d, p) = (Arc::clone(&queue), Arc::clone(&done), path.to_owned());
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || write_loop(writer, &q, &d, &codecs, &p))
            .map_err(io)?;
        Ok(Arc::new(Self {
            queue,
            wait_when_full: AtomicBool::new(false),
            topics,
            lost: AtomicU64::new(0),
            done,
            writer: Mutex::new(Some(handle)),
            path: path.to_owned(),
        }))
    }

    /// Writes what is queued, closes the file and returns the number of messages written.
    pub fn finish(&self) -> Result<u64, RecordError> {
        self.done.store(true, Ordering::Release);
        let handle = self
            .writer
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        let written = match handle {
            Some(h) => h.join().unwrap_or(Ok(0))?,
            None => 0,
        };
        let lost = self.lost.load(Ordering::Relaxed);
        if lost > 0 {
            tracing::warn!(
                "recording {}: {lost} message(s) lost because the writer fell behind",
                self.path.display()
            );
        }
        Ok(written)
    }

    /// Makes publishers wait for room instead of losing messages: for deterministic runs, which
    /// have no deadline to keep and must record everything. Never on the wall clock.
    pub fn wait_when_full(&self) {
        self.wait_when_full.store(true, Ordering::Relaxed);
    }

    /// Messages not recorded because the queue was full.
    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }
}

impl Tap for Recorder {
    fn published(&self, key: &TopicKey, type_name: &'static str, bytes: &[u8]) {
        let topic = format!("{}.{}", key.actor, key.port);
        if self.topics.as_ref().is_some_and(|t| !t.contains(&topic)) {
            return;
        }
        let entry = Entry {
            topic,
            type_name,
            bytes: bytes.to_vec(),
        };
        let mut entry = entry;
        loop {
            match self.queue.push(entry) {
                Ok(()) => return,
                Err(back) if self.wait_when_full.load(Ordering::Relaxed) => {
                    entry = back;
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(_) => {
                    self.lost.fetch_add(1, Ordering::Relaxed);
                    return;
                }
            }
        }
    }
}

/// The header stamp of a message (its first 8 bytes); a blob, whose header the tap does not
/// see, takes the stamp of the message recorded before it.
fn stamp_of(type_name: &str, bytes: &[u8], last: u64) -> u64 {
    if type_name == BLOB_TYPE_NAME {
        return last;
    }
    bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map_or(last, u64::from_le_bytes)
}

fn write_loop(
    mut writer: mcap::Writer<BufWriter<File>>,
    queue: &ArrayQueue<Entry>,
    done: &AtomicBool,
    codecs: &HashMap<&'static str, Codec>,
    path: &Path,
) -> Result<u64, RecordError> {
    let mcap_err = |source| RecordError::Mcap {
        path: path.to_owned(),
        source,
    };
    let mut schemas: HashMap<&'static str, u16> = HashMap::new();
    let mut channels: HashMap<String, u16> = HashMap::new();
    let mut sequence: HashMap<u16, u32> = HashMap::new();
    let mut written = 0u64;
    let mut since_flush = 0u64;
    let mut last_stamp = 0u64;
    loop {
        let Some(e) = queue.pop() else {
            if since_flush > 0 {
                writer.flush().map_err(mcap_err)?;
                since_flush = 0;
            }
            if done.load(Ordering::Acquire) && queue.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        let Some(codec) = codecs.get(e.type_name) else {
            continue;
        };
        let Some(json) = (codec.to_json)(&e.bytes) else {
            continue;
        };
        let schema = match schemas.get(e.type_name) {
            Some(&id) => id,
            None => {
                let data = serde_json::to_vec(&(codec.json_schema)()).unwrap_or_default();
                let id = writer
                    .add_schema(e.type_name, "jsonschema", &data)
                    .map_err(mcap_err)?;
                schemas.insert(e.type_name, id);
                id
            }
        };
        let channel = match channels.get(&e.topic) {
            Some(&id) => id,
            None => {
                let (actor, port) = e.topic.split_once('.').unwrap_or((&e.topic, ""));
                let id = writer
                    .add_channel(
                        schema,
                        &format!("/{actor}/{port}"),
                        "json",
                        &BTreeMap::from([("type".to_owned(), e.type_name.to_owned())]),
                    )
                    .map_err(mcap_err)?;
                channels.insert(e.topic.clone(), id);
                id
            }
        };
        let seq = sequence.entry(channel).or_insert(0);
        *seq += 1;
        let stamp = stamp_of(e.type_name, &e.bytes, last_stamp);
        last_stamp = stamp;
        let data = serde_json::to_vec(&json).unwrap_or_default();
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: *seq,
                    log_time: stamp,
                    publish_time: stamp,
                },
                &data,
            )
            .map_err(mcap_err)?;
        written += 1;
        since_flush += 1;
    }
    writer.finish().map_err(mcap_err)?;
    Ok(written)
}

/// One recorded message, decoded.
#[derive(Clone, Debug)]
pub struct Recorded {
    /// The channel's topic (`/actor/port`).
    pub topic: String,
    /// The message type (the schema's name).
    pub type_name: String,
    /// Log time, ns.
    pub log_time: u64,
    /// The message as JSON.
    pub json: serde_json::Value,
}

/// Reads every message of a recording in file order, up to the last complete chunk when the
/// file was cut short (a killed run); returns the messages and whether the file was complete.
pub fn read(path: &Path) -> Result<(Vec<Recorded>, bool), RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_owned(),
        source,
    })?;
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        })?;
    let mut out = Vec::new();
    // A finished file ends with the footer and the magic; a killed run's does not.
    let mut complete = bytes.len() > 2 * mcap::MAGIC.len() && bytes.ends_with(mcap::MAGIC);
    for m in stream {
        match m {
            Ok(m) => out.push(Recorded {
                topic: m.channel.topic.clone(),
                type_name: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                log_time: m.log_time,
                json: serde_json::from_slice(&m.data).unwrap_or(serde_json::Value::Null),
            }),
            Err(_) => {
                complete = false;
                break;
            }
        }
    }
    Ok((out, complete))
}
