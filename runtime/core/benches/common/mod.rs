//! What the cross-process benches (`shm`, `zenoh`) share: payload types, percentiles, spinning
//! waits, burst counting, CPU pinning and the rows of their tables.

#![allow(dead_code)]

use std::time::{Duration, Instant};

use runtime_core::message::Header;
use runtime_core::transport::TopicKey;

runtime_core::message! {
    /// 64 bytes.
    pub struct P64 = "bench.P64" { pub header: Header, pub data: [u64; 5] }
}
runtime_core::message! {
    /// 1 KiB.
    pub struct P1K = "bench.P1K" { pub header: Header, pub data: [[u64; 25]; 5] }
}
runtime_core::message! {
    /// 16 KiB (plus the header).
    pub struct P16K = "bench.P16K" { pub header: Header, pub data: [[[u64; 32]; 32]; 2] }
}
runtime_core::message! {
    /// 64 KiB (plus the header).
    pub struct P64K = "bench.P64K" { pub header: Header, pub data: [[[u64; 32]; 32]; 8] }
}

/// How long any wait for the other process may take before the bench gives up.
pub const PATIENCE: Duration = Duration::from_secs(20);

pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

pub struct Stats {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
}

pub fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    Stats {
        p50: percentile(&v, 0.5),
        p99: percentile(&v, 0.99),
        p999: percentile(&v, 0.999),
    }
}

pub fn key(run: &str, port: &str) -> TopicKey {
    TopicKey::new(run, "bench", port)
}

/// Spins until `f` yields, yielding the CPU now and then; gives up after [`PATIENCE`].
pub fn spin<T>(mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + PATIENCE;
    let mut n = 0u32;
    loop {
        if let Some(v) = f() {
            return v;
        }
        n += 1;
        if n.is_multiple_of(64) {
            std::thread::yield_now();
            assert!(Instant::now() < deadline, "no answer within 20 s");
        }
    }
}

pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Counts what arrives until `last` arrives or nothing came for 300 ms; returns (received,
/// ns from the first to the last).
pub fn count_burst(mut next: impl FnMut() -> Option<u64>, last: u64) -> (u64, u64) {
    let (mut got, mut first, mut end) = (0u64, 0u64, 0u64);
    let mut idle = Instant::now();
    loop {
        match next() {
            Some(seq) => {
                let t = now_ns();
                if got == 0 {
                    first = t;
                }
                got += 1;
                end = t;
                idle = Instant::now();
                if seq == last {
                    break;
                }
            }
            None => {
                if got > 0 && idle.elapsed() > Duration::from_millis(300) {
                    break;
                }
                if got == 0 && idle.elapsed() > PATIENCE {
                    break;
                }
                std::hint::spin_loop();
            }
        }
    }
    (got, end.saturating_sub(first))
}

/// Pins the calling thread, and the threads it starts later (zenoh's among them), to `cpu`
/// where permitted, so that the two ends of a ping-pong do not share a core by chance: the same
/// for both sides of each comparison.
pub fn pin(cpu: usize) {
    // SAFETY: cpu_set_t is plain data; sched_setaffinity reads it for this thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set);
    }
}

/// The header of a latency table.
pub const LATENCY_HEADER: &str = "| payload                | ours p50 | ours p99 | ours p99.9 | raw p50 | raw p99 | raw p99.9 | p50 ratio |\n|---|---:|---:|---:|---:|---:|---:|---:|";

/// One row of a latency table: ours next to raw, and the ratio of the medians.
pub fn latency_row(name: &str, ours: Vec<f64>, raw: Vec<f64>) {
    let (o, r) = (stats(ours), stats(raw));
    println!(
        "| {name:<22} | {:>8.2} | {:>8.2} | {:>8.2} | {:>8.2} | {:>8.2} | {:>8.2} | {:>5.2}× |",
        o.p50,
        o.p99,
        o.p999,
        r.p50,
        r.p99,
        r.p999,
        o.p50 / r.p50
    );
}

/// One row of a throughput table for `count` messages of `size` bytes: (received, rate) of
/// ours and of raw.
pub fn throughput_row(label: &str, size: usize, count: u64, ours: (u64, f64), raw: (u64, f64)) {
    let mb = |rate: f64| rate * size as f64 / 1e6;
    println!(
        "| {label:<8} | {:>10.0} | {:>8.1} | {:>6.1} % | {:>10.0} | {:>8.1} | {:>6.1} % | {:>5.2}× |",
        ours.1,
        mb(ours.1),
        100.0 * ours.0 as f64 / count as f64,
        raw.1,
        mb(raw.1),
        100.0 * raw.0 as f64 / count as f64,
        ours.1 / raw.1
    );
}

/// Whether the case called `label` runs: all do, unless the command line has `--only TEXT`,
/// then only those whose label contains TEXT (for profiling one case).
pub fn selected(label: &str) -> bool {
    let args: Vec<String> = std::env::args().collect();
    match args.iter().position(|a| a == "--only") {
        Some(i) => args
            .get(i + 1)
            .is_some_and(|only| label.contains(only.as_str())),
        None => true,
    }
}
