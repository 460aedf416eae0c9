//! TRPO inside the learned LSTM arm (the soft-arm system's training loop), next to
//! sb3-contrib's TRPO in PyTorch on the same CPU in the same run.
//!
//! `cargo bench -p actors --bench soft_arm_trpo` prints a table: (a) environment steps per
//! second of [`LearnedArm`] (the paper's LSTM, T = 3, 1 × 64) over [`ENVS`] copies with random
//! actions, (b) milliseconds per TRPO update with Table II's settings (1024 transitions
//! collected with the current policy, then the update), the median over [`UPDATES`] updates
//! after [`WARMUP`]. The LSTM is fitted briefly to babbling on the plant (its speed does not
//! depend on how well it is trained) and cached under the target folder, with the babbled
//! task spaces beside it, so that `bench/soft_arm_sb3.py` loads the *same* network, scaling and
//! task spaces. Where `python3` (or `SOFT_ARM_PYTHON`) can import torch, stable_baselines3,
//! sb3_contrib and safetensors, that script measures the same two figures in PyTorch and the
//! ratio is printed; where it cannot, the bench says why and prints the Rust side only.
//!
//! Threads: one on both sides by default (the bench sets `RAYON_NUM_THREADS=1` for candle
//! unless it is set; PyTorch gets `torch.set_num_threads` of the same number). On a shared
//! 2-core machine two PyTorch threads beside other work were more than 10× slower per
//! environment step than one, so more threads measure the contention, not the code.

use std::path::{Path, PathBuf};
use std::time::Instant;

use actors::rl::{RolloutCollector, Transition, Trpo, TrpoConfig, VecEnv};
use actors::soft_arm::dataset::{Recording, babble};
use actors::soft_arm::env::{ACT_DIM, DT_S, LearnedArm, OBS_DIM, PayloadSpace, VOXEL_M};
use actors::soft_arm::mocap::MocapParams;
use actors::soft_arm::model::fit::{FitConfig, fit};
use actors::soft_arm::model::{
    FULL_PAYLOAD_G, ForwardModel, ModelKind, ModelSpec, TAU_RANGE_KPA, Weights,
};
use actors::soft_arm::paths::{TRAINING_POINTS, TRAINING_SPEEDS_M_S};
use actors::soft_arm::plant::PlantParams;
use actors::soft_arm::seeded;
use rand::RngExt;

/// Environments stepped together; TRPO's 1024 transitions are 1024 / `ENVS` steps of each.
const ENVS: usize = 8;
/// Babbling samples per payload.
const SAMPLES: usize = 2000;
/// The babbled payloads, g (the paper's).
const PAYLOADS: [f64; 3] = [0.0, 115.0, 165.0];
/// Updates before timing.
const WARMUP: usize = 2;
/// Timed updates.
const UPDATES: usize = 10;
/// Rounds of [`ENV_STEPS`] batched steps for the environment's rate.
const ENV_ROUNDS: usize = 5;
/// Batched steps (of all [`ENVS`] copies) per round.
const ENV_STEPS: usize = 500;

fn recordings() -> Vec<Recording> {
    let mut rng = seeded(11);
    PAYLOADS
        .into_iter()
        .map(|g| {
            babble(
                &PlantParams::default(),
                &MocapParams::default(),
                g,
                SAMPLES,
                DT_S,
                &mut rng,
            )
            .expect("babbling")
        })
        .collect()
}

/// The target folder (`…/target`, from `…/target/release/deps/soft_arm_trpo-…`).
fn target_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.ancestors().nth(3).map(Path::to_path_buf))
        .unwrap_or_else(std::env::temp_dir)
}

/// The LSTM, fitted once and cached at `path`.
fn lstm(spec: &ModelSpec, recs: &[Recording], path: &Path) -> Weights {
    if let Ok(bytes) = std::fs::read(path)
        && let Ok(w) = Weights::from_safetensors(&bytes, spec)
    {
        return w;
    }
    let config = FitConfig {
        max_epochs: 8,
        patience: 8,
        lr_patience: 4,
        learning_rate: 3e-3,
        ..FitConfig::default()
    };
    let t0 = Instant::now();
    let (w, report) = fit(spec, recs, &config, &mut seeded(12), 1, |_| {}).expect("fit");
    eprintln!(
        "fitted {} in {:.1} s: test ee error IQR {:.2}–{:.2} mm (persistence median {:.2} mm)",
        spec.architecture(),
        t0.elapsed().as_secs_f64(),
        report.ee_mm.p25,
        report.ee_mm.p75,
        report.persistence_mm.p50
    );
    std::fs::create_dir_all(path.parent().expect("parent")).expect("cache folder");
    std::fs::write(path, w.to_safetensors().expect("weights")).expect("write weights");
    w
}

/// What the Python peer needs besides the weights: the environment's constants and, per
/// babbled payload, the recorded rest and the end-effector points (its task space).
fn spaces_json(recs: &[Recording], weights: &Weights) -> String {
    // A probe: one recorded window of the 115 g recording and this side's prediction, which
    // the Python peer repeats with its model to show the two run the same network.
    let steps = weights.spec.steps();
    let window = &recs[1].samples[100..100 + steps];
    let taus: Vec<[f64; 6]> = window.iter().map(|s| s.tau_kpa).collect();
    let xs: Vec<[f64; 6]> = window.iter().map(|s| s.x()).collect();
    let next = ForwardModel::new(weights)
        .expect("model")
        .predict(recs[1].payload_g, &taus, &xs)
        .expect("probe");
    let spaces: Vec<serde_json::Value> = recs
        .iter()
        .map(|r| {
            let s = PayloadSpace::of(r);
            let ee: Vec<[f64; 3]> = r
                .samples
                .iter()
                .filter(|s| s.ee.iter().all(|v| v.is_finite()))
                .map(|s| s.ee)
                .collect();
            serde_json::json!({ "payload_g": s.payload_g, "rest": s.rest, "ee": ee })
        })
        .collect();
    serde_json::json!({
        "history": weights.spec.history,
        "probe": { "payload_g": recs[1].payload_g, "taus": taus, "xs": xs, "next": next },
        "obs_dim": OBS_DIM,
        "act_dim": ACT_DIM,
        "dt_s": DT_S,
        "voxel_m": VOXEL_M,
        "full_payload_g": FULL_PAYLOAD_G,
        "tau_range_kpa": TAU_RANGE_KPA,
        "training_points": TRAINING_POINTS,
        "training_speeds_m_s": [TRAINING_SPEEDS_M_S.0, TRAINING_SPEEDS_M_S.1],
        "spaces": spaces,
    })
    .to_string()
}

fn arm(weights: &Weights, recs: &[Recording]) -> LearnedArm {
    LearnedArm::new(
        ForwardModel::new(weights).expect("model"),
        weights.scaling().expect("scaling"),
        recs.iter().map(PayloadSpace::of).collect(),
        ENVS,
    )
    .expect("environment")
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Environment steps per second with uniform random actions: the median of the rounds.
fn env_rate(env: &mut LearnedArm) -> f64 {
    let mut rng = seeded(21);
    let n = env.num_envs();
    let mut obs = vec![0.0; n * OBS_DIM];
    let (mut rewards, mut dones) = (vec![0.0; n], vec![false; n]);
    let mut actions = vec![0.0f32; n * ACT_DIM];
    env.reset_all(&mut rng, &mut obs).expect("reset");
    let mut rates = Vec::with_capacity(ENV_ROUNDS);
    for _ in 0..ENV_ROUNDS {
        let t0 = Instant::now();
        for _ in 0..ENV_STEPS {
            for a in actions.iter_mut() {
                *a = rng.random_range(-1.0..=1.0);
            }
            VecEnv::step(
                env,
                &actions,
                &mut rng,
                Transition {
                    obs: &mut obs,
                    rewards: &mut rewards,
                    dones: &mut dones,
                },
            )
            .expect("step");
        }
        rates.push((ENV_STEPS * n) as f64 / t0.elapsed().as_secs_f64());
    }
    assert!(obs.iter().all(|v| v.is_finite()));
    median(&mut rates)
}

/// Median milliseconds of (collection, update, both) over the timed updates.
fn trpo_times(env: &mut LearnedArm) -> [f64; 3] {
    let mut trpo =
        Trpo::new(TrpoConfig::default(), OBS_DIM, ACT_DIM, &mut seeded(13)).expect("trpo");
    let mut rng = seeded(14);
    let mut collector = RolloutCollector::new(env, trpo.steps_per_env(env).expect("envs"));
    let (mut collect, mut update, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..WARMUP + UPDATES {
        let t0 = Instant::now();
        let mut sampler = trpo.policy().sampler().expect("sampler");
        collector
            .collect(&mut sampler, env, &mut rng)
            .expect("rollout");
        let t1 = Instant::now();
        let stats = trpo.update(collector.rollout(), &mut rng).expect("update");
        let t2 = Instant::now();
        assert!(stats.value_loss.is_finite());
        if k >= WARMUP {
            collect.push((t1 - t0).as_secs_f64() * 1e3);
            update.push((t2 - t1).as_secs_f64() * 1e3);
            total.push((t2 - t0).as_secs_f64() * 1e3);
        }
    }
    [
        median(&mut collect),
        median(&mut update),
        median(&mut total),
    ]
}

/// The Python peer's figures.
struct Peer {
    versions: String,
    threads: usize,
    env_steps_per_s: f64,
    ms: [f64; 3],
    probe_diff_m: Option<f64>,
}

/// Why the Python peer gave no timings.
#[derive(Debug, thiserror::Error)]
enum PeerError {
    /// The interpreter could not be started.
    #[error("{python}: {source}")]
    Spawn {
        python: String,
        source: std::io::Error,
    },
    /// The script failed; its last line of stderr.
    #[error("{python}: {last}")]
    Failed { python: String, last: String },
    /// No JSON line on stdout.
    #[error("no JSON line from the script")]
    NoJson,
    /// The JSON line did not parse.
    #[error("the script's JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A field is missing.
    #[error("no `{0}` in the script's JSON")]
    Missing(String),
}

fn python_peer(dir: &Path, threads: usize) -> Result<Peer, PeerError> {
    let python = std::env::var("SOFT_ARM_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/soft_arm_sb3.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg("--dir")
        .arg(dir)
        .args(["--envs", &ENVS.to_string()])
        .args(["--threads", &threads.to_string()])
        .args(["--warmup", &WARMUP.to_string()])
        .args(["--updates", &UPDATES.to_string()])
        .args(["--env-rounds", &ENV_ROUNDS.to_string()])
        .args(["--env-steps", &ENV_STEPS.to_string()])
        .output()
        .map_err(|source| PeerError::Spawn {
            python: python.clone(),
            source,
        })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(PeerError::Failed {
            python,
            last: err.lines().last().unwrap_or("failed").to_owned(),
        });
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .ok_or(PeerError::NoJson)?;
    let v: serde_json::Value = serde_json::from_str(line)?;
    let f = |k: &str| {
        v[k].as_f64()
            .ok_or_else(|| PeerError::Missing(k.to_owned()))
    };
    Ok(Peer {
        versions: v["versions"].as_str().unwrap_or("?").to_owned(),
        threads: v["threads"].as_u64().unwrap_or(0) as usize,
        env_steps_per_s: f("env_steps_per_s")?,
        ms: [f("rollout_ms")?, f("train_ms")?, f("update_ms")?],
        probe_diff_m: v["probe_max_abs_diff_m"].as_f64(),
    })
}

fn main() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: the first statement of `main`, before any thread exists.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    let threads = candle_core::utils::get_num_threads();
    let dir = target_dir().join("soft_arm_trpo");
    let recs = recordings();
    let spec = ModelSpec::paper(ModelKind::Lstm, 3);
    let weights = lstm(&spec, &recs, &dir.join("lstm.safetensors"));
    std::fs::write(dir.join("spaces.json"), spaces_json(&recs, &weights)).expect("write spaces");

    let rate = env_rate(&mut arm(&weights, &recs));
    let ms = trpo_times(&mut arm(&weights, &recs));
    let peer = python_peer(&dir, threads);

    println!(
        "TRPO in the learned LSTM arm ({}, {ENVS} environments; Table II: 1024 transitions per update), {threads} thread(s) for candle\n",
        spec.architecture()
    );
    println!(
        "| side | env steps/s (random actions) | rollout ms (1024 steps) | train ms | ms per TRPO update |\n|---|---:|---:|---:|---:|"
    );
    println!(
        "| Rust (ours) | {rate:.0} | {:.1} | {:.1} | {:.1} |",
        ms[0], ms[1], ms[2]
    );
    match &peer {
        Ok(p) => {
            println!(
                "| PyTorch, sb3-contrib TRPO ({}; {} thread(s)) | {:.0} | {:.1} | {:.1} | {:.1} |",
                p.versions, p.threads, p.env_steps_per_s, p.ms[0], p.ms[1], p.ms[2]
            );
            println!(
                "| ratio (ours faster by) | {:.1}× | {:.1}× | {:.1}× | {:.1}× |",
                rate / p.env_steps_per_s,
                p.ms[0] / ms[0],
                p.ms[1] / ms[1],
                p.ms[2] / ms[2]
            );
        }
        Err(e) => println!("\nPyTorch comparison skipped: {e}"),
    }
    if let Ok(Some(d)) = peer.as_ref().map(|p| p.probe_diff_m) {
        println!(
            "\nThe same network: a recorded window's prediction differs by at most {:.1e} m between the two sides.",
            d
        );
    }
    println!(
        "\nMedians: env steps/s of {ENV_ROUNDS} rounds of {ENV_STEPS} batched steps; update times of {UPDATES} updates after {WARMUP} warm-up."
    );
}
