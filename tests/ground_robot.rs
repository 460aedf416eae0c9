//! The ground robot end to end, in deterministic mode: the quick study records the driver on
//! both tracks, trains and scores the eight methods per track, hot-swaps each track's
//! ConvNet → LSTM into the realtime policy, drives a lap with it, prints both tables, and
//! repeats its digest bit for bit.

use std::cell::Cell;
use std::sync::{Arc, OnceLock};

use actors::ground_robot::figures;
use actors::ground_robot::msgs::{
    CarState, Demo, METHODS, Phase, PolicyStatus, RunSetup, TrainResult,
};
use actors::ground_robot::steering::{CLASSES, NetParams, SteeringPolicy};
use runtime_core::exec::{RunReport, StopReason};
use system_tests::Probe;

const QUICK: &str = "topology/ground_robot_quick.yaml";

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

/// Counts the allocations a thread makes while its `COUNTING` flag is set.
#[global_allocator]
static ALLOCATOR: system_tests::CountingAllocator =
    system_tests::CountingAllocator::new(|| COUNTING.with(Cell::get));

fn run() -> (RunReport, Arc<Probe>) {
    system_tests::run_probed(QUICK, 20_000)
}

fn first() -> &'static (RunReport, Arc<Probe>) {
    static RUN: OnceLock<(RunReport, Arc<Probe>)> = OnceLock::new();
    RUN.get_or_init(run)
}

fn quick_net() -> NetParams {
    NetParams {
        channels: vec![4, 8],
        features: 16,
        hidden: 16,
        ..NetParams::default()
    }
}

#[test]
fn the_quick_study_scores_eight_methods_per_track_drives_laps_and_repeats_its_digest() {
    let (report, probe) = first();
    assert_eq!(report.stop, StopReason::Requested, "the study ends itself");

    // The driver drove two drives per track, each recorded, without hitting a wall.
    let setups = probe.messages::<RunSetup>("study", "setup");
    let drives: Vec<&RunSetup> = setups
        .iter()
        .filter(|s| Phase::from_u64(s.phase) == Some(Phase::Drive))
        .collect();
    assert_eq!(drives.len(), 4);
    let demos = probe.messages::<Demo>("driver", "demos");
    for d in &drives {
        let n = demos
            .iter()
            .filter(|m| u64::from(m.track) == d.track && u64::from(m.run) == d.run)
            .count();
        assert!(n > 200, "track {} drive {}: {n} scans", d.track, d.run);
    }
    assert!(
        demos
            .iter()
            .all(|d| (d.class as usize) < CLASSES && d.beams == 1081)
    );
    let states = probe.messages::<CarState>("plant", "state");
    assert!(states.iter().all(|s| s.refused == 0));

    // Eight scored methods per track; the proposed one and the classical learners above
    // chance on their training sets (the LSTM alone, on raw scans, need not be).
    let results = probe.messages::<TrainResult>("trainer", "results");
    assert_eq!(results.len(), 2 * METHODS.len(), "{results:?}");
    for r in &results {
        assert_eq!(
            r.ok, 1,
            "{} on track {}",
            METHODS[r.method as usize], r.track
        );
        assert!(
            r.method == 2 || r.train[0] > 1.0 / CLASSES as f64,
            "{} on track {}: {:?}",
            METHODS[r.method as usize],
            r.track,
            r.train
        );
        assert!(r.test[1].is_finite() && r.scans[1] > 0);
    }
    // Both policies were swapped in and drove a lap test each.
    let status = probe.messages::<PolicyStatus>("policy", "status");
    let last = status.last().expect("policy status");
    assert_eq!((last.version, last.refused, last.refused_scans), (2, 0, 0));
    let laps = setups
        .iter()
        .filter(|s| Phase::from_u64(s.phase) == Some(Phase::Laps))
        .count();
    assert_eq!(laps, 2);
    assert!(last.decisions > 100, "{last:?}");

    // Bit-for-bit repeatable, training included.
    let (again, _) = run();
    assert_eq!(report.digest, again.digest);
    assert_eq!(report.messages, again.messages);
}

#[test]
fn published_policies_steer_and_refuse_bad_scans() {
    let (_, probe) = first();
    let files: Vec<Vec<u8>> = probe
        .all()
        .into_iter()
        .filter(|r| r.actor == "trainer" && r.port == "policy")
        .map(|r| r.bytes[12..].to_vec())
        .collect();
    assert_eq!(files.len(), 2);
    let demos = probe.messages::<Demo>("driver", "demos");
    let scan = actors::ground_robot::msgs::ranges(&demos[0].ranges, 1081).to_vec();
    for f in &files {
        let mut p = SteeringPolicy::from_file(f, 1081, &quick_net(), 10.0).expect("loads");
        assert!(p.decide(&scan).expect("decides") < CLASSES);
        let e = p.decide(&scan[..1000]).expect_err("short scan");
        assert!(e.to_string().contains("1000 beams"), "{e}");
        let mut nan = scan.clone();
        nan[7] = f32::NAN;
        let e = p.decide(&nan).expect_err("NaN");
        assert!(e.to_string().contains("beam 7"), "{e}");
        // Another network's sizes: refused.
        let other = NetParams {
            hidden: 8,
            ..quick_net()
        };
        assert!(SteeringPolicy::from_file(f, 1081, &other, 10.0).is_err());
    }
}

#[test]
fn the_policy_decides_without_allocating() {
    let (_, probe) = first();
    let file = probe
        .all()
        .into_iter()
        .find(|r| r.actor == "trainer" && r.port == "policy")
        .expect("a policy file")
        .bytes[12..]
        .to_vec();
    let demos = probe.messages::<Demo>("driver", "demos");
    let mut p = SteeringPolicy::from_file(&file, 1081, &quick_net(), 10.0).expect("loads");
    let scans: Vec<&[f32]> = demos
        .iter()
        .take(200)
        .map(|d| actors::ground_robot::msgs::ranges(&d.ranges, 1081))
        .collect();
    let mut bad = scans[0].to_vec();
    bad[3] = f32::NAN;
    p.decide(scans[0]).expect("warm");
    let before = ALLOCATOR.count();
    COUNTING.with(|c| c.set(true));
    let mut classes = 0;
    for s in &scans {
        classes += p.decide(s).expect("decides");
    }
    let refused = p.decide(&bad).is_err() && p.decide(&scans[0][..900]).is_err();
    COUNTING.with(|c| c.set(false));
    assert!(refused && classes > 0);
    assert_eq!(
        ALLOCATOR.count() - before,
        0,
        "allocations in 200 decisions and two refusals"
    );
}

/// The probe's messages on the report's topics, as a recording of them reads back.
fn recorded(probe: &Probe) -> Vec<runtime_core::record::Recorded> {
    let mut out = Vec::new();
    assert_eq!(
        figures::TOPICS,
        ["study.setup", "trainer.results", "plant.state"]
    );
    system_tests::recorded::<RunSetup>(probe, "study.setup", &mut out);
    system_tests::recorded::<TrainResult>(probe, "trainer.results", &mut out);
    system_tests::recorded::<CarState>(probe, "plant.state", &mut out);
    out.sort_by_key(|m| m.log_time);
    out
}

#[test]
fn the_report_draws_both_mazes_with_their_paths_and_tables_every_method() {
    let (_, probe) = first();
    let report = figures::report(&recorded(probe)).expect("a ground robot report");
    let names: Vec<&str> = report.figures.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        ["maze_track1", "scan_track1", "maze_track2", "scan_track2"]
    );
    for maze in [&report.figures[0], &report.figures[2]] {
        let labels: Vec<&str> = maze.series.iter().map(|s| s.label.as_str()).collect();
        assert!(labels.contains(&"driver, drive 1"), "{labels:?}");
        assert!(labels.contains(&"policy, lap test 1"), "{labels:?}");
        let driven = maze
            .series
            .iter()
            .find(|s| s.label == "driver, drive 1")
            .expect("the drive");
        assert!(driven.points.len() > 100, "{}", driven.points.len());
    }
    let scan = &report.figures[1].series[0];
    assert!(scan.points.len() > 1000 && scan.points.iter().all(|(x, y)| x.hypot(*y) <= 10.0));
    assert_eq!(report.table.rows.len(), 2 * METHODS.len());
    assert!(
        report
            .table
            .rows
            .iter()
            .all(|r| r.len() == report.table.header.len())
    );
}

#[test]
fn bad_parameters_are_refused_with_the_field_named() {
    let quick = std::fs::read_to_string(system_tests::root().join(QUICK)).expect("quick");
    for (from, to, field) in [
        ("train_runs: 1,", "train_runs: 0,", "train_runs"),
        ("epochs: 3,", "epochs: 0,", "train"),
        ("lidar: &lidar {}", "lidar: &lidar { beams: 5000 }", "lidar"),
        ("car: &car {}", "car: &car { wheelbase_m: -1 }", "car"),
        ("features: 16,", "features: 0,", "net"),
    ] {
        assert!(quick.contains(from), "{from}");
        let text = quick.replacen(from, to, 1);
        let e = system_tests::load_str(&text)
            .expect_err("refused")
            .to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
}
