//! The lockstep protocol over zenoh, for nodes on other hosts than the coordinator.
//!
//! Lines travel as samples: the coordinator publishes commands on
//! `rt/<topology>/@lockstep/<node>/cmd`, the node answers on `…/reply`, reliably and in
//! order. The coordinator greets each remote node with `@hello` until it answers `@ready`
//! (the node holds its replies back until greeted, so none is lost before the coordinator
//! listens). Each side watches the other's liveliness token (`rt/<topology>/@coordinator`,
//! `rt/<topology>/@node/<node>`), so a host that goes away ends the run with an error instead
//! of a wait without end.

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use super::lockstep::{LockstepError, NodeLink};

/// How often the coordinator greets a remote node that has not answered.
pub const HELLO_EVERY: Duration = Duration::from_millis(500);

fn keys(topology: &str, node: &str) -> (String, String) {
    let base = format!("rt/{topology}/@lockstep/{node}");
    (format!("{base}/cmd"), format!("{base}/reply"))
}

fn zerr(e: impl std::fmt::Display) -> String {
    format!("zenoh: {e}")
}

/// One line, or the end of the stream (the other side went away).
type Line = Option<String>;

/// The node's end, commands in: read it through a `BufReader`.
pub struct NodeCommands {
    _commands: zenoh::pubsub::Subscriber<()>,
    _watch: zenoh::pubsub::Subscriber<()>,
    lines: Receiver<Line>,
    pending: Vec<u8>,
}

/// The node's end, replies out (held back until the coordinator has called).
pub struct NodeReplies {
    greeted: Arc<(Mutex<bool>, Condvar)>,
    replies: zenoh::pubsub::Publisher<'static>,
    out: Vec<u8>,
}

/// Opens node `node`'s end of the channel on `session`.
pub fn node_end(
    session: &zenoh::Session,
    topology: &str,
    node: &str,
) -> Result<(NodeCommands, NodeReplies), String> {
    {
        let (cmd, reply) = keys(topology, node);
        let (tx, lines) = channel::<Line>();
        let greeted: Arc<(Mutex<bool>, Condvar)> = Arc::default();
        let flag = Arc::clone(&greeted);
        let feed = tx.clone();
        let commands = session
            .declare_subscriber(cmd)
            .callback(move |s| {
                let line = s.payload().try_to_string().map(|l| l.into_owned());
                let Ok(line) = line else { return };
                if line == "@hello" {
                    let (lock, cv) = &*flag;
                    *lock.lock().unwrap_or_else(|p| p.into_inner()) = true;
                    cv.notify_all();
                }
                let _ = feed.send(Some(line));
            })
            .wait()
            .map_err(zerr)?;
        let watch = session
            .liveliness()
            .declare_subscriber(format!("rt/{topology}/@coordinator"))
            .callback(move |s| {
                if s.kind() == SampleKind::Delete {
                    let _ = tx.send(None);
                }
            })
            .wait()
            .map_err(zerr)?;
        let replies = session
            .declare_publisher(reply)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)?;
        Ok((
            NodeCommands {
                _commands: commands,
                _watch: watch,
                lines,
                pending: Vec::new(),
            },
            NodeReplies {
                greeted,
                replies,
                out: Vec::new(),
            },
        ))
    }
}

impl Read for NodeCommands {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.pending.is_empty() {
            match self.lines.recv() {
                Ok(Some(line)) => {
                    self.pending = line.into_bytes();
                    self.pending.push(b'\n');
                }
                Ok(None) | Err(_) => {
                    tracing::warn!("the lockstep coordinator went away");
                    return Ok(0);
                }
            }
        }
        let n = buf.len().min(self.pending.len());
        buf[..n].copy_from_slice(&self.pending[..n]);
        self.pending.drain(..n);
        Ok(n)
    }
}

impl Write for NodeReplies {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        {
            let (lock, cv) = &*self.greeted;
            let mut greeted = lock.lock().unwrap_or_else(|p| p.into_inner());
            while !*greeted {
                tracing::info!("waiting for the lockstep coordinator to call");
                greeted = cv
                    .wait_timeout(greeted, Duration::from_secs(10))
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            }
        }
        let text = String::from_utf8_lossy(&self.out).into_owned();
        self.out.clear();
        for line in text.lines() {
            self.replies
                .put(line.to_owned())
                .wait()
                .map_err(|e| std::io::Error::other(e.to_string()))?;
        }
        Ok(())
    }
}

/// The coordinator's end of a node on another host.
pub struct RemoteNode {
    name: String,
    commands: zenoh::pubsub::Publisher<'static>,
    _replies: zenoh::pubsub::Subscriber<()>,
    _watch: zenoh::pubsub::Subscriber<()>,
    lines: Receiver<Line>,
    ready: bool,
}

impl RemoteNode {
    /// Opens the channel to node `node` of `topology` on `session`.
    pub fn open(session: &zenoh::Session, topology: &str, node: &str) -> Result<Self, String> {
        let (cmd, reply) = keys(topology, node);
        let (tx, lines) = channel::<Line>();
        let feed = tx.clone();
        let replies = session
            .declare_subscriber(reply)
            .callback(move |s| {
                if let Ok(line) = s.payload().try_to_string() {
                    let _ = feed.send(Some(line.into_owned()));
                }
            })
            .wait()
            .map_err(zerr)?;
        let seen = AtomicBool::new(false);
        let watch = session
            .liveliness()
            .declare_subscriber(format!("rt/{topology}/@node/{node}"))
            // With history, a node whose token was declared before this watch still counts as
            // seen, so its departure ends the run instead of leaving a reply awaited forever.
            .history(true)
            .callback(move |s| match s.kind() {
                SampleKind::Put => seen.store(true, Ordering::Relaxed),
                SampleKind::Delete if seen.load(Ordering::Relaxed) => {
                    let _ = tx.send(None);
                }
                SampleKind::Delete => {}
            })
            .wait()
            .map_err(zerr)?;
        let commands = session
            .declare_publisher(cmd)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)?;
        Ok(Self {
            name: node.to_owned(),
            commands,
            _replies: replies,
            _watch: watch,
            lines,
            ready: false,
        })
    }

    /// Greets the node until it answers `@ready` or `timeout` passes.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<(), LockstepError> {
        let deadline = std::time::Instant::now() + timeout;
        while !self.ready {
            if std::time::Instant::now() > deadline {
                return Err(LockstepError::HungUp(format!(
                    "node `{}` (never answered within {} s)",
                    self.name,
                    timeout.as_secs()
                )));
            }
            self.send("@hello")?;
            match self.lines.recv_timeout(HELLO_EVERY) {
                Ok(Some(line)) if line == "@ready" => self.ready = true,
                Ok(Some(_)) | Err(RecvTimeoutError::Timeout) => {}
                Ok(None) | Err(RecvTimeoutError::Disconnected) => {
                    return Err(LockstepError::HungUp(format!("node `{}`", self.name)));
                }
            }
        }
        Ok(())
    }
}

impl NodeLink for RemoteNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, line: &str) -> Result<(), LockstepError> {
        self.commands
            .put(line.to_owned())
            .wait()
            .map_err(|_| LockstepError::HungUp(format!("node `{}`", self.name)))
    }

    fn recv(&mut self) -> Result<String, LockstepError> {
        match self.lines.recv() {
            Ok(Some(line)) => Ok(line),
            Ok(None) | Err(_) => Err(LockstepError::HungUp(format!(
                "node `{}` (its host went away)",
                self.name
            ))),
        }
    }
}
