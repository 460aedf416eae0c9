//! The deterministic executor: repeatable digests, simulated time, async completion times,
//! episodes, and containment of failing actors.

use std::time::Duration;

use runtime_core::exec::{RunOptions, StopReason, sim};
use runtime_core::message::{EpisodeEvent, Scalar};
use runtime_core::topology::parse_str;
use system_tests::{Probe, load, test_registry};

fn run_sim(t: &runtime_core::Topology, secs: f64) -> runtime_core::exec::RunReport {
    sim::run(
        t,
        &actors::registry(),
        &RunOptions::for_duration(Duration::from_secs_f64(secs)),
    )
    .expect("run")
}

#[test]
fn the_same_topology_gives_the_same_digest_and_another_seed_another() {
    let t = load("topology/mass_spring.yaml");
    let a = run_sim(&t, 3.0);
    let b = run_sim(&t, 3.0);
    assert!(
        a.messages > 5000,
        "the run published {} messages",
        a.messages
    );
    assert_eq!(
        a.digest, b.digest,
        "two identical runs must have identical traces"
    );
    let mut other = t.clone();
    other.seed += 1;
    let c = run_sim(&other, 3.0);
    assert_eq!(
        a.messages, c.messages,
        "the seed changes values, not the schedule"
    );
    assert_ne!(
        a.digest, c.digest,
        "another seed must change the sensor noise and so the trace"
    );
}

#[test]
fn the_pid_loop_tracks_its_set_point_in_simulation() {
    let t = load("topology/mass_spring.yaml");
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![probe.clone()],
        ..RunOptions::for_duration(Duration::from_secs(8))
    };
    let report = sim::run(&t, &actors::registry(), &options).expect("run");
    assert_eq!(report.stop, StopReason::Duration);
    let positions = probe.messages::<Scalar>("plant", "position");
    assert_eq!(positions.len(), 8001, "1 kHz for 8 s, from t = 0");
    // The set-point is ±0.5 m, switching every 2 s; check the end of every half period.
    for k in 1..4u64 {
        let t_end = k * 2_000_000_000 - 10_000_000;
        let x = positions
            .iter()
            .find(|m| m.header.stamp_ns >= t_end)
            .expect("sample")
            .value;
        let target = if k % 2 == 1 { 0.5 } else { -0.5 };
        assert!(
            (x - target).abs() < 0.01,
            "at {t_end} ns position {x} is not near {target}"
        );
    }
    // Stamps are simulated time: exactly 1 ms apart.
    assert!(
        positions
            .windows(2)
            .all(|w| w[1].header.stamp_ns - w[0].header.stamp_ns == 1_000_000)
    );
}

fn topology(text: &str) -> runtime_core::Topology {
    parse_str(text, std::path::Path::new("test.yaml"), &test_registry())
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn async_results_arrive_at_their_simulated_completion_time() {
    let t = topology(
        "name: async\nactors:\n  ticker: { kind: test.ticker, rate_hz: 10 }\n  \
         slow: { kind: test.echo, class: async, on: input, compute_time_ms: 250 }\n  \
         fast: { kind: test.echo, on: input }\n\
         connections:\n  - ticker.count -> slow.input\n  - slow.echo -> fast.input\n",
    );
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![probe.clone()],
        ..RunOptions::for_duration(Duration::from_millis(1000))
    };
    let report = sim::run(&t, &test_registry(), &options).expect("run");
    let ticks = probe.messages::<Scalar>("ticker", "count");
    let echoes = probe.messages::<Scalar>("slow", "echo");
    assert_eq!(ticks.len(), 11, "ticks at 0, 100, ..., 1000 ms");
    // The first tick starts at 0 and completes at 250 ms; inputs that arrive while it is busy
    // are taken by one more tick on completion. At 500 ms the completion was scheduled before
    // the ticker's tick, so it is delivered first, and the next tick takes inputs 3, 4 and 5.
    let stamps: Vec<u64> = echoes
        .iter()
        .map(|m| m.header.stamp_ns / 1_000_000)
        .collect();
    assert_eq!(
        stamps,
        vec![250, 500, 500, 750, 750, 750, 1000, 1000],
        "echo stamps (ms)"
    );
    let values: Vec<f64> = echoes.iter().map(|m| m.value).collect();
    assert_eq!(
        values,
        (0..8).map(f64::from).collect::<Vec<_>>(),
        "nothing lost or reordered"
    );
    // The downstream actor sees each result after it is delivered, at the same simulated time.
    let downstream = probe.messages::<Scalar>("fast", "echo");
    assert_eq!(downstream.len(), echoes.len());
    assert!(
        downstream
            .iter()
            .zip(&echoes)
            .all(|(d, e)| d.header.stamp_ns == e.header.stamp_ns)
    );
    assert_eq!(
        report.actors[1].ticks, 5,
        "slow ticked at 0, 250, 500, 750 and 1000 ms"
    );
}

#[test]
fn episodes_reset_every_actor_and_the_study_stops_itself() {
    let text = std::fs::read_to_string(system_tests::root().join("topology/mass_spring.yaml"))
        .expect("file");
    let text = text.replace(
        "params: { episode_s: 2.5 }",
        "params: { episode_s: 1.0, episodes: 3 }",
    );
    let t = parse_str(
        &text,
        std::path::Path::new("episodes.yaml"),
        &actors::registry(),
    )
    .expect("valid");
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![probe.clone()],
        ..RunOptions::for_duration(Duration::from_secs(60))
    };
    let report = sim::run(&t, &actors::registry(), &options).expect("run");
    assert_eq!(
        report.stop,
        StopReason::Requested,
        "the monitor ends the study after 3 episodes"
    );
    // Episodes end at 1.0, 2.5 and 4.0 s: the 2 Hz monitor resets itself at its next tick.
    let elapsed = report.elapsed.as_secs_f64();
    // The last tick scored 500 samples at 50 µs each: it completes 25 ms later.
    assert_eq!(elapsed, 4.025, "stopped after {elapsed} s");
    let events = probe.messages::<EpisodeEvent>("monitor", "episode");
    let episodes: Vec<(u64, u32)> = events.iter().map(|e| (e.episode, e.phase)).collect();
    assert_eq!(
        episodes,
        vec![(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]
    );
    // After each reset the plant starts again from rest at its initial position (0 m).
    let positions = probe.messages::<Scalar>("plant", "position");
    let restarts = positions
        .windows(2)
        .filter(|w| w[1].value == 0.0 && w[0].value.abs() > 0.05)
        .count();
    assert_eq!(
        restarts, 2,
        "the plant was reset at the start of episodes 1 and 2"
    );
}

#[test]
fn a_failing_actor_is_counted_and_a_panicking_one_disabled_while_the_rest_runs() {
    let t = topology(
        "name: faults\nactors:\n  bad: { kind: test.faulty, rate_hz: 10 }\n  good: { kind: test.ticker, rate_hz: 10 }\n",
    );
    let report = sim::run(
        &t,
        &test_registry(),
        &RunOptions::for_duration(Duration::from_secs(2)),
    )
    .expect("run");
    let (bad, good) = (&report.actors[0], &report.actors[1]);
    assert!(bad.panicked);
    assert_eq!(
        bad.ticks, 4,
        "ticks 0..=3 completed before the panic at the fifth"
    );
    assert_eq!(bad.errors, 2, "ticks 1 and 3 failed");
    assert_eq!(good.ticks, 21, "the healthy actor kept its rate");
    assert!(!good.panicked);
}

#[test]
fn a_deterministic_run_needs_a_duration() {
    let t = load("tests/fixtures/valid-minimal.yaml");
    let err = sim::run(&t, &actors::registry(), &RunOptions::default()).expect_err("no duration");
    assert!(err.to_string().contains("needs a duration"));
}
