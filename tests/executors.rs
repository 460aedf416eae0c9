//! One test body, every executor: the same system behaves the same on simulated time and on
//! the wall clock (within the wall clock's noise). And the live status a running process publishes.

use std::time::Duration;

use runtime_core::exec::{RunOptions, RunReport, StopReason, sim, wall};
use runtime_core::message::Scalar;
use runtime_core::status::discover;
use runtime_core::topology::parse_str;
use runtime_core::{Registry, Topology};
use system_tests::{Probe, load, test_registry};

type Executor =
    fn(&Topology, &Registry, &RunOptions) -> Result<RunReport, runtime_core::exec::RunError>;

const EXECUTORS: [(&str, Executor); 2] = [("sim", sim::run), ("wall", wall::run)];

#[test]
fn the_pid_loop_settles_on_every_executor() {
    let t = load("topology/mass_spring.yaml");
    for (name, run) in EXECUTORS {
        let probe = Probe::new();
        let options = RunOptions {
            taps: vec![probe.clone()],
            ..RunOptions::for_duration(Duration::from_millis(1900))
        };
        let report = run(&t, &actors::registry(), &options).expect("run");
        assert_eq!(report.stop, StopReason::Duration, "{name}");
        for a in &report.actors {
            assert!(a.ticks > 0 && a.errors == 0 && !a.panicked, "{name}: {a:?}");
        }
        // Set-point +0.5 m for the first 2 s: settled well before 1.9 s.
        let x = probe
            .messages::<Scalar>("plant", "position")
            .last()
            .expect("positions")
            .value;
        assert!((x - 0.5).abs() < 0.03, "{name}: final position {x}");
        // Every event-driven sensor reading followed a plant publication.
        let readings = probe.messages::<Scalar>("sensor", "measurement").len();
        let truths = probe.messages::<Scalar>("plant", "position").len();
        assert!(
            readings > truths / 2 && readings <= truths,
            "{name}: {readings} readings for {truths} positions"
        );
    }
}

#[test]
fn an_interrupt_stops_every_executor_and_runs_stop_hooks() {
    let text = "name: stop\nactors:\n  marker: { kind: test.stop_marker, rate_hz: 100 }\n  \
                async_marker: { kind: test.stop_marker, class: async, rate_hz: 10 }\n";
    let t = parse_str(text, std::path::Path::new("stop.yaml"), &test_registry()).expect("valid");
    for (name, run) in EXECUTORS {
        let probe = Probe::new();
        let options = RunOptions {
            taps: vec![probe.clone()],
            ..RunOptions::for_duration(Duration::from_secs(u64::from(u32::MAX)))
        };
        let flag = options.interrupt.clone();
        let stopper = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        });
        let report = run(&t, &test_registry(), &options).expect("run");
        stopper.join().expect("stopper");
        assert_eq!(report.stop, StopReason::Interrupted, "{name}");
        assert!(
            report.elapsed < Duration::from_secs(u64::from(u32::MAX)),
            "{name}"
        );
        for actor in ["marker", "async_marker"] {
            let stopped: Vec<f64> = probe
                .messages::<Scalar>(actor, "stopped")
                .iter()
                .map(|m| m.value)
                .collect();
            assert_eq!(
                stopped,
                vec![42.0],
                "{name}: the stop hook of `{actor}` ran once"
            );
        }
    }
}

/// Live status: a running process publishes its actors' counters over iceoryx2, and the
/// reader of `runtime status` finds and decodes them.
#[test]
fn a_running_process_publishes_rates_errors_and_drops_and_withdraws_them_when_it_ends() {
    let name = format!("status-{}", std::process::id());
    let text = format!(
        "name: {name}\nactors:\n  ticker: {{ kind: test.ticker, class: realtime, rate_hz: 500 }}\n  \
         sipper: {{ kind: test.sipper, rate_hz: 10 }}\n  faulty: {{ kind: test.faulty, rate_hz: 20 }}\n\
         connections:\n  - ticker.count -> sipper.input\n"
    );
    let t = parse_str(&text, std::path::Path::new("status.yaml"), &test_registry()).expect("valid");
    let options = RunOptions {
        status: true,
        ..RunOptions::for_duration(Duration::from_secs(4))
    };
    let run = std::thread::spawn(move || wall::run(&t, &test_registry(), &options));
    std::thread::sleep(Duration::from_millis(1500));

    let found = discover::local(Some(&name), Duration::from_secs(3)).expect("list services");
    assert_eq!(found.nodes.len(), 1, "one process: {found:?}");
    let node = &found.nodes[0];
    assert_eq!(
        (node.topology.as_str(), node.node.as_str()),
        (name.as_str(), "main")
    );
    assert_eq!(
        (node.clock.as_str(), node.via.as_str()),
        ("wall", "iceoryx2")
    );
    assert_eq!(node.pid, std::process::id());
    let actor = |n: &str| {
        node.actors
            .iter()
            .find(|a| a.name == n)
            .unwrap_or_else(|| panic!("no `{n}` in {node:?}"))
    };
    let ticker = actor("ticker");
    assert_eq!(
        (ticker.class.as_str(), ticker.trigger.as_str()),
        ("realtime", "500 Hz")
    );
    assert!(ticker.ticks > 50, "ticker ticked {} times", ticker.ticks);
    assert!(
        ticker.rate_hz > 25.0 && ticker.rate_hz < 750.0,
        "rate {}",
        ticker.rate_hz
    );
    let (p50, p99, max) = (
        ticker.tick_p50_us.expect("p50"),
        ticker.tick_p99_us.expect("p99"),
        ticker.tick_max_us.expect("max"),
    );
    assert!(p50 <= p99 && p99 <= max, "{p50} ≤ {p99} ≤ {max}");
    // 500 messages a second into a queue of 4 read at 10 Hz.
    assert!(actor("sipper").queue_drops > 100, "{:?}", actor("sipper"));
    assert_eq!(ticker.queue_drops, 0);
    // Faulty fails its ticks 1 and 3, then panics at 4 and is disabled.
    let faulty = actor("faulty");
    assert_eq!((faulty.errors, faulty.disabled), (2, true), "{faulty:?}");
    assert!(
        faulty
            .last_error
            .as_deref()
            .is_some_and(|e| e.contains("panicked")),
        "{faulty:?}"
    );

    let report = run.join().expect("run thread").expect("run");
    let faulty_report = report
        .actors
        .iter()
        .find(|a| a.name == "faulty")
        .expect("faulty");
    assert!(faulty_report.panicked);
    let after = discover::local(Some(&name), Duration::from_millis(800)).expect("list");
    assert!(
        after.nodes.is_empty(),
        "a stopped run still shows: {after:?}"
    );
}
