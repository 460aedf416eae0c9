//! Blobs over iceoryx2: `[u8]` slice services, and large received blobs lent from shared
//! memory instead of copied (see the parent module's docs).

use std::mem::ManuallyDrop;

use iceoryx2::sample::Sample;

use super::*;

type BlobSubscriber = Arc<Mutex<Solo<Subscriber<Svc, [u8], BlobEnvelope>>>>;

pub(super) struct BlobSender {
    pub(super) key: TopicKey,
    pub(super) publisher: Arc<Shared<[u8], BlobEnvelope>>,
    pub(super) notifier: Solo<Notifier<Svc>>,
    pub(super) stamp: Stamp,
    pub(super) tap: Option<Arc<dyn Tap>>,
    pub(super) inner: Arc<Inner>,
}

impl Sender<Blob> for BlobSender {
    fn send(&mut self, blob: &Blob) -> Result<(), TransportError> {
        let format = blob.format.as_bytes();
        if format.len() > MAX_FORMAT_LEN {
            return Err(backend(
                &self.key,
                "blob format",
                format!("`{}` is longer than {MAX_FORMAT_LEN} bytes", blob.format),
            ));
        }
        if let Some(tap) = &self.tap {
            let mut bytes = Vec::with_capacity(format.len() + 1 + blob.data.len());
            bytes.extend_from_slice(format);
            bytes.push(0);
            bytes.extend_from_slice(&blob.data);
            tap.published(&self.key, BLOB_TYPE_NAME, &bytes);
        }
        let (key, stamp) = (&self.key, &mut self.stamp);
        self.publisher.send(|publisher| {
            let mut sample = publisher
                .loan_slice_uninit(blob.data.len())
                .map_err(|e| backend(key, "loaning a blob", e))?;
            let header = sample.user_header_mut();
            header.envelope = stamp.next();
            header.header = blob.header;
            header.format_len = format.len() as u64;
            header.format = [0; MAX_FORMAT_LEN];
            header.format[..format.len()].copy_from_slice(format);
            sample
                .write_from_slice(&blob.data)
                .send()
                .map_err(|e| backend(key, "sending a blob", e))
        })?;
        self.inner.sent.fetch_add(1, Ordering::Relaxed);
        let _ = self.notifier.0.notify();
        Ok(())
    }
}

pub(super) struct BlobReceiver {
    pub(super) subscriber: BlobSubscriber,
    pub(super) gaps: Gaps,
    pub(super) lent: Vec<Weak<LentSample>>,
    pub(super) _wake: Option<WakeGuard>,
}

/// A received blob sample lent to actors: its bytes stay in the publisher's shared memory until
/// the last [`Bytes`] clone of it is dropped, then the sample goes back.
///
/// A sample shares its subscriber's single-threaded `Rc` (see [`Solo`]), and the last clone
/// may be dropped on any thread, so the sample is released only while holding the
/// subscriber's lock, the same lock every `receive` takes. Reading it must not take the `Rc`
/// either: iceoryx2's `Sample::payload` for a slice does (it asks the subscriber for the
/// payload size), so the payload is located once, under the lock, when the sample is lent.
pub(super) struct LentSample {
    sample: ManuallyDrop<Sample<Svc, [u8], BlobEnvelope>>,
    /// The sample's payload in shared memory, valid while `sample` is.
    payload: *const [u8],
    subscriber: BlobSubscriber,
}

impl Drop for LentSample {
    fn drop(&mut self) {
        let _subscriber = lock(&self.subscriber);
        // SAFETY: dropped once, here, under the subscriber's lock; never used afterwards.
        unsafe { ManuallyDrop::drop(&mut self.sample) };
    }
}

// SAFETY: the only thread-affine part of a sample is the subscriber's `Rc`, touched only when
// the sample is lent (under the lock, in `BlobReceiver::bytes`) and released (under the lock,
// in `Drop`). Its payload is shared memory, mapped for as long as the sample (and the
// subscriber it keeps alive) lives, and never mutated; reading it goes through `payload`,
// which takes no `Rc`. (The `lent_blobs_released_on_other_threads_while_receiving` test caught
// the `Rc` that `Sample::payload` took when reads went through it.)
unsafe impl Send for LentSample {}
// SAFETY: see above; shared access only reads the payload.
unsafe impl Sync for LentSample {}

impl AsRef<[u8]> for LentSample {
    fn as_ref(&self) -> &[u8] {
        // SAFETY: `payload` points into the sample, which lives as long as `self`.
        unsafe { &*self.payload }
    }
}

impl BlobReceiver {
    /// Lends a sample if it is large and few are lent already; otherwise copies it, so that
    /// actors holding many blobs never exhaust the subscriber's borrowing limit. Called with
    /// the subscriber's lock held (the copied sample is released here).
    fn bytes(&mut self, sample: Sample<Svc, [u8], BlobEnvelope>) -> Bytes {
        self.lent.retain(|w| w.strong_count() > 0);
        if sample.payload().len() < LEND_MIN_BYTES || self.lent.len() >= MAX_LENT {
            return Bytes::from(sample.payload());
        }
        let payload: *const [u8] = sample.payload();
        let lent = Arc::new(LentSample {
            sample: ManuallyDrop::new(sample),
            payload,
            subscriber: Arc::clone(&self.subscriber),
        });
        self.lent.push(Arc::downgrade(&lent));
        Bytes::from_owner(lent)
    }
}

impl Receiver<Blob> for BlobReceiver {
    fn try_recv(&mut self) -> Option<Blob> {
        let subscriber = Arc::clone(&self.subscriber);
        let subscriber = lock(&subscriber);
        loop {
            let sample = subscriber.0.receive().ok()??;
            let h = *sample.user_header();
            if !self.gaps.accept(&h.envelope) {
                continue;
            }
            let len = (h.format_len as usize).min(MAX_FORMAT_LEN);
            let format = String::from_utf8_lossy(&h.format[..len]).into_owned();
            let mut blob = Blob::new(&format, self.bytes(sample));
            blob.header = h.header;
            return Some(blob);
        }
    }
    fn dropped(&self) -> u64 {
        self.gaps.dropped
    }
}
