//! Tests of the zenoh transport: the conformance suite between two sessions joined over TCP on
//! loopback, plus what is particular to zenoh.

use super::*;
use crate::transport::conformance::{recv_within, unique_key};
use crate::transport::zenoh_config::SessionConfig;

/// A free TCP port on loopback (bound, then released).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn open(config: SessionConfig) -> zenoh::Session {
    zenoh::open(config.build().expect("config"))
        .wait()
        .expect("zenoh session")
}

/// Two sessions, one listening and one connecting, joined before this returns.
pub(crate) fn session_pair() -> (zenoh::Session, zenoh::Session) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let a = open(SessionConfig::peer(vec![endpoint.clone()], vec![]));
    let b = open(SessionConfig::peer(vec![], vec![endpoint]));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while b.info().peers_zid().wait().next().is_none() {
        assert!(std::time::Instant::now() < deadline, "sessions never met");
        std::thread::sleep(Duration::from_millis(5));
    }
    (a, b)
}

/// Waits until `session` routes publications on `key` to a subscriber somewhere.
fn wait_until_routed(session: &zenoh::Session, key: &TopicKey) {
    let probe = session
        .declare_publisher(key_expr(key))
        .wait()
        .expect("probe");
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while !probe.matching_status().wait().expect("matching").matching() {
        assert!(
            std::time::Instant::now() < deadline,
            "subscriber never seen"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Publishes on one session and subscribes on the other: every message crosses TCP.
fn loopback() -> Zenoh {
    let (a, b) = session_pair();
    Zenoh::from_sessions(a, b, None)
}

mod conformance_tests {
    crate::transport_conformance_tests!(super::loopback());
}

#[test]
fn attachment_round_trips_and_refuses_garbage() {
    let att = Attachment {
        publisher: 0x0123_4567_89ab_cdef,
        seq: 42,
        replay: true,
    };
    assert_eq!(Attachment::from_bytes(&att.to_bytes()), Some(att));
    assert_eq!(Attachment::from_bytes(&[0; 16]), None);
    let mut bad = att.to_bytes();
    bad[16] = 7;
    assert_eq!(Attachment::from_bytes(&bad), None);
}

#[test]
fn foreign_samples_are_counted_not_delivered() {
    use crate::message::Vector3;
    let (a, b) = session_pair();
    let t = Zenoh::from_sessions(b.clone(), b, None);
    let key = unique_key("foreign");
    let mut rx = t
        .subscriber::<Vector3>(&key, InputMode::Queue(8), None)
        .expect("subscriber");
    wait_until_routed(&a, &key);
    let raw = a.declare_publisher(key_expr(&key)).wait().expect("raw");
    let good = Attachment {
        publisher: 1,
        seq: 1,
        replay: false,
    };
    // Wrong encoding, no attachment, wrong length: each refused and counted.
    raw.put(vec![0u8; std::mem::size_of::<Vector3>()])
        .attachment(good.to_bytes().to_vec())
        .wait()
        .expect("put");
    raw.put(vec![0u8; std::mem::size_of::<Vector3>()])
        .encoding(encoding("rt.Vector3"))
        .wait()
        .expect("put");
    raw.put(vec![0u8; 3])
        .encoding(encoding("rt.Vector3"))
        .attachment(good.to_bytes().to_vec())
        .wait()
        .expect("put");
    let mut v = Vector3::default();
    v.header.seq = 9;
    raw.put(crate::message::Message::as_bytes(&v).to_vec())
        .encoding(encoding("rt.Vector3"))
        .attachment(good.to_bytes().to_vec())
        .wait()
        .expect("put");
    assert_eq!(recv_within(rx.as_mut()).map(|m| m.header.seq), Some(9));
    assert_eq!(t.rejected(), 3, "three bad samples");
    assert_eq!(rx.try_recv(), None);
}

#[test]
fn a_publisher_of_another_type_on_the_network_is_refused() {
    use crate::message::{Scalar, Vector3};
    let (a, b) = session_pair();
    let pubs = Zenoh::from_sessions(a.clone(), a, None);
    let key = unique_key("net-types");
    let _tx = pubs.publisher::<Vector3>(&key).expect("publisher");
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        // A fresh transport each time: a process joins a topic once.
        let subs = Zenoh::from_sessions(b.clone(), b.clone(), None);
        match subs.subscriber::<Scalar>(&key, InputMode::Latest, None) {
            Err(TransportError::Backend { source, .. }) => {
                assert!(source.to_string().contains("rt.Vector3"), "{source}");
                break;
            }
            Err(other) => panic!("unexpected error {other}"),
            // The publisher's declaration may not have reached the other session yet.
            Ok(_) if std::time::Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Ok(_) => panic!("a subscriber of another type was accepted"),
        }
    }
}

#[test]
fn a_restarted_publisher_is_followed() {
    use crate::message::Scalar;
    let (a, b) = session_pair();
    let pubs = Zenoh::from_sessions(a.clone(), a.clone(), None);
    let subs = Zenoh::from_sessions(b.clone(), b, None);
    let key = unique_key("restart");
    let mut rx = subs
        .subscriber::<Scalar>(&key, InputMode::Queue(64), None)
        .expect("subscriber");
    wait_until_routed(&a, &key);
    for round in 0..2 {
        let mut tx = pubs.publisher::<Scalar>(&key).expect("publisher");
        for n in 1..=5u64 {
            let mut m = Scalar::default();
            m.header.seq = n + 10 * round;
            tx.send(&m).expect("send");
        }
        for n in 1..=5u64 {
            let got = recv_within(rx.as_mut()).map(|m| m.header.seq);
            assert_eq!(got, Some(n + 10 * round), "round {round}");
        }
    }
    assert_eq!(rx.dropped(), 0);
}

#[test]
fn a_received_blob_is_joined_once_into_a_recycled_buffer() {
    // A size no other test uses, so that the pooled buffer is this test's own.
    let len = (3 << 20) + 4099;
    // In pieces, as a fragmented sample arrives.
    let payload = |fill: u8| {
        let mut writer = ZBytes::writer();
        writer.append(ZBytes::from(b"test/bytes\0".to_vec()));
        writer.append(ZBytes::from(vec![fill; 1000]));
        writer.append(ZBytes::from(vec![fill; len - 1000]));
        writer.finish()
    };
    let graveyard = Graveyard::default();
    let first = decode_blob(&payload(1), &graveyard).expect("a blob");
    assert_eq!(&*first.format, "test/bytes");
    assert_eq!(first.data.len(), len);
    let mut pieces = Vec::new();
    first.data.for_each_piece(&mut |p| pieces.push(p.len()));
    assert_eq!(pieces, [1000, len - 1000], "not shown where it lies");
    assert!(first.data.iter().all(|&b| b == 1));
    let address = first.data.as_ptr();
    assert_eq!(first.data.as_ptr(), address, "joined twice");
    drop(first);
    let second = decode_blob(&payload(2), &graveyard).expect("a blob");
    assert!(second.data.len() == len && second.data.iter().all(|&b| b == 2));
    assert_eq!(second.data.as_ptr(), address, "the buffer was not reused");
    // Blobs too large for the pool are still whole.
    let big = RECYCLED_MAX_BYTES + 1;
    let mut writer = ZBytes::writer();
    writer.append(ZBytes::from(b"x\0".to_vec()));
    writer.append(ZBytes::from(vec![7u8; 10]));
    writer.append(ZBytes::from(vec![7u8; big - 10]));
    let blob = decode_blob(&writer.finish(), &graveyard).expect("a large blob");
    assert!(blob.data.len() == big && blob.data.iter().all(|&b| b == 7));
}

#[test]
fn a_received_blob_is_read_in_place_and_forwarded_as_it_came() {
    let graveyard = Graveyard::default();
    let mut bytes = b"weights\0".to_vec();
    bytes.extend(0..200u8);
    let sample = ZBytes::from(bytes);
    let at = sample.slices().next().expect("a piece").as_ptr();
    let blob = decode_blob(&sample, &graveyard).expect("a blob");
    // One piece: read where it lies, after the format.
    assert_eq!(blob.data.as_ptr(), at.wrapping_add(8));
    assert_eq!(blob.data[..], (0..200u8).collect::<Vec<_>>()[..]);
    // Sent on unchanged: the same sample, not a copy.
    let again = blob_payload(&blob);
    assert_eq!(again.slices().next().expect("a piece").as_ptr(), at);
    // With another format it is a new sample with the same data.
    let renamed = Blob::new("other", blob.data.clone());
    let other = decode_blob(&blob_payload(&renamed), &graveyard).expect("a blob");
    assert_eq!((&*other.format, &other.data[..]), ("other", &blob.data[..]));
    // Garbage is refused: no zero byte within 256 bytes.
    assert!(decode_blob(&ZBytes::from(vec![b'a'; 300]), &graveyard).is_none());
    assert!(decode_blob(&ZBytes::from(vec![0xff, 0xfe, 0]), &graveyard).is_none());
}

crate::message! {
    /// A message larger than one zenoh batch, so that it arrives in fragments.
    pub struct Wide = "test.Wide" {
        pub header: crate::Header,
        pub words: [[[u64; 32]; 32]; 9],
    }
}

#[test]
fn a_hub_input_reads_a_message_in_place_and_its_buffer_is_recycled() {
    let local = InProcess::new();
    let key = unique_key("wide");
    let graveyard: Arc<Graveyard> = Arc::default();
    let mut feed = local
        .shared_publisher::<Arrived>(&key, Wide::TYPE_NAME)
        .expect("feed");
    let rx = local
        .shared_subscriber::<Arrived>(&key, Wide::TYPE_NAME, InputMode::Queue(4), None)
        .expect("input");
    let gaps = Arc::new(AtomicU64::new(0));
    let rx = HubReceiver::new(rx, gaps, InputMode::Queue(4));
    let mut rx = MessageHubReceiver::<Wide>::new(rx, Arc::clone(&graveyard));
    let mut message = Wide::default();
    for (i, w) in message.words.iter_mut().flatten().flatten().enumerate() {
        *w = i as u64 * 3 + 1;
    }
    let bytes = bytemuck::bytes_of(&message);
    // Three pieces at odd offsets, as a fragmented sample arrives.
    let mut writer = ZBytes::writer();
    for part in [&bytes[..1001], &bytes[1001..40_003], &bytes[40_003..]] {
        writer.append(ZBytes::from(part.to_vec()));
    }
    let pieces = writer.finish();
    assert_eq!(pieces.slices().count(), 3);
    let arrived = arrive::<Wide>(&pieces, &graveyard).expect("the right length");
    let at = bytemuck::cast_slice::<u64, u8>(&arrived.0).as_ptr();
    feed.send(&arrived).expect("fed");
    drop(arrived);
    let mut seen = None;
    assert!(rx.try_recv_with(&mut |m| {
        seen = Some((std::ptr::from_ref(m).cast::<u8>(), m.words));
    }));
    let (read_at, words) = seen.expect("read");
    assert_eq!(read_at, at, "not read where it arrived");
    assert_eq!(words, message.words);
    // The read message waits for the receive thread; once the next one has taken its place
    // in the latest slot, its buffer is kept for the one after.
    assert_eq!(graveyard.counts(), (1, 0));
    let next = arrive::<Wide>(&pieces, &graveyard).expect("the right length");
    feed.send(&next).expect("fed");
    drop(next);
    graveyard.release();
    assert_eq!(graveyard.counts(), (0, 1));
    assert_eq!(rx.try_recv().map(|m| m.words), Some(message.words));
    let again = arrive::<Wide>(&pieces, &graveyard).expect("the right length");
    assert_eq!(
        bytemuck::cast_slice::<u64, u8>(&again.0).as_ptr(),
        at,
        "not recycled"
    );
    // The wrong length never becomes a message.
    assert!(arrive::<Wide>(&ZBytes::from(vec![0u8; 100]), &graveyard).is_none());
}
