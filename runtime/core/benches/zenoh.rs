//! Across hosts: the runtime's zenoh transport next to raw zenoh, measured in the same run
//! (this machine is shared and noisy: read the ratios).
//!
//! Run: `cargo bench -p runtime-core --bench zenoh` (add `-- --quick` for a short run).
//!
//! Every case joins two zenoh sessions in two processes over TCP on 127.0.0.1 (this process
//! listens on a free port, an echo or sink process, which this binary starts as itself,
//! connects; no scouting), so the two sessions never share zenoh's threads.
//!
//! - **One-way latency**: ping-pong, half the round trip, for payloads from 64 B to 4 MiB
//!   (fixed messages up to 64 KiB, blobs above). "Ours" is [`Zenoh`]: publisher and queue
//!   subscriber, the receiver polled with `try_recv_with` (reading in place) in a spin loop. "Raw" is plain zenoh with
//!   the same settings (fixed: `express`, priority `DataHigh`, congestion `Block`; blobs:
//!   priority `Data`, `Block`), the same encoding, the same payload bytes and a 17-byte
//!   attachment; its subscriber callback pushes the sequence number read in place (fixed) or
//!   the payload handle (blobs) into a lock-free queue the measuring thread spins on. The
//!   runtime's receiver also checks the sample and passes it through an in-process topic to the
//!   input, which reads it in place; the echoes send a fresh payload (fixed) or forward what
//!   they got (blobs) on both sides, and both sides look at a blob's first byte where it lies.
//! - **Throughput**: a burst of fixed messages, sent back to back, into a queue(1024)
//!   subscriber in a sink process that counts them (rate between the first and the last it
//!   received, and how many of the burst it got; congestion `Block` makes the publisher wait
//!   for the network, but a reader slower than the network still loses the oldest).
//!
//! The measuring process is pinned to CPU 0 and the echo processes to CPU 1 (zenoh's threads
//! inherit the pin of their process).

mod common;

use common::*;
use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use runtime_core::Message;
use runtime_core::message::{BLOB_TYPE_NAME, Blob};
use runtime_core::transport::zenoh::{Attachment, Zenoh, encoding, key_expr};
use runtime_core::transport::zenoh_config::SessionConfig;
use runtime_core::transport::{InputMode, TopicKey, Transport};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;

const ROLE: &str = "RT_ZENOH_BENCH_ROLE";
/// Queue depth of the ping-pong subscribers (one message is in flight; a queue input holds
/// `depth` messages in place, so 1024 × 64 KiB would be a 64 MiB ring of cold memory).
const DEPTH: usize = 16;

fn spawn(role: &str, args: &[String], piped: bool) -> Child {
    let stdout = if piped {
        Stdio::piped()
    } else {
        Stdio::inherit()
    };
    Command::new(std::env::current_exe().expect("bench exe"))
        .env(ROLE, role)
        .args(args)
        .stdout(stdout)
        .spawn()
        .expect("start the echo process")
}

fn reap(mut child: Child) {
    let _ = child.wait();
}

// ---- sessions --------------------------------------------------------------------------------

/// A free TCP endpoint on loopback (bound, then released).
fn endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    format!("tcp/127.0.0.1:{port}")
}

/// A peer that listens on `endpoint` (the measuring side) or connects to it (echo, sink).
fn config(endpoint: &str, listen: bool) -> zenoh::Config {
    let e = vec![endpoint.to_owned()];
    let c = if listen {
        SessionConfig::peer(e, vec![])
    } else {
        SessionConfig::peer(vec![], e)
    };
    c.build().expect("zenoh config")
}

fn open(endpoint: &str, listen: bool) -> zenoh::Session {
    zenoh::open(config(endpoint, listen))
        .wait()
        .expect("zenoh session")
}

fn ours(endpoint: &str, listen: bool) -> Zenoh {
    Zenoh::open(config(endpoint, listen)).expect("zenoh transport")
}

/// Waits until `session` is linked to the other process.
fn wait_peer(session: &zenoh::Session) {
    let deadline = Instant::now() + PATIENCE;
    while session.info().peers_zid().wait().next().is_none() {
        assert!(Instant::now() < deadline, "the sessions never met");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits until `publ` routes to a subscriber in the other process.
fn wait_matching(publ: &Publisher<'_>) {
    let deadline = Instant::now() + PATIENCE;
    while !publ.matching_status().wait().expect("matching").matching() {
        assert!(Instant::now() < deadline, "the subscriber never showed up");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn wait_routed(t: &Zenoh) {
    t.wait_routed(PATIENCE)
        .expect("the subscriber never showed up");
}

// ---- raw zenoh -------------------------------------------------------------------------------

/// A raw publisher with the settings the runtime uses for `type_name` (fixed or blob).
fn raw_publisher(s: &zenoh::Session, key: &TopicKey, type_name: &str) -> Publisher<'static> {
    let b = s
        .declare_publisher(key_expr(key))
        .encoding(encoding(type_name))
        .congestion_control(CongestionControl::Block);
    let b = if type_name == BLOB_TYPE_NAME {
        b.priority(Priority::Data)
    } else {
        b.priority(Priority::DataHigh).express(true)
    };
    b.wait().expect("raw publisher")
}

/// Puts `payload` with an attachment of the runtime's size (publisher id, seq, flags).
fn raw_put(publ: &Publisher<'_>, payload: ZBytes, seq: u64) {
    let att = Attachment {
        publisher: 0x5eed,
        seq,
        replay: false,
    };
    publ.put(payload)
        .attachment(att.to_bytes().to_vec())
        .wait()
        .expect("raw put");
}

/// A raw subscriber whose callback pushes `pick(sample)` into a queue of `depth`.
fn raw_subscriber<T: Send + 'static>(
    s: &zenoh::Session,
    key: &TopicKey,
    depth: usize,
    pick: fn(&Sample) -> T,
) -> (Subscriber<()>, Arc<ArrayQueue<T>>) {
    let queue = Arc::new(ArrayQueue::new(depth));
    let q = Arc::clone(&queue);
    let sub = s
        .declare_subscriber(key_expr(key))
        .callback(move |sample: Sample| {
            q.force_push(pick(&sample));
        })
        .wait()
        .expect("raw subscriber");
    (sub, queue)
}

/// The header's sequence number, read in place (bytes 8..16 of the payload).
fn seq_of(sample: &Sample) -> u64 {
    let mut head = [0u8; 16];
    match sample.payload().reader().read_exact(&mut head) {
        Ok(()) => u64::from_le_bytes(head[8..].try_into().expect("8 bytes")),
        Err(_) => 0,
    }
}

fn first_byte(sample: &Sample) -> u8 {
    let mut b = [0u8; 1];
    let _ = sample.payload().reader().read_exact(&mut b);
    b[0]
}

/// The first byte of a blob, read where it lies (as the raw side reads it: joining a
/// fragmented blob into one slice would copy it all).
fn first_byte_of(blob: &Blob) -> Option<u8> {
    let mut first = None;
    blob.data.for_each_piece(&mut |piece| {
        if first.is_none() {
            first = piece.first().copied();
        }
    });
    first
}

fn payload_of(sample: &Sample) -> ZBytes {
    sample.payload().clone()
}

/// The sequence number of the next message, read in place (as `Input::recv` reads).
fn seq_in_place<M: Message>(rx: &mut dyn runtime_core::transport::Receiver<M>) -> Option<u64> {
    let mut seq = None;
    rx.try_recv_with(&mut |m| seq = Some(m.header().seq));
    seq
}

// ---- the echo process ------------------------------------------------------------------------

fn echo_ours<M: Message>(run: &str, endpoint: &str, count: u64) {
    let t = ours(endpoint, false);
    wait_peer(t.session());
    let mut rx = t
        .subscriber::<M>(&key(run, "ping"), InputMode::Queue(DEPTH), None)
        .expect("ping subscriber");
    let mut tx = t.publisher::<M>(&key(run, "pong")).expect("pong");
    wait_routed(&t);
    let mut reply = <M as bytemuck::Zeroable>::zeroed();
    for _ in 0..count {
        // Reads the ping where it lies and answers with a fresh message, as the raw echo does.
        reply.header_mut().seq = spin(|| seq_in_place(rx.as_mut()));
        tx.send(&reply).expect("pong");
    }
    std::thread::sleep(Duration::from_millis(100));
}

fn echo_raw<M: Message>(run: &str, endpoint: &str, count: u64) {
    let s = open(endpoint, false);
    wait_peer(&s);
    let (_sub, pings) = raw_subscriber(&s, &key(run, "ping"), DEPTH, seq_of);
    let publ = raw_publisher(&s, &key(run, "pong"), M::TYPE_NAME);
    wait_matching(&publ);
    let mut reply = <M as bytemuck::Zeroable>::zeroed();
    for _ in 0..count {
        let seq = spin(|| pings.pop());
        reply.header_mut().seq = seq;
        raw_put(&publ, ZBytes::from(reply.as_bytes()), seq);
    }
    std::thread::sleep(Duration::from_millis(100));
}

fn echo_blob_ours(run: &str, endpoint: &str, count: u64) {
    let t = ours(endpoint, false);
    wait_peer(t.session());
    let mut rx = t
        .blob_subscriber(&key(run, "ping"), InputMode::Queue(8), None)
        .expect("blob subscriber");
    let mut tx = t.blob_publisher(&key(run, "pong")).expect("blob pong");
    wait_routed(&t);
    for _ in 0..count {
        let b = spin(|| rx.try_recv());
        tx.send(&b).expect("pong");
    }
    std::thread::sleep(Duration::from_millis(100));
}

fn echo_blob_raw(run: &str, endpoint: &str, count: u64) {
    let s = open(endpoint, false);
    wait_peer(&s);
    let (_sub, pings) = raw_subscriber(&s, &key(run, "ping"), 8, payload_of);
    let publ = raw_publisher(&s, &key(run, "pong"), BLOB_TYPE_NAME);
    wait_matching(&publ);
    for n in 0..count {
        let payload = spin(|| pings.pop());
        raw_put(&publ, payload, n + 1);
    }
    std::thread::sleep(Duration::from_millis(100));
}

fn echo_main(role: &str, args: &[String]) {
    let (run, endpoint) = (&args[0], &args[1]);
    let count = args[2].parse().expect("count");
    match role {
        "ours-64" => echo_ours::<P64>(run, endpoint, count),
        "ours-1k" => echo_ours::<P1K>(run, endpoint, count),
        "ours-16k" => echo_ours::<P16K>(run, endpoint, count),
        "ours-64k" => echo_ours::<P64K>(run, endpoint, count),
        "raw-64" => echo_raw::<P64>(run, endpoint, count),
        "raw-1k" => echo_raw::<P1K>(run, endpoint, count),
        "raw-16k" => echo_raw::<P16K>(run, endpoint, count),
        "raw-64k" => echo_raw::<P64K>(run, endpoint, count),
        "ours-blob" => echo_blob_ours(run, endpoint, count),
        "raw-blob" => echo_blob_raw(run, endpoint, count),
        "sink-ours-64" => sink_ours::<P64>(run, endpoint, count),
        "sink-ours-1k" => sink_ours::<P1K>(run, endpoint, count),
        "sink-raw-64" => sink_raw(run, endpoint, count),
        "sink-raw-1k" => sink_raw(run, endpoint, count),
        other => panic!("unknown role {other}"),
    }
}

// ---- throughput: a burst into a sink process -------------------------------------------------

/// The sink reports on its stdout: `<received> <ns from first to last>`.
fn report(got: u64, ns: u64) {
    println!("{got} {ns}");
}

fn sink_ours<M: Message>(run: &str, endpoint: &str, count: u64) {
    let t = ours(endpoint, false);
    wait_peer(t.session());
    let mut rx = t
        .subscriber::<M>(&key(run, "ping"), InputMode::Queue(1024), None)
        .expect("sink subscriber");
    let (got, ns) = count_burst(|| rx.try_recv().map(|m| m.header().seq), count);
    report(got, ns);
}

fn sink_raw(run: &str, endpoint: &str, count: u64) {
    let s = open(endpoint, false);
    wait_peer(&s);
    let (_sub, queue) = raw_subscriber(&s, &key(run, "ping"), 1024, seq_of);
    let (got, ns) = count_burst(|| queue.pop(), count);
    report(got, ns);
}

/// Reads the sink's report; returns (received, messages/s).
fn sink_result(child: Child) -> (u64, f64) {
    let out = child.wait_with_output().expect("sink output");
    let text = String::from_utf8_lossy(&out.stdout);
    let mut words = text.split_whitespace().map(|w| w.parse::<u64>());
    let (Some(Ok(got)), Some(Ok(ns))) = (words.next(), words.next()) else {
        panic!("the sink reported {text:?}");
    };
    (got, got as f64 / (ns.max(1) as f64 * 1e-9))
}

/// Sends `count` messages back to back into a sink; returns (received, messages/s).
fn burst_ours<M: Message>(role: &str, count: u64) -> (u64, f64) {
    let (run, endpoint) = (run_name(role), endpoint());
    let t = ours(&endpoint, true);
    let mut tx = t.publisher::<M>(&key(&run, "ping")).expect("ping");
    let child = spawn(role, &[run, endpoint, count.to_string()], true);
    wait_routed(&t);
    std::thread::sleep(Duration::from_millis(200));
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    for n in 1..=count {
        m.header_mut().seq = n;
        tx.send(&m).expect("send");
    }
    sink_result(child)
}

fn burst_raw<M: Message>(role: &str, count: u64) -> (u64, f64) {
    let (run, endpoint) = (run_name(role), endpoint());
    let s = open(&endpoint, true);
    let publ = raw_publisher(&s, &key(&run, "ping"), M::TYPE_NAME);
    let child = spawn(role, &[run, endpoint, count.to_string()], true);
    wait_matching(&publ);
    std::thread::sleep(Duration::from_millis(200));
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    for n in 1..=count {
        m.header_mut().seq = n;
        raw_put(&publ, ZBytes::from(m.as_bytes()), n);
    }
    sink_result(child)
}

fn throughput<M: Message>(label: &str, role: &str, count: u64) {
    if !selected(&format!("throughput {label}")) {
        return;
    }
    let (og, ours) = burst_ours::<M>(&format!("sink-ours-{role}"), count);
    let (rg, raw) = burst_raw::<M>(&format!("sink-raw-{role}"), count);
    throughput_row(label, size_of::<M>(), count, (og, ours), (rg, raw));
}

// ---- the measuring process -------------------------------------------------------------------

fn run_name(what: &str) -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    format!("zbench-{}-{what}-{n}", std::process::id())
}

/// One-way latencies (µs) of `rounds` ping-pongs through the runtime.
fn ping_ours<M: Message>(role: &str, rounds: u64) -> Vec<f64> {
    let (run, endpoint) = (run_name(role), endpoint());
    let t = ours(&endpoint, true);
    let mut tx = t.publisher::<M>(&key(&run, "ping")).expect("ping");
    let mut rx = t
        .subscriber::<M>(&key(&run, "pong"), InputMode::Queue(DEPTH), None)
        .expect("pong subscriber");
    let warm = 200;
    let child = spawn(role, &[run, endpoint, (rounds + warm).to_string()], false);
    wait_routed(&t);
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    let mut out = Vec::with_capacity(rounds as usize);
    for n in 0..rounds + warm {
        m.header_mut().seq = n + 1;
        let t0 = Instant::now();
        tx.send(&m).expect("ping");
        // Looks at the message where it lands, as an input does (`try_recv_with`).
        spin(|| (seq_in_place(rx.as_mut())? == n + 1).then_some(()));
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(child);
    out
}

fn ping_raw<M: Message>(role: &str, rounds: u64) -> Vec<f64> {
    let (run, endpoint) = (run_name(role), endpoint());
    let s = open(&endpoint, true);
    let publ = raw_publisher(&s, &key(&run, "ping"), M::TYPE_NAME);
    let (_sub, pongs) = raw_subscriber(&s, &key(&run, "pong"), DEPTH, seq_of);
    let warm = 200;
    let child = spawn(role, &[run, endpoint, (rounds + warm).to_string()], false);
    wait_matching(&publ);
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    let mut out = Vec::with_capacity(rounds as usize);
    for n in 0..rounds + warm {
        m.header_mut().seq = n + 1;
        let t0 = Instant::now();
        raw_put(&publ, ZBytes::from(m.as_bytes()), n + 1);
        spin(|| pongs.pop().filter(|&seq| seq == n + 1));
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(child);
    out
}

fn ping_blob_ours(len: usize, rounds: u64) -> Vec<f64> {
    let (run, endpoint) = (run_name(&format!("blob-ours-{len}")), endpoint());
    let t = ours(&endpoint, true);
    let mut tx = t.blob_publisher(&key(&run, "ping")).expect("ping");
    let mut rx = t
        .blob_subscriber(&key(&run, "pong"), InputMode::Queue(8), None)
        .expect("pong");
    let warm = 10;
    let args = [run, endpoint, (rounds + warm).to_string()];
    let child = spawn("ours-blob", &args, false);
    wait_routed(&t);
    let mut data = vec![0u8; len];
    let mut out = Vec::new();
    for n in 0..rounds + warm {
        data[0] = n as u8;
        let blob = Blob::new("bench/bytes", data.clone());
        let t0 = Instant::now();
        tx.send(&blob).expect("send");
        spin(|| rx.try_recv().filter(|b| first_byte_of(b) == Some(n as u8)));
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(child);
    out
}

fn ping_blob_raw(len: usize, rounds: u64) -> Vec<f64> {
    let (run, endpoint) = (run_name(&format!("blob-raw-{len}")), endpoint());
    let s = open(&endpoint, true);
    let publ = raw_publisher(&s, &key(&run, "ping"), BLOB_TYPE_NAME);
    let (_sub, pongs) = raw_subscriber(&s, &key(&run, "pong"), 8, first_byte);
    let warm = 10;
    let args = [run, endpoint, (rounds + warm).to_string()];
    let child = spawn("raw-blob", &args, false);
    wait_matching(&publ);
    let mut data = vec![0u8; len];
    let mut out = Vec::new();
    for n in 0..rounds + warm {
        data[0] = n as u8;
        let payload = ZBytes::from(data.clone());
        let t0 = Instant::now();
        raw_put(&publ, payload, n + 1);
        spin(|| pongs.pop().filter(|&b| b == n as u8));
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(child);
    out
}

/// Alternates the two sides in three parts, so that drift on a shared machine hits both alike.
fn fixed<M: Message>(label: &str, role: &str, rounds: u64) {
    if !selected(label) {
        return;
    }
    let (mut ours, mut raw) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        ours.extend(ping_ours::<M>(&format!("ours-{role}"), rounds / 3));
        raw.extend(ping_raw::<M>(&format!("raw-{role}"), rounds / 3));
    }
    latency_row(&format!("{label} ({} B)", size_of::<M>()), ours, raw);
}

fn blob(len: usize, rounds: u64) {
    let name = if len >= 1 << 20 {
        format!("blob {} MiB", len >> 20)
    } else {
        format!("blob {} KiB", len >> 10)
    };
    if !selected(&name) {
        return;
    }
    let (mut ours, mut raw) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        ours.extend(ping_blob_ours(len, rounds / 3));
        raw.extend(ping_blob_raw(len, rounds / 3));
    }
    latency_row(&name, ours, raw);
}

fn main() {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if let Ok(role) = std::env::var(ROLE) {
        pin(1 % cpus);
        let args: Vec<String> = std::env::args().skip(1).collect();
        echo_main(&role, &args);
        return;
    }
    pin(0);
    let quick = std::env::args().any(|a| a == "--quick");
    let rounds = if quick { 1_500 } else { 15_000 };
    println!("one-way latency across processes over TCP loopback, µs (half a ping-pong)\n");
    println!("{LATENCY_HEADER}");
    fixed::<P64>("64 B", "64", rounds);
    fixed::<P1K>("1 KiB", "1k", rounds);
    fixed::<P16K>("16 KiB", "16k", rounds);
    fixed::<P64K>("64 KiB", "64k", rounds / 2);
    for len in [256 << 10, 1 << 20, 4 << 20] {
        blob(len, if quick { 60 } else { 300 });
    }
    println!(
        "\nthroughput: a burst of messages into a queue(1024) subscriber in another process\n"
    );
    println!(
        "| payload  | ours msg/s | ours MB/s | ours got | raw msg/s | raw MB/s | raw got | ratio |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let burst = if quick { 5_000 } else { 20_000 };
    throughput::<P64>("64 B", "64", burst);
    throughput::<P1K>("1 KiB", "1k", burst);
}
