//! iceoryx2 ports on actor threads: [`Solo`], which makes an `ipc`-flavour port movable,
//! [`Shared`], a publisher its sender shares with the housekeeping thread, and the
//! fixed-message sender and receiver (blobs are in `shm_blob.rs`).

use super::*;

/// One `ipc`-flavour iceoryx2 port, movable to another thread.
///
/// `ipc` ports keep their own state behind an `Rc` (no lock inside any operation, unlike
/// `ipc_threadsafe`, whose mutex cost about a third of a small message's latency), so iceoryx2
/// does not mark them `Send`. The node and service state they refer to are `Arc`s and
/// thread-safe; the port's `Rc` is shared only with the samples it loans or receives. Fixed
/// messages never let a sample outlive the call that took it (they are written in place and
/// sent, or read in place and released); a lent blob sample is released only under its
/// subscriber's lock (see `LentSample`). So when a `Solo` moves, every clone of its `Rc` that
/// anyone touches moves with it or is touched under the same lock, and a `Solo` is never used
/// from two threads at once (it is not `Sync`; where two threads need it, it sits behind a
/// `Mutex`: publishers, see [`Shared`], and blob subscribers).
pub(super) struct Solo<T>(pub(super) T);

// SAFETY: see the type's docs.
unsafe impl<T> Send for Solo<T> {}

/// A publisher the housekeeping thread refreshes (late joiners get the last value).
pub(super) trait Refresh: Send + Sync {
    fn refresh(&self);
}

/// A publisher shared by its sender and the housekeeping thread.
///
/// Every send updates the publisher's connections itself, so the housekeeping thread refreshes
/// only a publisher that sent nothing since its previous round, and only if the lock is free:
/// it never makes a busy sender wait, and a quiet one only if it resumes during a refresh.
pub(super) struct Shared<P, H>
where
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    port: Mutex<Solo<Publisher<Svc, P, H>>>,
    /// Sends so far, and the count the housekeeping thread saw at its previous round.
    sends: AtomicU64,
    seen: AtomicU64,
}

impl<P, H> Shared<P, H>
where
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    pub(super) fn new(publisher: Publisher<Svc, P, H>) -> Self {
        Self {
            port: Mutex::new(Solo(publisher)),
            sends: AtomicU64::new(0),
            seen: AtomicU64::new(0),
        }
    }

    /// Runs `send` with the publisher (one send: loan, write, send).
    pub(super) fn send<T>(&self, send: impl FnOnce(&Publisher<Svc, P, H>) -> T) -> T {
        let done = send(&lock(&self.port).0);
        self.sends.fetch_add(1, Ordering::Relaxed);
        done
    }
}

impl<P, H> Refresh for Shared<P, H>
where
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    fn refresh(&self) {
        let sends = self.sends.load(Ordering::Relaxed);
        if self.seen.swap(sends, Ordering::Relaxed) != sends {
            return; // it sent since the previous round: its sends refreshed it
        }
        if let Ok(port) = self.port.try_lock() {
            let _ = port.0.update_connections();
        }
    }
}

pub(super) struct MessageSender<M: Message> {
    pub(super) key: TopicKey,
    pub(super) publisher: Arc<Shared<M, Envelope>>,
    pub(super) notifier: Solo<Notifier<Svc>>,
    pub(super) stamp: Stamp,
    pub(super) tap: Option<Arc<dyn Tap>>,
    pub(super) inner: Arc<Inner>,
}

impl<M: Message> Sender<M> for MessageSender<M> {
    fn send(&mut self, msg: &M) -> Result<(), TransportError> {
        if let Some(tap) = &self.tap {
            tap.published(&self.key, M::TYPE_NAME, msg.as_bytes());
        }
        let (key, stamp) = (&self.key, &mut self.stamp);
        self.publisher.send(|publisher| {
            let mut sample = publisher
                .loan_uninit()
                .map_err(|e| backend(key, "loaning a sample", e))?;
            *sample.user_header_mut() = stamp.next();
            // One copy, straight into shared memory (`write_payload` takes the value, which
            // for a large message can mean a second copy through the stack).
            // SAFETY: the loaned payload is a valid, exclusive slot for one `M`, and `msg` is a
            // whole `M` outside shared memory; after the copy the slot is initialised.
            let sample = unsafe {
                std::ptr::copy_nonoverlapping(msg, sample.payload_mut().as_mut_ptr(), 1);
                sample.assume_init()
            };
            sample.send().map_err(|e| backend(key, "sending", e))
        })?;
        self.inner.sent.fetch_add(1, Ordering::Relaxed);
        let _ = self.notifier.0.notify();
        Ok(())
    }
}

pub(super) struct MessageReceiver<M: Message> {
    pub(super) subscriber: Solo<Subscriber<Svc, M, Envelope>>,
    pub(super) gaps: Gaps,
    pub(super) _wake: Option<WakeGuard>,
    pub(super) failed: bool,
}

impl<M: Message> Receiver<M> for MessageReceiver<M> {
    fn try_recv(&mut self) -> Option<M> {
        crate::transport::copied_out(self)
    }

    fn try_recv_with(&mut self, f: &mut dyn FnMut(&M)) -> bool {
        loop {
            match self.subscriber.0.receive() {
                Ok(Some(sample)) => {
                    if self.gaps.accept(sample.user_header()) {
                        // Shown in place; the sample goes back when this returns.
                        f(sample.payload());
                        return true;
                    }
                }
                Ok(None) => return false,
                Err(e) => {
                    if !std::mem::replace(&mut self.failed, true) {
                        tracing::warn!("iceoryx2 receive failed: {e:?}");
                    }
                    return false;
                }
            }
        }
    }
    fn dropped(&self) -> u64 {
        self.gaps.dropped
    }
}
