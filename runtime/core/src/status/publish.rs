//! The thread that publishes a process's status (see the parent module's docs).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::*;
use zenoh::Wait;

use super::{Board, PERIOD, key};

use super::Svc;

/// Largest status message, bytes (a few hundred per actor).
const MAX_STATUS_BYTES: usize = 256 * 1024;

/// Publishes a [`Board`] until dropped.
pub struct StatusPublisher {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    _queryable: Option<zenoh::query::Queryable<()>>,
}

impl StatusPublisher {
    /// Starts publishing `board` over iceoryx2, and answering status queries on `zenoh` when
    /// given. A status that cannot be published is a warning, never a failed run.
    pub(crate) fn start(mut board: Board, zenoh: Option<&zenoh::Session>) -> Self {
        let name = key(&board.topology, &board.node);
        let latest: Arc<Mutex<Arc<str>>> = Arc::new(Mutex::new(Arc::from("")));
        let queryable = zenoh.and_then(|session| {
            let latest = Arc::clone(&latest);
            let reply_key = name.clone();
            session
                .declare_queryable(name.as_str())
                .callback(move |query| {
                    let json = Arc::clone(&latest.lock().unwrap_or_else(PoisonError::into_inner));
                    if !json.is_empty() {
                        let _ = query.reply(reply_key.as_str(), json.as_bytes()).wait();
                    }
                })
                .wait()
                .map_err(|e| tracing::warn!("status is not served to other hosts: {e}"))
                .ok()
        });
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("runtime-status".into())
                .spawn(move || {
                    let mut shm = match ShmStatus::open(&name) {
                        Ok(p) => Some(p),
                        Err(e) => {
                            tracing::warn!("status is not published on this host: {e}");
                            None
                        }
                    };
                    while !stop.load(Ordering::Relaxed) {
                        let json = match serde_json::to_string(&board.snapshot()) {
                            Ok(j) => j,
                            Err(e) => {
                                tracing::warn!("status not serialised: {e}");
                                break;
                            }
                        };
                        if let Some(p) = &mut shm
                            && let Err(e) = p.send(json.as_bytes())
                        {
                            tracing::warn!("status not published: {e}");
                            shm = None;
                        }
                        *latest.lock().unwrap_or_else(PoisonError::into_inner) = json.into();
                        sleep_unless(&stop, PERIOD);
                    }
                })
                .map_err(|e| tracing::warn!("status thread not started: {e}"))
                .ok()
        };
        Self {
            stop,
            thread,
            _queryable: queryable,
        }
    }
}

impl Drop for StatusPublisher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let step = Duration::from_millis(20);
    let mut left = d;
    while !left.is_zero() && !stop.load(Ordering::Relaxed) {
        let s = left.min(step);
        std::thread::sleep(s);
        left -= s;
    }
}

/// The iceoryx2 side: a `[u8]` service with a history of one.
struct ShmStatus {
    publisher: iceoryx2::port::publisher::Publisher<Svc, [u8], ()>,
    _node: Node<Svc>,
}

impl ShmStatus {
    fn open(name: &str) -> Result<Self, String> {
        let node = super::shm_node()?;
        let service_name = ServiceName::new(name).map_err(|e| format!("{name}: {e:?}"))?;
        let service = node
            .service_builder(&service_name)
            .publish_subscribe::<[u8]>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .max_publishers(1)
            .max_subscribers(16)
            .max_nodes(18)
            .create()
            .map_err(|e| format!("service {name}: {e:?}"))?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(MAX_STATUS_BYTES)
            .create()
            .map_err(|e| format!("publisher {name}: {e:?}"))?;
        Ok(Self {
            publisher,
            _node: node,
        })
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), String> {
        if bytes.len() > MAX_STATUS_BYTES {
            return Err(format!(
                "{} bytes is more than {MAX_STATUS_BYTES}",
                bytes.len()
            ));
        }
        let sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(|e| format!("{e:?}"))?;
        sample
            .write_from_slice(bytes)
            .send()
            .map(|_| ())
            .map_err(|e| format!("{e:?}"))
    }
}
