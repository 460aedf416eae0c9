//! The transport conformance suite: the contract of [`super`] as executable checks.
//!
//! Each check takes a transport and panics with a message naming the broken rule. Delivery may
//! be asynchronous (iceoryx2 across processes, zenoh across hosts), so checks wait up to
//! [`PATIENCE`] for messages that must arrive, and never rely on timing for their verdicts.
//! [`transport_conformance_tests!`](crate::transport_conformance_tests) expands every check
//! into a `#[test]` for one transport.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use super::{InputMode, Receiver, TopicKey, Transport, TransportError, Wake};
use crate::message::{Blob, Scalar, Vector3};

/// How long a check waits for a message that must arrive.
pub const PATIENCE: Duration = Duration::from_secs(5);

/// A topic key no other check (or process) uses.
pub fn unique_key(check: &str) -> TopicKey {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    TopicKey::new(
        &format!("conformance-{}-{nanos}-{n}", std::process::id()),
        check,
        "out",
    )
}

fn vector(n: u64) -> Vector3 {
    let mut v = Vector3::default();
    v.header.seq = n;
    let x = n as f64;
    v.xyz = [x, x, x];
    v
}

/// Waits until `rx` yields a message or [`PATIENCE`] runs out.
pub fn recv_within<M>(rx: &mut dyn Receiver<M>) -> Option<M> {
    let deadline = Instant::now() + PATIENCE;
    loop {
        if let Some(m) = rx.try_recv() {
            return Some(m);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// Queue subscribers see every message, in publication order.
pub fn queue_keeps_order<T: Transport>(t: &T) {
    let key = unique_key("order");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut rx = t
        .subscriber::<Vector3>(&key, InputMode::Queue(64), None)
        .expect("subscriber");
    for n in 1..=50 {
        tx.send(&vector(n)).expect("send");
    }
    for n in 1..=50 {
        let got = recv_within(rx.as_mut()).unwrap_or_else(|| panic!("message {n} never arrived"));
        assert_eq!(got.header.seq, n, "queue delivered out of order");
    }
    assert_eq!(
        rx.dropped(),
        0,
        "nothing may be dropped below the queue depth"
    );
}

/// A latest-value subscriber gets the newest value once, then nothing until a newer one.
pub fn latest_returns_newest_once<T: Transport>(t: &T) {
    let key = unique_key("latest");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut rx = t
        .subscriber::<Vector3>(&key, InputMode::Latest, None)
        .expect("subscriber");
    for n in 1..=3 {
        tx.send(&vector(n)).expect("send");
    }
    let mut last = 0;
    while last < 3 {
        let got = recv_within(rx.as_mut()).expect("latest value never arrived");
        assert!(got.header.seq > last, "latest value went backwards");
        last = got.header.seq;
    }
    assert_eq!(
        rx.try_recv(),
        None,
        "a latest value must be returned only once"
    );
    tx.send(&vector(4)).expect("send");
    assert_eq!(recv_within(rx.as_mut()).map(|m| m.header.seq), Some(4));
    assert_eq!(rx.dropped(), 0, "overwriting a latest value is not a drop");
}

/// `try_recv_with` keeps the same contract as `try_recv`: queue order, each message once, a
/// latest value once, and `false` when nothing new arrived.
pub fn in_place_reads_keep_the_contract<T: Transport>(t: &T) {
    let key = unique_key("in-place");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut queue = t
        .subscriber::<Vector3>(&key, InputMode::Queue(16), None)
        .expect("queue subscriber");
    let mut latest = t
        .subscriber::<Vector3>(&key, InputMode::Latest, None)
        .expect("latest subscriber");
    for n in 1..=5 {
        tx.send(&vector(n)).expect("send");
    }
    let mut seen = Vec::new();
    let deadline = Instant::now() + PATIENCE;
    while seen.len() < 5 && Instant::now() < deadline {
        if !queue.try_recv_with(&mut |m| seen.push((m.header.seq, m.xyz[0]))) {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let expected: Vec<(u64, f64)> = (1..=5).map(|n| (n, n as f64)).collect();
    assert_eq!(
        seen, expected,
        "queue read in place out of order or changed"
    );
    assert!(!queue.try_recv_with(&mut |_| panic!("nothing new was published")));
    let mut newest = 0;
    while newest < 5 && Instant::now() < deadline {
        latest.try_recv_with(&mut |m| newest = m.header.seq);
    }
    assert_eq!(newest, 5, "the latest value never arrived in place");
    assert!(
        !latest.try_recv_with(&mut |_| panic!("a latest value is shown once")),
        "a latest value must be shown only once"
    );
}

/// A full queue discards the oldest messages and counts them; the newest survive.
pub fn full_queue_drops_oldest<T: Transport>(t: &T) {
    let key = unique_key("full");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut rx = t
        .subscriber::<Vector3>(&key, InputMode::Queue(4), None)
        .expect("subscriber");
    let mut wait_rx = t
        .subscriber::<Vector3>(&key, InputMode::Queue(16), None)
        .expect("subscriber");
    for n in 1..=10 {
        tx.send(&vector(n)).expect("send");
    }
    // Wait until everything was delivered (the deep queue sees all ten).
    for n in 1..=10 {
        assert_eq!(recv_within(wait_rx.as_mut()).map(|m| m.header.seq), Some(n));
    }
    // Drops are counted by the time the subscriber reads past them (a transport across
    // processes learns of them from sequence gaps).
    let mut kept = Vec::new();
    let deadline = Instant::now() + PATIENCE;
    while kept.last() != Some(&10) && Instant::now() < deadline {
        match rx.try_recv() {
            Some(m) => kept.push(m.header.seq),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    assert_eq!(
        kept,
        vec![7, 8, 9, 10],
        "a full queue must keep the newest messages"
    );
    assert_eq!(rx.dropped(), 6, "every discarded message must be counted");
}

/// A latest-value subscriber that joins late sees the last published value.
pub fn late_latest_joiner_sees_last_value<T: Transport>(t: &T) {
    let key = unique_key("late-latest");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    // An early subscriber proves the value was delivered before the late one joins.
    let mut early = t
        .subscriber::<Vector3>(&key, InputMode::Queue(8), None)
        .expect("subscriber");
    tx.send(&vector(5)).expect("send");
    assert_eq!(recv_within(early.as_mut()).map(|m| m.header.seq), Some(5));
    let mut late = t
        .subscriber::<Vector3>(&key, InputMode::Latest, None)
        .expect("subscriber");
    assert_eq!(
        recv_within(late.as_mut()).map(|m| m.header.seq),
        Some(5),
        "a late latest-value subscriber must see the last value"
    );
}

/// A queue subscriber that joins late sees only what is published after it joined.
pub fn late_queue_joiner_sees_only_new<T: Transport>(t: &T) {
    let key = unique_key("late-queue");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut early = t
        .subscriber::<Vector3>(&key, InputMode::Queue(8), None)
        .expect("subscriber");
    tx.send(&vector(1)).expect("send");
    assert_eq!(recv_within(early.as_mut()).map(|m| m.header.seq), Some(1));
    let mut late = t
        .subscriber::<Vector3>(&key, InputMode::Queue(8), None)
        .expect("subscriber");
    tx.send(&vector(2)).expect("send");
    assert_eq!(
        recv_within(late.as_mut()).map(|m| m.header.seq),
        Some(2),
        "a late queue subscriber must not see messages from before it joined"
    );
}

/// Every subscriber of a topic gets every message.
pub fn fan_out_reaches_every_subscriber<T: Transport>(t: &T) {
    let key = unique_key("fan-out");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut rxs: Vec<_> = (0..4)
        .map(|_| {
            t.subscriber::<Vector3>(&key, InputMode::Queue(16), None)
                .expect("subscriber")
        })
        .collect();
    for n in 1..=8 {
        tx.send(&vector(n)).expect("send");
    }
    for rx in &mut rxs {
        for n in 1..=8 {
            assert_eq!(recv_within(rx.as_mut()).map(|m| m.header.seq), Some(n));
        }
    }
}

/// A topic refuses a subscriber or publisher of another message type.
pub fn type_mismatch_is_refused<T: Transport>(t: &T) {
    let key = unique_key("types");
    let _tx = t.publisher::<Vector3>(&key).expect("publisher");
    match t.subscriber::<Scalar>(&key, InputMode::Latest, None) {
        Err(TransportError::TypeMismatch { .. }) => {}
        Err(other) => panic!("expected a type mismatch, got {other}"),
        Ok(_) => panic!("a subscriber of another type must be refused"),
    }
}

/// A queue of depth zero and a second publisher are refused.
pub fn bad_requests_are_refused<T: Transport>(t: &T) {
    let key = unique_key("bad");
    let _tx = t.publisher::<Vector3>(&key).expect("publisher");
    assert!(matches!(
        t.subscriber::<Vector3>(&key, InputMode::Queue(0), None),
        Err(TransportError::ZeroDepth)
    ));
    assert!(matches!(
        t.publisher::<Vector3>(&key),
        Err(TransportError::DuplicatePublisher(_))
    ));
}

/// Publishing with no subscriber succeeds.
pub fn publishing_alone_succeeds<T: Transport>(t: &T) {
    let key = unique_key("alone");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    for n in 1..=100 {
        tx.send(&vector(n))
            .expect("publishing without subscribers must succeed");
    }
}

struct CountingWake(AtomicU64);

impl Wake for CountingWake {
    fn wake(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

/// A subscriber opened with a wake handle is woken when messages arrive.
pub fn subscribers_are_woken<T: Transport>(t: &T) {
    let key = unique_key("wake");
    let wake = Arc::new(CountingWake(AtomicU64::new(0)));
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut rx = t
        .subscriber::<Vector3>(
            &key,
            InputMode::Queue(8),
            Some(wake.clone() as Arc<dyn Wake>),
        )
        .expect("subscriber");
    assert_eq!(
        wake.0.load(Ordering::Relaxed),
        0,
        "woken before anything was sent"
    );
    tx.send(&vector(1)).expect("send");
    assert_eq!(recv_within(rx.as_mut()).map(|m| m.header.seq), Some(1));
    let deadline = Instant::now() + PATIENCE;
    while wake.0.load(Ordering::Relaxed) == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        wake.0.load(Ordering::Relaxed) >= 1,
        "the subscriber was never woken"
    );
}

/// Blobs of a megabyte arrive whole, in order, in both modes.
pub fn blobs_arrive_whole<T: Transport>(t: &T) {
    let key = unique_key("blob");
    let mut tx = t.blob_publisher(&key).expect("blob publisher");
    let mut queue = t
        .blob_subscriber(&key, InputMode::Queue(4), None)
        .expect("blob subscriber");
    let mut latest = t
        .blob_subscriber(&key, InputMode::Latest, None)
        .expect("blob subscriber");
    let payloads: Vec<Vec<u8>> = (0..3u8)
        .map(|k| {
            (0..1 << 20)
                .map(|i: u32| (i as u8).wrapping_mul(k + 1))
                .collect()
        })
        .collect();
    for p in &payloads {
        tx.send(&Blob::new("test/bytes", p.clone()))
            .expect("send blob");
    }
    for p in &payloads {
        let got = recv_within(queue.as_mut()).expect("blob never arrived");
        assert_eq!(&*got.format, "test/bytes");
        assert!(got.data[..] == p[..], "blob bytes changed in transit");
    }
    let mut newest = recv_within(latest.as_mut()).expect("latest blob never arrived");
    while let Some(b) = latest.try_recv() {
        newest = b;
    }
    let deadline = Instant::now() + PATIENCE;
    while newest.data[..] != payloads[2][..] && Instant::now() < deadline {
        if let Some(b) = latest.try_recv() {
            newest = b;
        }
    }
    assert!(
        newest.data[..] == payloads[2][..],
        "latest blob is not the newest"
    );
}

/// Under a concurrent publisher a queue stays ordered and a latest value is never torn.
pub fn concurrent_reads_are_whole_and_ordered<T: Transport>(t: &T) {
    const COUNT: u64 = 20_000;
    let key = unique_key("concurrent");
    let mut tx = t.publisher::<Vector3>(&key).expect("publisher");
    let mut queue = t
        .subscriber::<Vector3>(&key, InputMode::Queue(COUNT as usize), None)
        .expect("subscriber");
    let mut latest = t
        .subscriber::<Vector3>(&key, InputMode::Latest, None)
        .expect("subscriber");
    let writer = std::thread::spawn(move || {
        for n in 1..=COUNT {
            tx.send(&vector(n)).expect("send");
        }
        tx
    });
    let mut last_latest = 0;
    let mut last_queued = 0;
    let deadline = Instant::now() + PATIENCE * 4;
    while last_queued < COUNT && Instant::now() < deadline {
        if let Some(m) = latest.try_recv() {
            assert!(
                m.xyz.iter().all(|&x| x == m.header.seq as f64),
                "torn read: {m:?}"
            );
            assert!(m.header.seq > last_latest, "latest value went backwards");
            last_latest = m.header.seq;
        }
        while let Some(m) = queue.try_recv() {
            assert_eq!(
                m.header.seq,
                last_queued + 1,
                "queue lost or reordered a message"
            );
            last_queued = m.header.seq;
        }
    }
    let _tx = writer.join().expect("writer thread");
    assert_eq!(last_queued, COUNT, "not every message arrived");
    assert_eq!(queue.dropped(), 0);
}

/// Expands every conformance check into a `#[test]` for the transport built by `$make`.
#[macro_export]
macro_rules! transport_conformance_tests {
    ($make:expr) => {
        $crate::transport_conformance_tests!(@each $make;
            queue_keeps_order, latest_returns_newest_once, full_queue_drops_oldest,
            late_latest_joiner_sees_last_value, late_queue_joiner_sees_only_new,
            fan_out_reaches_every_subscriber, type_mismatch_is_refused, bad_requests_are_refused,
            publishing_alone_succeeds, subscribers_are_woken, blobs_arrive_whole,
            concurrent_reads_are_whole_and_ordered, in_place_reads_keep_the_contract);
    };
    (@each $make:expr; $($check:ident),*) => {
        $(
            #[test]
            fn $check() {
                let transport = $make;
                $crate::transport::conformance::$check(&transport);
            }
        )*
    };
}
