//! Core benchmarks: in-process message latency and executor per-tick overhead, each next to a
//! raw baseline measured in the same run (this machine is shared and noisy: read the ratios).
//!
//! Run: `cargo bench -p runtime-core --bench core` (add `-- --quick` for a short run).

use std::hint::black_box;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use runtime_core::exec::{RunOptions, sim, wall};
use runtime_core::message::{Belief, Scalar, Vector3};
use runtime_core::topology::parse_str;
use runtime_core::transport::inproc::InProcess;
use runtime_core::transport::{InputMode, TopicKey, Transport};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Message, Output, Params, PortSpec, Ports,
    Registry,
};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn row(name: &str, ours: f64, raw: f64, unit: &str, baseline: &str) {
    println!(
        "| {name:<44} | {ours:>10.1} {unit:<3} | {raw:>10.1} {unit:<3} | {:>6.2}× | {baseline} |",
        ours / raw
    );
}

/// Same thread: publish then receive, per message.
fn same_thread<M: Message>(iters: u64) {
    let t = InProcess::new();
    let key = TopicKey::new("bench", "a", "out");
    let mut tx = t.publisher::<M>(&key).expect("publisher");
    let mut q = t
        .subscriber::<M>(&key, InputMode::Queue(64), None)
        .expect("subscriber");
    let m = M::default_zeroed();
    let start = Instant::now();
    for _ in 0..iters {
        tx.send(black_box(&m)).expect("send");
        black_box(q.try_recv());
    }
    let ours = start.elapsed().as_nanos() as f64 / iters as f64;
    let raw_q = ArrayQueue::<M>::new(64);
    let start = Instant::now();
    for _ in 0..iters {
        let _ = raw_q.force_push(black_box(m));
        black_box(raw_q.pop());
    }
    let raw = start.elapsed().as_nanos() as f64 / iters as f64;
    row(
        &format!("queue publish+recv, {} B, same thread", size_of::<M>()),
        ours,
        raw,
        "ns",
        "crossbeam ArrayQueue",
    );

    drop(q);
    let mut latest = t
        .subscriber::<M>(&key, InputMode::Latest, None)
        .expect("subscriber");
    let start = Instant::now();
    for _ in 0..iters {
        tx.send(black_box(&m)).expect("send");
        black_box(latest.try_recv());
    }
    let ours = start.elapsed().as_nanos() as f64 / iters as f64;
    let slot = Mutex::new(m);
    let start = Instant::now();
    for _ in 0..iters {
        *slot.lock().expect("lock") = black_box(m);
        black_box(*slot.lock().expect("lock"));
    }
    let raw = start.elapsed().as_nanos() as f64 / iters as f64;
    row(
        &format!("latest publish+recv, {} B, same thread", size_of::<M>()),
        ours,
        raw,
        "ns",
        "std Mutex slot",
    );
}

trait Zeroed {
    fn default_zeroed() -> Self;
}
impl<M: Message> Zeroed for M {
    fn default_zeroed() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}

/// Two threads ping-pong (busy polling); one-way latency = round trip / 2.
fn cross_thread<M: Message>(rounds: usize) -> (f64, f64, f64, f64) {
    let t = InProcess::new();
    let (ping, pong) = (
        TopicKey::new("bench", "ping", "out"),
        TopicKey::new("bench", "pong", "out"),
    );
    let mut ping_tx = t.publisher::<M>(&ping).expect("pub");
    let mut pong_rx = t
        .subscriber::<M>(&pong, InputMode::Queue(4), None)
        .expect("sub");
    let mut ping_rx = t
        .subscriber::<M>(&ping, InputMode::Queue(4), None)
        .expect("sub");
    let mut pong_tx = t.publisher::<M>(&pong).expect("pub");
    let echo = std::thread::spawn(move || {
        for _ in 0..rounds {
            let m = loop {
                if let Some(m) = ping_rx.try_recv() {
                    break m;
                }
                std::hint::spin_loop();
            };
            pong_tx.send(&m).expect("send");
        }
    });
    let m = M::default_zeroed();
    let mut ours = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let t0 = Instant::now();
        ping_tx.send(&m).expect("send");
        while pong_rx.try_recv().is_none() {
            std::hint::spin_loop();
        }
        ours.push(t0.elapsed().as_nanos() as f64 / 2.0);
    }
    echo.join().expect("echo");

    let (a, b) = (
        Arc::new(ArrayQueue::<M>::new(4)),
        Arc::new(ArrayQueue::<M>::new(4)),
    );
    let (a2, b2) = (a.clone(), b.clone());
    let echo = std::thread::spawn(move || {
        for _ in 0..rounds {
            let m = loop {
                if let Some(m) = a2.pop() {
                    break m;
                }
                std::hint::spin_loop();
            };
            let _ = b2.force_push(m);
        }
    });
    let mut raw = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let t0 = Instant::now();
        let _ = a.force_push(m);
        while b.pop().is_none() {
            std::hint::spin_loop();
        }
        raw.push(t0.elapsed().as_nanos() as f64 / 2.0);
    }
    echo.join().expect("echo");
    for v in [&mut ours, &mut raw] {
        v.sort_by(f64::total_cmp);
    }
    (
        percentile(&ours, 0.5),
        percentile(&ours, 0.99),
        percentile(&raw, 0.5),
        percentile(&raw, 0.99),
    )
}

// A kind that publishes a Scalar each tick: the executor overhead plus one publication.
#[derive(serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct NoParams {}
impl Params for NoParams {}

struct Beat {
    out: Output<Scalar>,
}
impl Actor for Beat {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[PortSpec::output::<Scalar>("beat", "tick count")];
    fn build(_: NoParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            out: ports.output("beat")?,
        })
    }
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.out.publish(Scalar {
            value: ctx.ticks() as f64,
            ..Default::default()
        })?;
        Ok(())
    }
}

/// Records wake-up latency: now − the stamp of the message that woke it.
static LATENCIES: Mutex<Vec<u64>> = Mutex::new(Vec::new());

struct Listener {
    input: Input<Scalar>,
}
impl Actor for Listener {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[PortSpec::queue::<Scalar>("beat", 16, "beats")];
    fn build(_: NoParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            input: ports.input("beat")?,
        })
    }
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        while let Some(m) = self.input.recv() {
            let latency = ctx.now().as_nanos().saturating_sub(m.header.stamp_ns);
            if let Ok(mut l) = LATENCIES.lock() {
                l.push(latency);
            }
        }
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register::<Beat>("bench.beat", "publishes every tick")
        .register::<Listener>("bench.listener", "records wake latency");
    r
}

fn sim_overhead(actors: usize, seconds: u64) {
    let mut text = String::from("name: bench\nactors:\n");
    for i in 0..actors {
        text.push_str(&format!(
            "  beat{i}: {{ kind: bench.beat, rate_hz: 1000 }}\n"
        ));
    }
    let reg = registry();
    let topo = parse_str(&text, std::path::Path::new("bench.yaml"), &reg).expect("topology");
    let start = Instant::now();
    let report = sim::run(
        &topo,
        &reg,
        &RunOptions::for_duration(Duration::from_secs(seconds)),
    )
    .expect("run");
    let ticks: u64 = report.actors.iter().map(|a| a.ticks).sum();
    let ours = start.elapsed().as_nanos() as f64 / ticks as f64;
    // Raw: the same ticks called directly in a loop, with the same publication and hashing.
    let digest = Arc::new(runtime_core::trace::TraceDigest::new());
    let t = InProcess::with_tap(digest);
    let mut outs: Vec<_> = (0..actors)
        .map(|i| {
            t.publisher::<Scalar>(&TopicKey::new("raw", &format!("beat{i}"), "beat"))
                .expect("pub")
        })
        .collect();
    let start = Instant::now();
    let mut n = 0u64;
    for k in 0..ticks / actors as u64 {
        for out in &mut outs {
            out.send(&Scalar {
                value: k as f64,
                ..Default::default()
            })
            .expect("send");
            n += 1;
        }
    }
    let raw = start.elapsed().as_nanos() as f64 / n as f64;
    row(
        &format!("deterministic executor, {actors} actors @ 1 kHz, per tick"),
        ours,
        raw,
        "ns",
        "direct calls, same publish + digest",
    );
}

fn wall_wake_latency(seconds: f64) -> (f64, f64, f64, f64) {
    let reg = registry();
    let text = "name: wake\nactors:\n  beat: { kind: bench.beat, class: realtime, rate_hz: 1000 }\n  \
                listener: { kind: bench.listener, on: beat }\nconnections:\n  - beat.beat -> listener.beat\n";
    let topo = parse_str(text, std::path::Path::new("wake.yaml"), &reg).expect("topology");
    LATENCIES.lock().expect("lock").clear();
    wall::run(
        &topo,
        &reg,
        &RunOptions::for_duration(Duration::from_secs_f64(seconds)),
    )
    .expect("run");
    let mut ours: Vec<f64> = LATENCIES
        .lock()
        .expect("lock")
        .iter()
        .map(|&n| n as f64 / 1000.0)
        .collect();
    // Raw: a periodic thread stores a time stamp and unparks a parked thread, which reads it.
    let stamp = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let origin = Instant::now();
    let (s2, d2) = (stamp.clone(), done.clone());
    let listener = std::thread::spawn(move || {
        let mut lat = Vec::new();
        let mut seen = 0;
        while !d2.load(Ordering::Acquire) {
            std::thread::park_timeout(Duration::from_millis(20));
            let s = s2.load(Ordering::Acquire);
            if s != seen {
                seen = s;
                lat.push((origin.elapsed().as_nanos() as u64 - s) as f64 / 1000.0);
            }
        }
        lat
    });
    let mut deadline = Instant::now();
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < end {
        stamp.store(origin.elapsed().as_nanos() as u64, Ordering::Release);
        listener.thread().unpark();
        deadline += Duration::from_millis(1);
        if let Some(d) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    done.store(true, Ordering::Release);
    listener.thread().unpark();
    let mut raw = listener.join().expect("listener");
    for v in [&mut ours, &mut raw] {
        v.sort_by(f64::total_cmp);
    }
    (
        percentile(&ours, 0.5),
        percentile(&ours, 0.99),
        percentile(&raw, 0.5),
        percentile(&raw, 0.99),
    )
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let scale = if quick { 1 } else { 10 };
    println!("| measurement | runtime | baseline | ratio | baseline is |");
    println!("|---|---:|---:|---:|---|");
    same_thread::<Vector3>(200_000 * scale);
    same_thread::<Belief>(200_000 * scale);
    for (size, (p50, p99, r50, r99)) in [
        (
            size_of::<Vector3>(),
            cross_thread::<Vector3>(20_000 * scale as usize),
        ),
        (
            size_of::<Belief>(),
            cross_thread::<Belief>(20_000 * scale as usize),
        ),
    ] {
        row(
            &format!("one-way latency p50, {size} B, 2 threads"),
            p50,
            r50,
            "ns",
            "crossbeam ArrayQueue ping-pong",
        );
        row(
            &format!("one-way latency p99, {size} B, 2 threads"),
            p99,
            r99,
            "ns",
            "crossbeam ArrayQueue ping-pong",
        );
    }
    sim_overhead(1, 2 * scale);
    sim_overhead(10, scale);
    let (p50, p99, r50, r99) = wall_wake_latency(if quick { 1.0 } else { 5.0 });
    row(
        "wall executor: publish → event-driven tick, p50",
        p50,
        r50,
        "µs",
        "thread unpark of a parked thread",
    );
    row(
        "wall executor: publish → event-driven tick, p99",
        p99,
        r99,
        "µs",
        "thread unpark of a parked thread",
    );
}
