//! Across processes on one host: the runtime's iceoryx2 transport next to raw iceoryx2, measured
//! in the same run (this machine is shared and noisy: read the ratios).
//!
//! Run: `cargo bench -p runtime-core --bench shm` (add `-- --quick` for a short run).
//!
//! - **One-way latency**: ping-pong between this process and an echo process (which this
//!   binary starts as itself), half the round trip, for payloads from 64 B to 4 MB (fixed
//!   messages up to 64 KB, blobs above). Both sides poll; both echoes forward the payload they
//!   received, written into a freshly loaned sample; both read received fixed messages where
//!   they lie (`try_recv_with` on the runtime's side; an actor's input then copies the message
//!   once into the value it holds).
//! - **Throughput**: a burst of fixed messages, sent back to back, into a queue(1024) subscriber
//!   in a sink process that counts them (rate between the first and the last it received, and
//!   how many of the burst it got: the publisher never waits, so a slower reader loses some).
//! - **Fan-out**: one publisher, 1, 4 and 16 echo processes; the time until all have answered.
//!
//! The measuring process is pinned to CPU 0 and the echo processes to CPU 1.

mod common;

use common::*;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use runtime_core::Message;
use runtime_core::message::Blob;
use runtime_core::transport::shm::{Iceoryx2, TopicPlan};
use runtime_core::transport::{InputMode, Receiver, Transport};

const ROLE: &str = "RT_SHM_BENCH_ROLE";

fn transport(name: &str, subscribers: usize) -> Iceoryx2 {
    Iceoryx2::builder(name)
        .default_plan(TopicPlan {
            depth: 1024,
            subscribers: subscribers + 2,
        })
        .build()
        .expect("iceoryx2 transport")
}

fn spawn(role: &str, args: &[String]) -> Child {
    Command::new(std::env::current_exe().expect("bench exe"))
        .env(ROLE, role)
        .args(args)
        .spawn()
        .expect("start the echo process")
}

/// Raw iceoryx2 service for payload `M` (the same struct, the same settings).
fn raw_service<M: Message>(
    node: &Node<ipc::Service>,
    name: &str,
    subs: usize,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()> {
    node.service_builder(&name.try_into().expect("name"))
        .publish_subscribe::<M>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(1024)
        .max_subscribers(subs + 2)
        .max_publishers(1)
        .open_or_create()
        .expect("raw service")
}

fn raw_slices(
    node: &Node<ipc::Service>,
    name: &str,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()> {
    node.service_builder(&name.try_into().expect("name"))
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(16)
        .max_subscribers(4)
        .max_publishers(1)
        .open_or_create()
        .expect("raw slice service")
}

fn raw_node() -> Node<ipc::Service> {
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("raw node")
}

// ---- the echo process ---------------------------------------------------------------------

fn echo_ours<M: Message>(run: &str, id: &str, count: u64) {
    let t = transport(&format!("echo-{id}"), 16);
    let mut rx = t
        .subscriber::<M>(&key(run, "ping"), InputMode::Queue(1024), None)
        .expect("ping subscriber");
    let mut tx = t
        .publisher::<M>(&key(run, &format!("pong{id}")))
        .expect("pong");
    for _ in 0..count {
        // Forwards the message from where it lies in shared memory, like the raw echo.
        spin(|| {
            let mut sent = None;
            rx.try_recv_with(&mut |m| sent = Some(tx.send(m)));
            sent
        })
        .expect("pong");
    }
}

fn echo_raw<M: Message>(run: &str, id: &str, count: u64) {
    let node = raw_node();
    let ping = raw_service::<M>(&node, &format!("raw/{run}/ping"), 16);
    let pong = raw_service::<M>(&node, &format!("raw/{run}/pong{id}"), 16);
    let sub = ping
        .subscriber_builder()
        .buffer_size(1024)
        .create()
        .expect("sub");
    let publ = pong.publisher_builder().create().expect("pub");
    for _ in 0..count {
        // Forwards the message it got (read in place), as the runtime's echo forwards its own.
        let sample = spin(|| sub.receive().expect("receive"));
        publ.loan_uninit()
            .expect("loan")
            .write_payload(*sample.payload())
            .send()
            .expect("send");
    }
}

fn echo_blob_ours(run: &str, count: u64) {
    let t = transport("echo-blob", 16);
    let mut rx = t
        .blob_subscriber(&key(run, "ping"), InputMode::Queue(8), None)
        .expect("blob subscriber");
    let mut tx = t.blob_publisher(&key(run, "pong0")).expect("blob pong");
    for _ in 0..count {
        let b = spin(|| rx.try_recv());
        tx.send(&b).expect("pong");
    }
}

fn echo_blob_raw(run: &str, count: u64, len: usize) {
    let node = raw_node();
    let ping = raw_slices(&node, &format!("raw/{run}/ping"));
    let pong = raw_slices(&node, &format!("raw/{run}/pong0"));
    let sub = ping
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .expect("sub");
    let publ = pong
        .publisher_builder()
        .initial_max_slice_len(len)
        .create()
        .expect("pub");
    for _ in 0..count {
        // Forwards the payload it got, as the runtime's echo forwards its blob.
        let sample = spin(|| sub.receive().expect("receive"));
        publ.loan_slice_uninit(len)
            .expect("loan")
            .write_from_slice(sample.payload())
            .send()
            .expect("send");
    }
}

fn echo_main(role: &str, args: &[String]) {
    let (run, id, count) = (&args[0], &args[1], args[2].parse().expect("count"));
    match role {
        "ours-64" => echo_ours::<P64>(run, id, count),
        "ours-1k" => echo_ours::<P1K>(run, id, count),
        "ours-16k" => echo_ours::<P16K>(run, id, count),
        "ours-64k" => echo_ours::<P64K>(run, id, count),
        "raw-64" => echo_raw::<P64>(run, id, count),
        "raw-1k" => echo_raw::<P1K>(run, id, count),
        "raw-16k" => echo_raw::<P16K>(run, id, count),
        "raw-64k" => echo_raw::<P64K>(run, id, count),
        "ours-blob" => echo_blob_ours(run, count),
        "raw-blob" => echo_blob_raw(run, count, args[3].parse().expect("len")),
        "sink-ours-64" => sink_ours::<P64>(run, count),
        "sink-ours-1k" => sink_ours::<P1K>(run, count),
        "sink-ours-16k" => sink_ours::<P16K>(run, count),
        "sink-ours-64k" => sink_ours::<P64K>(run, count),
        "sink-raw-64" => sink_raw::<P64>(run, count),
        "sink-raw-1k" => sink_raw::<P1K>(run, count),
        "sink-raw-16k" => sink_raw::<P16K>(run, count),
        "sink-raw-64k" => sink_raw::<P64K>(run, count),
        other => panic!("unknown role {other}"),
    }
}

// ---- throughput: a burst into a sink process ----------------------------------------------

fn sink_ours<M: Message>(run: &str, count: u64) {
    let t = transport("sink-ours", 16);
    let mut rx = t
        .subscriber::<M>(&key(run, "ping"), InputMode::Queue(1024), None)
        .expect("sink subscriber");
    let mut tx = t.publisher::<P64>(&key(run, "pong0")).expect("reply");
    let (got, ns) = count_burst(
        || {
            let mut seq = None;
            rx.try_recv_with(&mut |m| seq = Some(m.header().seq));
            seq
        },
        count,
    );
    let mut reply = <P64 as bytemuck::Zeroable>::zeroed();
    reply.header.seq = 1;
    reply.data[0] = got;
    reply.data[1] = ns;
    tx.send(&reply).expect("reply");
    std::thread::sleep(Duration::from_millis(200));
}

fn sink_raw<M: Message>(run: &str, count: u64) {
    let node = raw_node();
    let sub = raw_service::<M>(&node, &format!("raw/{run}/ping"), 16)
        .subscriber_builder()
        .buffer_size(1024)
        .create()
        .expect("sub");
    let publ = raw_service::<P64>(&node, &format!("raw/{run}/pong0"), 16)
        .publisher_builder()
        .create()
        .expect("pub");
    let (got, ns) = count_burst(
        || {
            sub.receive()
                .expect("receive")
                .map(|s| s.payload().header().seq)
        },
        count,
    );
    let mut reply = <P64 as bytemuck::Zeroable>::zeroed();
    reply.header.seq = 1;
    reply.data[0] = got;
    reply.data[1] = ns;
    publ.loan_uninit()
        .expect("loan")
        .write_payload(reply)
        .send()
        .expect("send");
    std::thread::sleep(Duration::from_millis(200));
}

/// Sends `count` messages back to back into a sink; returns (received, messages/s).
fn burst_ours<M: Message>(role: &str, count: u64) -> (u64, f64) {
    let run = run_name(role);
    let t = transport("burst-ours", 16);
    let mut tx = t.publisher::<M>(&key(&run, "ping")).expect("ping");
    let mut rx = t
        .subscriber::<P64>(&key(&run, "pong0"), InputMode::Queue(4), None)
        .expect("reply");
    let child = spawn(role, &[run.clone(), "0".into(), count.to_string()]);
    std::thread::sleep(Duration::from_millis(300));
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    for n in 1..=count {
        m.header_mut().seq = n;
        tx.send(&m).expect("send");
    }
    let reply = spin(|| rx.try_recv());
    reap(vec![child]);
    (
        reply.data[0],
        reply.data[0] as f64 / (reply.data[1].max(1) as f64 * 1e-9),
    )
}

fn burst_raw<M: Message>(role: &str, count: u64) -> (u64, f64) {
    let run = run_name(role);
    let node = raw_node();
    let publ = raw_service::<M>(&node, &format!("raw/{run}/ping"), 16)
        .publisher_builder()
        .create()
        .expect("pub");
    let sub = raw_service::<P64>(&node, &format!("raw/{run}/pong0"), 16)
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .expect("sub");
    let child = spawn(role, &[run.clone(), "0".into(), count.to_string()]);
    std::thread::sleep(Duration::from_millis(300));
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    for n in 1..=count {
        m.header_mut().seq = n;
        publ.loan_uninit()
            .expect("loan")
            .write_payload(m)
            .send()
            .expect("send");
    }
    let reply = spin(|| sub.receive().expect("receive").map(|s| *s.payload()));
    reap(vec![child]);
    (
        reply.data[0],
        reply.data[0] as f64 / (reply.data[1].max(1) as f64 * 1e-9),
    )
}

fn throughput<M: Message>(label: &str, role: &str, count: u64) {
    if !selected(&format!("throughput {label}")) {
        return;
    }
    let (og, ours) = burst_ours::<M>(&format!("sink-ours-{role}"), count);
    let (rg, raw) = burst_raw::<M>(&format!("sink-raw-{role}"), count);
    throughput_row(label, size_of::<M>(), count, (og, ours), (rg, raw));
}

// ---- the measuring process -----------------------------------------------------------------

fn run_name(what: &str) -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    format!("shmbench-{}-{what}-{n}", std::process::id())
}

/// One-way latencies (µs) of `rounds` ping-pongs through the runtime, with `fan` echoes.
fn ping_ours<M: Message>(role: &str, rounds: u64, fan: usize) -> Vec<f64> {
    let run = run_name(&format!("{role}-{fan}"));
    let t = transport("ping-ours", 16);
    let mut tx = t.publisher::<M>(&key(&run, "ping")).expect("ping");
    let mut rxs: Vec<Box<dyn Receiver<M>>> = (0..fan)
        .map(|i| {
            t.subscriber::<M>(
                &key(&run, &format!("pong{i}")),
                InputMode::Queue(1024),
                None,
            )
            .expect("pong subscriber")
        })
        .collect();
    let warm = 200;
    let children: Vec<Child> = (0..fan)
        .map(|i| {
            spawn(
                role,
                &[run.clone(), i.to_string(), (rounds + warm).to_string()],
            )
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    let mut out = Vec::with_capacity(rounds as usize);
    for n in 0..rounds + warm {
        m.header_mut().seq = n + 1;
        let t0 = Instant::now();
        tx.send(&m).expect("ping");
        for rx in &mut rxs {
            // Reads the header where the message lies, like the raw side.
            spin(|| {
                let mut seq = 0;
                rx.try_recv_with(&mut |m| seq = m.header().seq);
                (seq == n + 1).then_some(())
            });
        }
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(children);
    out
}

fn ping_raw<M: Message>(role: &str, rounds: u64, fan: usize) -> Vec<f64> {
    let run = run_name(&format!("{role}-{fan}"));
    let node = raw_node();
    let ping = raw_service::<M>(&node, &format!("raw/{run}/ping"), 16);
    let publ = ping.publisher_builder().create().expect("pub");
    let subs: Vec<_> = (0..fan)
        .map(|i| {
            raw_service::<M>(&node, &format!("raw/{run}/pong{i}"), 16)
                .subscriber_builder()
                .buffer_size(1024)
                .create()
                .expect("sub")
        })
        .collect();
    let warm = 200;
    let children: Vec<Child> = (0..fan)
        .map(|i| {
            spawn(
                role,
                &[run.clone(), i.to_string(), (rounds + warm).to_string()],
            )
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut m = <M as bytemuck::Zeroable>::zeroed();
    let mut out = Vec::with_capacity(rounds as usize);
    for n in 0..rounds + warm {
        m.header_mut().seq = n + 1;
        let t0 = Instant::now();
        publ.loan_uninit()
            .expect("loan")
            .write_payload(m)
            .send()
            .expect("send");
        for sub in &subs {
            spin(|| {
                sub.receive()
                    .expect("receive")
                    .filter(|s| s.payload().header().seq == n + 1)
            });
        }
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(children);
    out
}

fn ping_blob_ours(len: usize, rounds: u64) -> Vec<f64> {
    let run = run_name(&format!("blob-ours-{len}"));
    let t = transport("ping-blob", 16);
    let mut tx = t.blob_publisher(&key(&run, "ping")).expect("ping");
    let mut rx = t
        .blob_subscriber(&key(&run, "pong0"), InputMode::Queue(8), None)
        .expect("pong");
    let warm = 10;
    let child = spawn(
        "ours-blob",
        &[run.clone(), "0".into(), (rounds + warm).to_string()],
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut data = vec![0u8; len];
    let mut out = Vec::new();
    for n in 0..rounds + warm {
        data[0] = n as u8;
        let blob = Blob::new("bench/bytes", data.clone());
        let t0 = Instant::now();
        tx.send(&blob).expect("send");
        spin(|| rx.try_recv().filter(|b| b.data[0] == n as u8));
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(vec![child]);
    out
}

fn ping_blob_raw(len: usize, rounds: u64) -> Vec<f64> {
    let run = run_name(&format!("blob-raw-{len}"));
    let node = raw_node();
    let publ = raw_slices(&node, &format!("raw/{run}/ping"))
        .publisher_builder()
        .initial_max_slice_len(len)
        .create()
        .expect("pub");
    let sub = raw_slices(&node, &format!("raw/{run}/pong0"))
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .expect("sub");
    let warm = 10;
    let child = spawn(
        "raw-blob",
        &[
            run.clone(),
            "0".into(),
            (rounds + warm).to_string(),
            len.to_string(),
        ],
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut data = vec![0u8; len];
    let mut out = Vec::new();
    for n in 0..rounds + warm {
        data[0] = n as u8;
        let t0 = Instant::now();
        publ.loan_slice_uninit(len)
            .expect("loan")
            .write_from_slice(&data)
            .send()
            .expect("send");
        spin(|| {
            sub.receive()
                .expect("receive")
                .filter(|s| s.payload()[0] == n as u8)
        });
        if n >= warm {
            out.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    reap(vec![child]);
    out
}

fn reap(children: Vec<Child>) {
    for mut c in children {
        let _ = c.wait();
    }
}

/// Alternates the two sides in three parts, so that drift on a shared machine hits both alike.
fn fixed<M: Message>(label: &str, role: &str, rounds: u64, fan: usize) {
    let name = format!("{label} ({} B), {fan} sub", size_of::<M>());
    if !selected(&name) {
        return;
    }
    let (mut ours, mut raw) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        ours.extend(ping_ours::<M>(&format!("ours-{role}"), rounds / 3, fan));
        raw.extend(ping_raw::<M>(&format!("raw-{role}"), rounds / 3, fan));
    }
    latency_row(&name, ours, raw);
}

fn main() {
    set_log_level(LogLevel::Error);
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if let Ok(role) = std::env::var(ROLE) {
        pin(1 % cpus);
        let args: Vec<String> = std::env::args().skip(1).collect();
        echo_main(&role, &args);
        return;
    }
    pin(0);
    let quick = std::env::args().any(|a| a == "--quick");
    let rounds = if quick { 2_000 } else { 20_000 };
    println!("one-way latency across processes, µs (half a ping-pong; both sides poll)\n");
    println!("{LATENCY_HEADER}");
    fixed::<P64>("64 B", "64", rounds, 1);
    fixed::<P1K>("1 KiB", "1k", rounds, 1);
    fixed::<P16K>("16 KiB", "16k", rounds, 1);
    fixed::<P64K>("64 KiB", "64k", rounds / 2, 1);
    for len in [1 << 20, 4 << 20] {
        let n = if quick { 50 } else { 300 };
        if !selected(&format!("blob {} MiB", len >> 20)) {
            continue;
        }
        let (mut ours, mut raw) = (Vec::new(), Vec::new());
        for _ in 0..3 {
            ours.extend(ping_blob_ours(len, n / 3));
            raw.extend(ping_blob_raw(len, n / 3));
        }
        latency_row(&format!("blob {} MiB, 1 sub", len >> 20), ours, raw);
    }
    println!(
        "\nthroughput: a burst of messages into a queue(1024) subscriber in another process\n"
    );
    println!(
        "| payload  | ours msg/s | ours MB/s | ours got | raw msg/s | raw MB/s | raw got | ratio |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let burst = if quick { 20_000 } else { 200_000 };
    throughput::<P64>("64 B", "64", burst);
    throughput::<P1K>("1 KiB", "1k", burst);
    throughput::<P16K>("16 KiB", "16k", burst / 4);
    throughput::<P64K>("64 KiB", "64k", burst / 10);
    println!("\nfan-out: time until every subscriber has answered, halved, µs\n");
    println!("{LATENCY_HEADER}");
    for fan in [1, 4, 16] {
        let n = (rounds / fan as u64).max(200);
        fixed::<P64>("64 B", "64", n, fan);
    }
}
