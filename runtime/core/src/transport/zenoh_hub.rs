//! A hub's receive path: what happens to a sample between zenoh's receive thread and an input.
//!
//! The [`Intake`] runs in zenoh's subscriber callback: it checks the encoding, the attachment
//! and the sequence order, and feeds the hub's in-process topic. A fixed message is copied
//! once out of zenoh's pieces into aligned words ([`Arrived`]) that the topic shares by
//! reference, so fanning it out to the latest slot and to every queue copies nothing more, and
//! each input reads it in place ([`MessageHubReceiver`]). Read messages go back to the receive
//! thread through a [`Graveyard`], which frees nothing on an input's (possibly realtime)
//! thread and recycles the buffers. A blob's data stays in zenoh's sample ([`Received`]): it
//! is forwarded as it came and joined out of its fragments into a [`RecycledBuffer`] only when
//! read as one slice.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use crossbeam_queue::ArrayQueue;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::sample::{Sample, SampleKind};

use super::super::inproc::SharedValue;
use super::super::{InputMode, Receiver, Sender};
use super::{Attachment, Counters, lock};
use crate::message::{Blob, Bytes, Message, Pieces};

/// What a hub does with each sample: checks, orders, decodes, feeds the local topic.
pub(super) struct Intake<T> {
    pub(super) name: String,
    pub(super) expected: Encoding,
    pub(super) latest: bool,
    /// (publisher instance, last sequence number) of what was passed on.
    pub(super) last: (u64, u64),
    pub(super) feed: Box<dyn Sender<T>>,
    pub(super) decode: fn(&ZBytes, &Graveyard) -> Option<T>,
    pub(super) gaps: Arc<AtomicU64>,
    pub(super) counters: Arc<Counters>,
    /// This topic's received count, if this hub is the one that counts it.
    pub(super) received: Option<Arc<AtomicU64>>,
    /// Samples the local inputs have read, released here rather than on their threads.
    pub(super) graveyard: Arc<Graveyard>,
}

impl<T> Intake<T> {
    pub(super) fn take(&mut self, sample: &Sample) {
        self.pass_on(sample);
        // After the latest slot has let go of the message this one replaces.
        self.graveyard.clear();
    }

    fn pass_on(&mut self, sample: &Sample) {
        if sample.kind() != SampleKind::Put {
            return;
        }
        if sample.encoding() != &self.expected {
            let why = format!("encoding `{}`", sample.encoding());
            self.counters.reject(&self.name, &why);
            return;
        }
        let Some(att) = sample
            .attachment()
            .and_then(|a| Attachment::from_bytes(&a.to_bytes()))
        else {
            self.counters.reject(&self.name, "no valid attachment");
            return;
        };
        if att.replay && !self.latest {
            return;
        }
        if att.publisher == self.last.0 {
            if att.seq <= self.last.1 {
                return;
            }
            if !self.latest {
                let lost = att.seq - self.last.1 - 1;
                self.gaps.fetch_add(lost, Ordering::Relaxed);
            }
        }
        let Some(value) = (self.decode)(sample.payload(), &self.graveyard) else {
            self.counters
                .reject(&self.name, "payload of the wrong length or shape");
            return;
        };
        self.last = (att.publisher, att.seq);
        if self.feed.send(&value).is_ok()
            && !att.replay
            && let Some(r) = &self.received
        {
            r.fetch_add(1, Ordering::Release);
        }
    }
}

/// A local input fed by a hub; network gaps since it joined count as drops.
pub(super) struct HubReceiver<T> {
    inner: Box<dyn Receiver<T>>,
    gaps: Arc<AtomicU64>,
    gaps_at_join: u64,
}

impl<T> HubReceiver<T> {
    pub(super) fn new(inner: Box<dyn Receiver<T>>, gaps: Arc<AtomicU64>, mode: InputMode) -> Self {
        let gaps_at_join = match mode {
            InputMode::Latest => u64::MAX,
            InputMode::Queue(_) => gaps.load(Ordering::Relaxed),
        };
        Self {
            inner,
            gaps,
            gaps_at_join,
        }
    }
}

impl<T> Receiver<T> for HubReceiver<T> {
    fn try_recv(&mut self) -> Option<T> {
        self.inner.try_recv()
    }

    fn try_recv_with(&mut self, f: &mut dyn FnMut(&T)) -> bool {
        self.inner.try_recv_with(f)
    }

    fn dropped(&self) -> u64 {
        let lost = self
            .gaps
            .load(Ordering::Relaxed)
            .saturating_sub(self.gaps_at_join);
        self.inner.dropped() + lost
    }
}

/// A received fixed message, its length checked, copied once out of zenoh's pieces into
/// 8-byte words that every input reads in place; shared by reference.
///
/// The copy is what lets zenoh have its receive buffers back at once: a sample left in a
/// queue pins the buffer of the batch it came in, and a receive task whose small pool runs dry
/// allocates and zeroes a fresh 64 KiB buffer per batch.
#[derive(Clone)]
pub(super) struct Arrived(pub(super) Arc<Vec<u64>>);

impl SharedValue for Arrived {
    fn with_bytes(&self, f: &mut dyn FnMut(&[u8])) {
        f(bytemuck::cast_slice(&self.0));
    }
}

/// `payload` as an [`Arrived`] message of type `M` (in a spare buffer of `graveyard`'s when
/// one fits); `None` for the wrong length.
pub(super) fn arrive<M: Message>(payload: &ZBytes, graveyard: &Graveyard) -> Option<Arrived> {
    let len = std::mem::size_of::<M>();
    if payload.len() != len {
        return None;
    }
    let words = len.div_ceil(8);
    let mut buffer = graveyard.spare(words);
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut buffer[..]);
    let mut at = 0;
    for piece in payload.slices() {
        bytes.get_mut(at..at + piece.len())?.copy_from_slice(piece);
        at += piece.len();
    }
    Some(Arrived(Arc::new(buffer)))
}

/// Where read samples wait to be released on zenoh's receive thread (at its next sample), and
/// where their buffers are kept for the next ones.
pub(super) struct Graveyard {
    read: ArrayQueue<Arrived>,
    spare: ArrayQueue<Vec<u64>>,
}

/// Read samples a graveyard holds at most; more are released where they are read.
pub const GRAVEYARD_DEPTH: usize = 64;
/// Spare buffers a graveyard keeps at most.
pub const SPARE_BUFFERS: usize = 16;

impl Default for Graveyard {
    fn default() -> Self {
        Self {
            read: ArrayQueue::new(GRAVEYARD_DEPTH),
            spare: ArrayQueue::new(SPARE_BUFFERS),
        }
    }
}

impl Graveyard {
    fn bury(&self, sample: Arrived) {
        // Full (the receive thread is behind): release it here rather than wait.
        drop(self.read.push(sample));
    }

    /// Releases the read samples, keeping the buffers nobody else holds.
    fn clear(&self) {
        while let Some(Arrived(shared)) = self.read.pop() {
            if let Some(buffer) = Arc::into_inner(shared) {
                drop(self.spare.push(buffer));
            }
        }
    }

    /// A buffer of `words` words: a spare one of that length if the first spare fits, else a
    /// new one.
    fn spare(&self, words: usize) -> Vec<u64> {
        match self.spare.pop() {
            Some(buffer) if buffer.len() == words => buffer,
            _ => vec![0; words],
        }
    }

    #[cfg(test)]
    pub(super) fn counts(&self) -> (usize, usize) {
        (self.read.len(), self.spare.len())
    }

    #[cfg(test)]
    pub(super) fn release(&self) {
        self.clear();
    }
}

/// A local input of fixed messages fed by a hub: reads each sample where it lies.
pub(super) struct MessageHubReceiver<M> {
    inner: HubReceiver<Arrived>,
    graveyard: Arc<Graveyard>,
    _message: std::marker::PhantomData<fn() -> M>,
}

impl<M: Message> MessageHubReceiver<M> {
    pub(super) fn new(inner: HubReceiver<Arrived>, graveyard: Arc<Graveyard>) -> Self {
        Self {
            inner,
            graveyard,
            _message: std::marker::PhantomData,
        }
    }
}

impl<M: Message> Receiver<M> for MessageHubReceiver<M> {
    fn try_recv(&mut self) -> Option<M> {
        crate::transport::copied_out(self)
    }

    fn try_recv_with(&mut self, f: &mut dyn FnMut(&M)) -> bool {
        let Some(arrived) = self.inner.try_recv() else {
            return false;
        };
        let bytes: &[u8] = bytemuck::cast_slice(&arrived.0);
        // The length was checked on arrival and the words are 8-byte aligned, as every
        // message is: this always holds.
        let read = match bytes
            .get(..std::mem::size_of::<M>())
            .map(bytemuck::try_from_bytes::<M>)
        {
            Some(Ok(message)) => {
                f(message);
                true
            }
            _ => false,
        };
        self.graveyard.bury(arrived);
        read
    }

    fn dropped(&self) -> u64 {
        self.inner.dropped()
    }
}

/// The blob in `payload`, its data left where zenoh holds it ([`Received`]); `None` without a
/// format of at most 256 bytes ended by a zero byte.
pub(super) fn decode_blob(payload: &ZBytes, _: &Graveyard) -> Option<Blob> {
    let mut format: Vec<u8> = Vec::new();
    for piece in payload.slices() {
        match piece.iter().position(|&b| b == 0) {
            Some(zero) if format.len() + zero <= 256 => {
                format.extend_from_slice(&piece[..zero]);
                let format: Arc<str> = std::str::from_utf8(&format).ok()?.into();
                let data = Received {
                    payload: payload.clone(),
                    format: Arc::clone(&format),
                    joined: OnceLock::new(),
                };
                return Some(Blob {
                    header: Default::default(),
                    format,
                    data: Bytes::from_pieces(Arc::new(data)),
                });
            }
            None if format.len() + piece.len() <= 256 => format.extend_from_slice(piece),
            _ => return None,
        }
    }
    None
}

/// The data of a received blob: zenoh's sample, from the byte after the format's zero.
///
/// Forwarding the blob on zenoh sends the same sample again, without copying it. Reading it as
/// one slice joins its pieces, once, into a [`RecycledBuffer`] (a sample in one piece is read
/// where it lies); the sample is kept too, so a joined blob holds its bytes twice.
pub(super) struct Received {
    payload: ZBytes,
    /// The format the sample carries, before its zero byte.
    format: Arc<str>,
    joined: OnceLock<RecycledBuffer>,
}

impl Received {
    /// The whole sample (format, zero, data), if the blob still has the format `format`.
    pub(super) fn sample_for(&self, format: &str) -> Option<ZBytes> {
        (*self.format == *format).then(|| self.payload.clone())
    }

    /// Bytes of the format and its zero, before the data.
    fn skip(&self) -> usize {
        self.format.len() + 1
    }
}

impl Pieces for Received {
    fn len(&self) -> usize {
        self.payload.len() - self.skip()
    }

    fn for_each(&self, f: &mut dyn FnMut(&[u8])) {
        let mut skip = self.skip();
        for piece in self.payload.slices() {
            if skip >= piece.len() {
                skip -= piece.len();
                continue;
            }
            f(&piece[skip..]);
            skip = 0;
        }
    }

    fn joined(&self) -> &[u8] {
        let mut pieces = self.payload.slices();
        if let (Some(only), None) = (pieces.next(), pieces.next()) {
            return &only[self.skip()..];
        }
        let joined = self.joined.get_or_init(|| {
            let mut data = RecycledBuffer::take(self.len());
            self.for_each(&mut |piece| data.extend_from_slice(piece));
            RecycledBuffer(data)
        });
        &joined.0
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// The data of a received blob, whose allocation goes back to a small process-wide pool when
/// the last clone of the blob is dropped. A fresh megabyte-sized allocation is fresh memory
/// from the kernel (hundreds of page faults and zeroed pages, more than the copy itself);
/// reused buffers are already mapped. At most [`RECYCLED_BUFFERS`] buffers of at most
/// [`RECYCLED_MAX_BYTES`] each are kept.
struct RecycledBuffer(Vec<u8>);

/// Buffers the pool keeps at most.
pub const RECYCLED_BUFFERS: usize = 8;
/// Smallest buffer the pool keeps (smaller ones are cheap to allocate).
pub const RECYCLED_MIN_BYTES: usize = 64 << 10;
/// Largest buffer the pool keeps (bigger blobs are freed as usual).
pub const RECYCLED_MAX_BYTES: usize = 8 << 20;

static RECYCLED: Mutex<Vec<Vec<u8>>> = Mutex::new(Vec::new());

impl RecycledBuffer {
    /// An empty buffer with room for `len` bytes: the smallest pooled one that fits, or a new
    /// one.
    fn take(len: usize) -> Vec<u8> {
        if (RECYCLED_MIN_BYTES..=RECYCLED_MAX_BYTES).contains(&len) {
            let mut pool = lock(&RECYCLED);
            let fit = (0..pool.len())
                .filter(|&i| pool[i].capacity() >= len)
                .min_by_key(|&i| pool[i].capacity());
            if let Some(i) = fit {
                let mut buffer = pool.swap_remove(i);
                buffer.clear();
                return buffer;
            }
        }
        Vec::with_capacity(len)
    }
}

impl AsRef<[u8]> for RecycledBuffer {
    fn as_ref(&self) -> &[u8] {
        &self.0
    }
}

impl Drop for RecycledBuffer {
    fn drop(&mut self) {
        let capacity = self.0.capacity();
        if !(RECYCLED_MIN_BYTES..=RECYCLED_MAX_BYTES).contains(&capacity) {
            return;
        }
        // Never wait here (the last clone may be dropped anywhere): if the pool is busy, free.
        let Ok(mut pool) = RECYCLED.try_lock() else {
            return;
        };
        if pool.len() < RECYCLED_BUFFERS {
            pool.push(std::mem::take(&mut self.0));
        } else if let Some(smallest) = (0..pool.len()).min_by_key(|&i| pool[i].capacity())
            && pool[smallest].capacity() < capacity
        {
            // Keep the larger buffers: they are the expensive ones to map again.
            pool[smallest] = std::mem::take(&mut self.0);
        }
    }
}
