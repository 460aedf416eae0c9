//! The soft-arm system end to end, in deterministic mode: the quick study babbles, fits
//! Table I's models, trains TRPO, hot-swaps its policies into the realtime actor, runs the
//! episodes on the learned arm and on the plant, and repeats its digest bit for bit.

use std::sync::{Arc, OnceLock};

use actors::nn::{Activation, Weights};
use actors::soft_arm::figures;
use actors::soft_arm::model::{ForwardModel, ModelKind, ModelSpec};
use actors::soft_arm::msgs::{
    BabbleSample, Environment, EpisodeSetup, FitResult, ModelStatus, Phase, Points, TrainingStatus,
};
use actors::soft_arm::plant::USED_KPA;
use actors::soft_arm::policy::{Controller, PolicySpec};
use runtime_core::exec::{RunReport, StopReason};
use runtime_core::message::{Command, EpisodeEvent, EpisodePhase};
use runtime_core::record::Recorded;
use system_tests::Probe;

const QUICK: &str = "topology/soft_arm_quick.yaml";

fn run() -> (RunReport, Arc<Probe>) {
    system_tests::run_probed(QUICK, 20_000)
}

fn first() -> &'static (RunReport, Arc<Probe>) {
    static RUN: OnceLock<(RunReport, Arc<Probe>)> = OnceLock::new();
    RUN.get_or_init(run)
}

fn blobs(probe: &Probe, actor: &str, port: &str) -> Vec<Vec<u8>> {
    probe
        .all()
        .into_iter()
        .filter(|r| r.actor == actor && r.port == port)
        .map(|r| {
            assert!(r.bytes.starts_with(b"safetensors\0"), "a safetensors blob");
            r.bytes[12..].to_vec()
        })
        .collect()
}

#[test]
fn the_quick_study_runs_every_phase_and_repeats_its_digest() {
    let (report, probe) = first();
    assert_eq!(report.stop, StopReason::Requested, "the study ends itself");

    // Babbling: 3 data sets of 1200, every pressure in range, each set from rest.
    let samples = probe.messages::<BabbleSample>("babbler", "samples");
    assert_eq!(samples.len(), 3 * 1200);
    for (k, payload) in [0.0, 115.0, 165.0].into_iter().enumerate() {
        let set: Vec<_> = samples.iter().filter(|s| s.dataset == k as u64).collect();
        assert_eq!(set.len(), 1200);
        assert!(set.iter().all(|s| s.payload_g == payload));
        assert_eq!(set[0].tau_kpa, [0.0; 6], "data set {k} starts at rest");
    }
    assert!(
        samples
            .iter()
            .flat_map(|s| s.tau_kpa)
            .all(|p| (0.0..=USED_KPA).contains(&p))
    );

    // Table I: every listed model, and the LSTM with T = 3 beats persistence.
    let fits = probe.messages::<FitResult>("trainer", "table");
    assert_eq!(fits.len(), 6);
    let lstm3 = fits
        .iter()
        .find(|f| f.kind == 1 && f.history == 3)
        .expect("lstm T3");
    assert!(
        lstm3.ee_mm[1] < lstm3.persistence_mm[1],
        "median {:.2} mm against persistence {:.2} mm",
        lstm3.ee_mm[1],
        lstm3.persistence_mm[1]
    );

    // TRPO: 40 updates; a policy every 10, each swapped into the realtime actor.
    let status = probe.messages::<TrainingStatus>("trainer", "status");
    assert_eq!(status.len(), 40);
    assert_eq!(
        status.last().map(|s| (s.finished, s.published)),
        Some((1, 40))
    );
    assert!(
        status.iter().all(|s| s.kl <= 1.5 * 0.005),
        "within the trust region"
    );
    let versions: Vec<u64> = probe
        .messages::<ModelStatus>("policy", "status")
        .iter()
        .map(|s| s.policy)
        .collect();
    assert_eq!(versions, [0, 10, 20, 30, 40]);

    // The episodes: one per set, each scored over its laps, on the arm it asked for.
    let done: Vec<(EpisodeSetup, EpisodeEvent)> = probe
        .episodes(|s: &EpisodeSetup| s.episode)
        .into_iter()
        .filter(|(_, e)| e.phase == EpisodePhase::Succeeded as u32)
        .collect();
    assert_eq!(done.len(), 4);
    for (s, e) in &done {
        assert_eq!(s.phase, Phase::Run as u64);
        assert!(e.value.is_finite() && e.value < 0.5, "{s:?}: {e:?}");
        assert!(e.steps > 100, "{e:?}");
    }
    let learned = done
        .iter()
        .filter(|(s, _)| s.environment == Environment::Learned as u32)
        .count();
    assert_eq!(learned, 2);
    // The policy drove both arms: its pressures are within the actuation range.
    let commands = probe.messages::<Command>("policy", "command");
    assert!(!commands.is_empty());
    assert!(
        commands
            .iter()
            .flat_map(|c| c.as_slice().to_vec())
            .all(|p| (0.0..=USED_KPA).contains(&p))
    );

    // Bit-for-bit repeatable, fitting and TRPO included.
    let (again, _) = run();
    assert_eq!(report.digest, again.digest);
    assert_eq!(report.messages, again.messages);
}

/// The probe's messages on the report's topics, as a recording of them reads back.
fn recorded(probe: &Probe) -> Vec<Recorded> {
    let mut out = Vec::new();
    assert!(figures::TOPICS.contains(&"study.setup"));
    system_tests::recorded::<EpisodeSetup>(probe, "study.setup", &mut out);
    system_tests::recorded::<Points>(probe, "mocap.observation", &mut out);
    system_tests::recorded::<Points>(probe, "plant.truth", &mut out);
    system_tests::recorded::<Points>(probe, "learned.points", &mut out);
    system_tests::recorded::<TrainingStatus>(probe, "trainer.status", &mut out);
    system_tests::recorded::<FitResult>(probe, "trainer.table", &mut out);
    out.sort_by_key(|m| m.log_time);
    out
}

#[test]
fn the_report_scores_the_recorded_episodes_as_the_study_did() {
    let (_, probe) = first();
    let messages = recorded(probe);
    let sets = figures::scored_sets(&messages);
    let events: Vec<EpisodeEvent> = probe
        .messages::<EpisodeEvent>("study", "episode")
        .into_iter()
        .filter(|e| e.phase == EpisodePhase::Succeeded as u32)
        .collect();
    assert_eq!(sets.len(), 4);
    let episodes: Vec<_> = sets.iter().flat_map(|s| &s.episodes).collect();
    assert_eq!(episodes.len(), events.len());
    for (e, live) in episodes.iter().zip(&events) {
        assert_eq!(e.errors.len() as u64, live.steps, "{live:?}");
        assert!(
            (e.mean_error_m() - live.value).abs() < 1e-12,
            "recorded {} m, live {} m",
            e.mean_error_m(),
            live.value
        );
    }
    let report = figures::report(&messages).expect("a soft-arm report");
    assert_eq!(report.table.rows.len(), 4);
    assert!(
        report
            .table
            .rows
            .iter()
            .all(|r| r.len() == report.table.header.len())
    );
    let names: Vec<&str> = report.figures.iter().map(|f| f.name.as_str()).collect();
    for name in [
        "training_curve",
        "path_circle_learned",
        "path_payload_circle_plant_165g",
        "errors_iv",
        "errors_vii",
    ] {
        assert!(names.contains(&name), "{name} in {names:?}");
    }
    let curve = &report.figures[0];
    assert_eq!(curve.series[0].points.len(), 40, "one point per update");
    assert!(report.notes.iter().any(|n| n.starts_with("Table I")));
    // An H2Arm recording is not this system's, and this one is not H2Arm's.
    assert!(actors::h2arm::figures::report(&messages).is_none());
    assert_eq!(actors::report(&messages), Some(report));
}

#[test]
fn published_weights_load_and_files_for_another_architecture_are_refused() {
    let (_, probe) = first();
    let forward = blobs(probe, "trainer", "forward");
    assert_eq!(forward.len(), 1, "the environment model, once");
    let spec = ModelSpec {
        kind: ModelKind::Lstm,
        history: 3,
        hidden: Some(vec![32]),
    };
    ForwardModel::from_safetensors(&forward[0], &spec).expect("the learned arm's model");
    let e = ForwardModel::from_safetensors(&forward[0], &ModelSpec::paper(ModelKind::Lstm, 3))
        .err()
        .expect("a 1 × 64 LSTM refuses 1 × 32 weights");
    assert!(e.to_string().contains("lstm-T3-1x32"), "{e}");

    let policies = blobs(probe, "trainer", "policy");
    assert_eq!(policies.len(), 4);
    let paper = PolicySpec::new(&[64, 64], Activation::Tanh);
    let mut c = Controller::from_safetensors(&policies[3], &paper).expect("the final policy");
    let rest = [0.0, 0.0, -0.42, 0.0, 0.0, -0.2];
    let tau = c.act(0.0, &[0.1, 0.0, -0.44], &[0.1, 0.0, -0.44], &rest);
    assert!(tau.iter().all(|p| (0.0..=USED_KPA).contains(p)), "{tau:?}");
    let e = Controller::from_safetensors(&policies[3], &PolicySpec::new(&[32], Activation::Tanh))
        .err()
        .expect("another architecture");
    assert!(e.to_string().contains("13x64x64x6"), "{e}");
    // A forward model is not a policy.
    assert!(Weights::from_safetensors(&forward[0], &paper).is_err());
}

#[test]
fn bad_parameters_are_refused_with_the_field_named() {
    let quick = std::fs::read_to_string(system_tests::root().join(QUICK)).expect("quick");
    for (from, to, field) in [
        (
            "babble: { samples: 1200,",
            "babble: { samples: 3,",
            "babble.samples",
        ),
        (
            "payloads_g: [0, 115, 165]",
            "payloads_g: [0, 115, 900]",
            "babble.payloads_g.2",
        ),
        ("envs: 4", "envs: 3", "envs"),
        (
            "- { kind: ann_eq2, history: 1 }",
            "- { kind: ann_eq2, history: 0 }",
            "table.0",
        ),
        (
            "payload_g: 165, trials: 1 }\n        - { shape: payload_circle, environment: plant",
            "payload_g: -5, trials: 1 }\n        - { shape: payload_circle, environment: plant",
            "experiments.2.payload_g",
        ),
        (
            "shape: circle, environment: learned",
            "shape: spiral, environment: learned",
            "spiral",
        ),
    ] {
        assert!(quick.contains(from), "{from}");
        let text = quick.replacen(from, to, 1);
        let e = system_tests::load_str(&text)
            .expect_err("refused")
            .to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
}
