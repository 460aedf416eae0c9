//! One test body, every executor: the same system behaves the same on simulated time and on
//! the wall clock (within the wall clock's noise).

use std::time::Duration;

use runtime_core::exec::{RunOptions, RunReport, StopReason, sim, wall};
use runtime_core::message::Scalar;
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
