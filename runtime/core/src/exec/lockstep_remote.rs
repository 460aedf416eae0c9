//! The lockstep protocol over zenoh, for nodes on other hosts than the coordinator.
//!
//! Lines travel as samples: the coordinator publishes commands on
//! `rt/<topology>/@lockstep/<node>/cmd`, the node answers on `…/reply`, reliably and in
//! order. The coordinator greets each remote node with `@hello` until it answers `@ready`
//! (the node holds its replies back until greeted, so none is lost before the coordinator
//! listens). Each side watches the other's liveliness token (`rt/<topology>/@coordinator`,
//! `rt/<topology>/@node/<node>`), so a host that goes away ends the run with an error instead
//! of a wait without end; one whose link only flaps (back within [`COME_BACK_WITHIN`]) does not.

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
/// How long the coordinator waits for a remote node whose host went away to come back (a
/// link that flaps) before it ends the run.
pub const COME_BACK_WITHIN: Duration = Duration::from_secs(10);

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
    /// Whether the node's liveliness token is there now.
    present: Arc<AtomicBool>,
    /// How long a departed node may take to come back ([`COME_BACK_WITHIN`]).
    grace: Duration,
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
        let present = Arc::new(AtomicBool::new(false));
        let here = Arc::clone(&present);
        let watch = session
            .liveliness()
            .declare_subscriber(format!("rt/{topology}/@node/{node}"))
            // With history, a node whose token was declared before this watch still counts as
            // seen, so its departure is noticed (and ends the run unless it comes back).
            .history(true)
            .callback(move |s| match s.kind() {
                SampleKind::Put => {
                    seen.store(true, Ordering::Relaxed);
                    here.store(true, Ordering::Release);
                }
                SampleKind::Delete if seen.load(Ordering::Relaxed) => {
                    here.store(false, Ordering::Release);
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
            present,
            grace: COME_BACK_WITHIN,
            ready: false,
        })
    }

    /// After the node's host went away: whether it is back within [`COME_BACK_WITHIN`].
    fn came_back(&self) -> bool {
        let deadline = std::time::Instant::now() + self.grace;
        while std::time::Instant::now() < deadline {
            if self.present.load(Ordering::Acquire) {
                tracing::warn!(
                    "remote node `{}` is back after its link dropped; the run goes on (a message \
                     sent while it was away would be lost, and the run would then wait)",
                    self.name
                );
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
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
                // A departure before it answered: keep greeting until the deadline.
                Ok(Some(_) | None) | Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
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
        loop {
            match self.lines.recv() {
                Ok(Some(line)) => return Ok(line),
                Ok(None) if self.came_back() => {}
                Ok(None) | Err(_) => {
                    return Err(LockstepError::HungUp(format!(
                        "node `{}` (its host went away and did not come back within {:.1} s)",
                        self.name,
                        self.grace.as_secs_f64()
                    )));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::zenoh::tests::session_pair;

    fn wait_for(what: &str, f: impl Fn() -> bool) {
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while !f() {
            assert!(std::time::Instant::now() < deadline, "never: {what}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    #[test]
    fn a_node_whose_link_flaps_is_waited_for_and_one_that_stays_away_ends_the_run() {
        let (coordinator, host) = session_pair();
        let mut node = RemoteNode::open(&coordinator, "flap", "n").expect("open");
        node.grace = Duration::from_millis(500);
        let token = |s: &zenoh::Session| {
            s.liveliness()
                .declare_token("rt/flap/@node/n")
                .wait()
                .expect("token")
        };
        let replies = host
            .declare_publisher("rt/flap/@lockstep/n/reply")
            .wait()
            .expect("replies");
        let first = token(&host);
        wait_for("the node is seen", || node.present.load(Ordering::Acquire));
        // The link flaps: the token goes and comes back, then the node answers.
        drop(first);
        wait_for("the departure is seen", || {
            !node.present.load(Ordering::Acquire)
        });
        let second = token(&host);
        wait_for("the return is seen", || {
            node.present.load(Ordering::Acquire)
        });
        replies.put("@done 1").wait().expect("reply");
        assert_eq!(node.recv().expect("the run goes on"), "@done 1");
        // Gone for good: the run ends with an error naming the node.
        drop(second);
        let err = node.recv().expect_err("the node stayed away");
        assert!(err.to_string().contains("node `n`"), "{err}");
    }
}
