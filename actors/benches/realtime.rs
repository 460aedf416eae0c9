//! The realtime bench: a 1 kHz GRU policy (topology/h2arm_realtime.yaml) for N seconds while a
//! trainer-like load saturates the other core and new weights arrive every second, next to
//! cyclictest measuring the same machine at the same time, on the same CPU and priority.
//!
//!   cargo bench -p actors --bench realtime -- [--seconds 60]
//!
//! Prints wake-up latency p50 / p99 / p99.9 / max of the policy's thread and of cyclictest,
//! the policy's tick duration, misses, overruns, swaps and the swap latency (acceptance to
//! swap). Needs root (SCHED_FIFO, mlockall) for meaningful figures, and cyclictest (Debian's
//! `rt-tests`) for the comparison.

use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use runtime_core::Message;
use runtime_core::exec::{RunOptions, wall};
use runtime_core::swap::SwapEvent;
use runtime_core::transport::{Tap, TopicKey};

#[derive(Default)]
struct Swaps(Mutex<Vec<SwapEvent>>);

impl Tap for Swaps {
    fn published(&self, key: &TopicKey, _type_name: &'static str, bytes: &[u8]) {
        if key.actor == "policy"
            && key.port == "swaps"
            && let Some(e) = SwapEvent::from_bytes(bytes)
            && let Ok(mut v) = self.0.lock()
        {
            v.push(e);
        }
    }
}

/// cyclictest's histogram: (µs, count) rows, plus overflows and its max.
struct Cyclic {
    rows: Vec<(u64, u64)>,
    overflows: u64,
    max_us: u64,
}

impl Cyclic {
    fn quantile(&self, q: f64) -> u64 {
        let total: u64 = self.rows.iter().map(|r| r.1).sum::<u64>() + self.overflows;
        let rank = (q * total as f64).ceil() as u64;
        let mut seen = 0;
        for &(us, n) in &self.rows {
            seen += n;
            if seen >= rank.max(1) {
                return us;
            }
        }
        self.max_us
    }
}

fn parse_cyclictest(out: &str) -> Option<Cyclic> {
    let mut rows = Vec::new();
    let (mut overflows, mut max_us) = (0, 0);
    // `# Name: 00012` (the first number after the colon).
    let value = |line: &str| -> Option<u64> {
        line.split(':')
            .nth(1)?
            .split_whitespace()
            .next()?
            .parse()
            .ok()
    };
    for line in out.lines() {
        let mut words = line.split_whitespace();
        if line.starts_with("# Histogram Overflows") {
            overflows = value(line)?;
        } else if line.starts_with("# Max Latencies") {
            max_us = value(line)?;
        } else if let (Some(a), Some(b), None) = (words.next(), words.next(), words.next())
            && let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>())
        {
            rows.push((us, n));
        }
    }
    (!rows.is_empty()).then_some(Cyclic {
        rows,
        overflows,
        max_us,
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: u64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_owned();
    let registry = actors::registry();
    let topology =
        runtime_core::topology::load(&root.join("topology/h2arm_realtime.yaml"), &registry)
            .expect("topology/h2arm_realtime.yaml");
    let policy = topology
        .actors
        .iter()
        .find(|a| a.name == "policy")
        .expect("a policy");
    let (priority, cpu) = (policy.priority.unwrap_or(80), policy.cpu.unwrap_or(1));
    let cyclictest = Command::new("cyclictest")
        .args([
            "-m",
            "-q",
            "-p",
            &priority.to_string(),
            "-a",
            &cpu.to_string(),
            "-t",
            "1",
            "-i",
            "1000",
            "-l",
            &(seconds * 1000).to_string(),
            "-h",
            "2000",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn();
    if cyclictest.is_err() {
        eprintln!(
            "cyclictest not found (apt-get install rt-tests): running without the comparison"
        );
    }
    let swaps = Arc::new(Swaps::default());
    let options = RunOptions {
        taps: vec![swaps.clone()],
        ..RunOptions::for_duration(Duration::from_secs(seconds))
    };
    eprintln!("running {} for {seconds} s ...", topology.name);
    let report = wall::run(&topology, &registry, &options).expect("run");
    let cyclic = cyclictest.ok().and_then(|c| {
        let out = c.wait_with_output().ok()?;
        parse_cyclictest(&String::from_utf8_lossy(&out.stdout))
    });
    println!("{report}\n");
    let p = report
        .actors
        .iter()
        .find(|a| a.name == "policy")
        .expect("policy stats");
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    let w = p.wakeup.expect("wake-ups measured");
    println!("| wake-up latency, µs | p50 | p99 | p99.9 | max |");
    println!("|---|---:|---:|---:|---:|");
    println!(
        "| runtime policy thread (SCHED_FIFO {priority}, CPU {cpu}) | {:.1} | {:.1} | {:.1} | {:.1} |",
        us(w[0]),
        us(w[1]),
        us(w[2]),
        us(w[3])
    );
    if let Some(c) = &cyclic {
        println!(
            "| cyclictest, same CPU and priority, same time | {} | {} | {} | {} |",
            c.quantile(0.5),
            c.quantile(0.99),
            c.quantile(0.999),
            c.max_us
        );
        println!(
            "\np99 ratio runtime / cyclictest: {:.2} (cyclictest counts whole µs)",
            us(w[1]) / (c.quantile(0.99).max(1) as f64)
        );
    }
    let events = swaps.0.lock().map(|v| v.clone()).unwrap_or_default();
    let applied: Vec<&SwapEvent> = events
        .iter()
        .filter(|e| e.kind == SwapEvent::APPLIED)
        .collect();
    let worst = applied.iter().map(|e| e.latency_ns).max().unwrap_or(0);
    let period_ns = 1_000_000;
    println!(
        "\npolicy: {} ticks, tick p99 {:.1} µs, max {:.1} µs (budget {:.0} µs), {} misses, {} overruns",
        p.ticks,
        p.p99_tick.map_or(0.0, us),
        us(p.max_tick),
        period_ns as f64 / 1e3,
        p.deadline_misses,
        p.overruns
    );
    println!(
        "swaps: {} applied, {} refused; {} at the first tick boundary after acceptance; acceptance to swap: worst {:.1} µs ({} within one period)",
        applied.len(),
        p.refused,
        applied.iter().filter(|e| e.boundaries == 1).count(),
        worst as f64 / 1e3,
        applied.iter().filter(|e| e.latency_ns <= period_ns).count()
    );
}
