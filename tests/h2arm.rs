//! The H₂Arm system end to end, in deterministic mode.

use std::sync::{Arc, OnceLock};
use std::time::Duration;

use actors::h2arm::gru::{self, ModelSpec, OutputKind, Weights};
use actors::h2arm::msgs::{BlobObservation, EpisodeSetup, Phase};
use actors::h2arm::task::error_of;
use runtime_core::exec::{RunOptions, RunReport, StopReason, sim};
use runtime_core::message::{Command, EpisodeEvent, EpisodePhase};
use system_tests::{Probe, load};

fn run(file: &str, secs: u64) -> (RunReport, Arc<Probe>) {
    let t = load(file);
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![probe.clone()],
        ..RunOptions::for_duration(Duration::from_secs(secs))
    };
    let report = sim::run(&t, &actors::registry(), &options).expect("run");
    (report, probe)
}

/// Finished episodes: (setup of the episode, outcome).
fn outcomes(probe: &Probe) -> Vec<(EpisodeSetup, EpisodeEvent)> {
    probe.episodes(|s: &EpisodeSetup| s.episode)
}

#[test]
fn bsp_reaches_the_goal_from_every_corner() {
    let (report, probe) = run("tests/fixtures/valid-h2arm-bsp.yaml", 2000);
    assert_eq!(report.stop, StopReason::Requested, "the study ends itself");
    let done = outcomes(&probe);
    assert_eq!(done.len(), 16);
    for corner in 1..=4 {
        for noise in [0.0, 0.035] {
            let of: Vec<_> = done
                .iter()
                .filter(|(s, _)| s.corner == corner && s.noise_scale == noise)
                .collect();
            assert_eq!(of.len(), 2, "Ref{corner}, w={noise}");
            for (_, e) in of {
                let reached = e.phase == EpisodePhase::Succeeded as u32;
                if noise == 0.0 {
                    assert!(
                        reached && e.value < 0.03 && e.steps < 100,
                        "BSP failed from Ref{corner}: {e:?}"
                    );
                }
            }
        }
    }
    // With injected noise the teacher may lose the blob now and then (the paper's BSP succeeded
    // in 93 % of its runs), but not often.
    let noisy: Vec<_> = done.iter().filter(|(s, _)| s.noise_scale > 0.0).collect();
    let reached = noisy
        .iter()
        .filter(|(_, e)| e.phase == EpisodePhase::Succeeded as u32)
        .count();
    assert!(
        reached >= 6,
        "BSP reached the goal in {reached}/8 noisy episodes"
    );
}

struct QuickRun {
    report: RunReport,
    probe: Arc<Probe>,
}

fn quick() -> &'static QuickRun {
    static RUN: OnceLock<QuickRun> = OnceLock::new();
    RUN.get_or_init(|| {
        let (report, probe) = run("topology/h2arm_quick.yaml", 20_000);
        QuickRun { report, probe }
    })
}

#[test]
fn the_quick_study_succeeds_and_repeats_its_digest() {
    let first = quick();
    assert_eq!(
        first.report.stop,
        StopReason::Requested,
        "the study ends itself"
    );
    let done = outcomes(&first.probe);
    let evaluated: Vec<_> = done
        .iter()
        .filter(|(s, _)| s.phase == Phase::Evaluate as u64)
        .collect();
    assert!(evaluated.len() >= 16, "{} test episodes", evaluated.len());
    for controller in [1, 2] {
        let of: Vec<_> = evaluated
            .iter()
            .filter(|(s, _)| s.controller == controller)
            .collect();
        let ok = of
            .iter()
            .filter(|(_, e)| e.phase == EpisodePhase::Succeeded as u32)
            .count();
        assert!(
            ok * 4 >= of.len() * 3,
            "model {controller}: {ok}/{} test episodes reached the goal",
            of.len()
        );
    }
    // Bit-for-bit repeatable, training included.
    let (again, _) = run("topology/h2arm_quick.yaml", 20_000);
    assert_eq!(first.report.digest, again.digest);
    assert_eq!(first.report.messages, again.messages);
}

#[test]
fn the_cloned_policy_reproduces_the_teachers_actions() {
    let run = quick();
    // The CDL weights the trainer published (a blob: "safetensors", NUL, the file).
    let blob = run
        .probe
        .all()
        .into_iter()
        .find(|r| {
            r.actor == "trainer"
                && r.port == "weights"
                && r.bytes.starts_with(b"safetensors\0")
                && {
                    let data = &r.bytes[12..];
                    safetensors::SafeTensors::read_metadata(data).is_ok_and(|(_, m)| {
                        m.metadata()
                            .as_ref()
                            .is_some_and(|m| m.get("model").is_some_and(|n| n == "cdl"))
                    })
                }
        })
        .expect("CDL weights were published");
    let spec = ModelSpec {
        name: "cdl".into(),
        layers: 2,
        hidden: 16,
        regressor: 3,
        output: OutputKind::Cartesian,
    };
    let weights = Weights::from_safetensors(&blob.bytes[12..], &spec).expect("valid weights");
    let mut policy = gru::engine(&weights).expect("engine");
    // The teacher's decisions during collection: the observation of a step and the command
    // the tracker sent 1 ms later, grouped by episode.
    let setups = run.probe.messages::<EpisodeSetup>("study", "setup");
    let observations = run
        .probe
        .messages::<BlobObservation>("camera", "observation");
    let commands = run.probe.messages::<Command>("tracker", "command");
    let (mut sq_err, mut sq_act, mut n) = (0.0, 0.0, 0);
    let mut history: Vec<[f64; 3]> = Vec::new();
    let mut episode = u64::MAX;
    for obs in &observations {
        let Some(setup) = setups
            .iter()
            .rev()
            .find(|s| s.header.stamp_ns < obs.header.stamp_ns)
        else {
            continue;
        };
        if setup.phase != Phase::Collect as u64 || obs.visible != 1 {
            continue;
        }
        if setup.episode != episode {
            episode = setup.episode;
            history.clear();
        }
        history.push(error_of(&obs.r));
        let Some(cmd) = commands
            .iter()
            .find(|c| c.header.stamp_ns == obs.header.stamp_ns + 1_000_000)
        else {
            continue;
        };
        let eta = cmd.as_slice();
        if eta.iter().all(|v| *v == 0.0) {
            continue;
        }
        let regressor: Vec<[f64; 3]> = (0..3)
            .map(|back| {
                history[history
                    .len()
                    .saturating_sub(3 - back)
                    .min(history.len() - 1)]
            })
            .collect();
        let mut out = [0.0; 3];
        policy.forward(&regressor, &mut out).expect("forward");
        for k in 0..3 {
            sq_err += (out[k] - eta[k]).powi(2);
            sq_act += eta[k].powi(2);
        }
        n += 1;
    }
    assert!(n > 100, "only {n} teacher decisions");
    let relative = (sq_err / sq_act).sqrt();
    assert!(
        relative < 0.5,
        "the clone's actions differ from the teacher's by {:.0} % (RMS)",
        100.0 * relative
    );
}

#[test]
fn a_saved_dataset_is_trained_on_without_collecting() {
    use actors::h2arm::bc::{Step, save_trajectories};
    // A teacher that moves the error toward zero; the quality of the clone does not matter here.
    let trajectories: Vec<Vec<Step>> = (0..6)
        .map(|k| {
            let mut e = [0.05 + 0.01 * k as f64, -0.04, 0.1];
            (0..8)
                .map(|_| {
                    let eta = e.map(|x| -x);
                    let step = Step {
                        error: e,
                        eta,
                        motors: [eta[0], -eta[0], eta[1], -eta[1], eta[2], -eta[2], 0.0],
                    };
                    e = e.map(|x| x * 0.6);
                    step
                })
                .collect()
        })
        .collect();
    let path = std::env::temp_dir().join(format!("h2arm-dataset-{}.json", std::process::id()));
    save_trajectories(&path, &trajectories).expect("save");
    let text = std::fs::read_to_string(system_tests::root().join("topology/h2arm_quick.yaml"))
        .expect("quick topology")
        .replace(
            "collect: { noise_free: 20, noisy: 20, noise_scales: [0.035, 0.05], corners: [1, 2], max_attempts: 120 }",
            "collect: { from_dataset: true }",
        )
        .replace(
            "training: { epochs: 40 }",
            &format!("training: {{ epochs: 2 }}\n      load_dataset: {}", path.display()),
        )
        .replace("episodes: 8", "episodes: 1");
    assert!(text.contains("from_dataset") && text.contains("load_dataset"));
    let t = system_tests::load_str(&text).expect("topology");
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![probe.clone()],
        ..RunOptions::for_duration(Duration::from_secs(2000))
    };
    let report = sim::run(&t, &actors::registry(), &options).expect("run");
    std::fs::remove_file(&path).ok();
    assert_eq!(report.stop, StopReason::Requested, "the study ends itself");
    let done = outcomes(&probe);
    assert!(
        done.iter().all(|(s, _)| s.phase == Phase::Evaluate as u64),
        "nothing is collected"
    );
    assert_eq!(done.len(), 4, "one episode per test set");
}
