//! The ground robot's realtime path: the decision time per scan of the ConvNet → LSTM policy
//! (the full study's network: `NetParams::default()` over 1081 beams), next to the same
//! network in PyTorch where it installs; and the simulation's own costs (one LIDAR scan, one
//! car step).
//!
//! `cargo bench -p actors --bench ground_robot` prints a table of medians and 99th
//! percentiles over [`DECISIONS`] decisions after [`WARMUP`]. The policy's weights are drawn
//! at random (the time does not depend on their values, only on the network's sizes, which
//! are the study's); the scans are the LIDAR's, cast along track 1. Where `python3` (or
//! `GROUND_ROBOT_PYTHON`) can import torch and safetensors, `bench/ground_robot_torch.py`
//! loads the *same* policy file and times the same decision (one thread, `torch.no_grad`,
//! the LSTM stepped with its state kept); the ratio is printed. Training times of each method
//! are the full study's (the trainer prints them; `docs/ground_robot.md` has the figures).

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use actors::ground_robot::seeded;
use actors::ground_robot::steering::{NetParams, PolicySpec, SteeringPolicy};
use actors::ground_robot::world::car::{Car, CarParams};
use actors::ground_robot::world::lidar::{self, LidarParams};
use actors::ground_robot::world::track::Track;
use actors::nn::{Architecture, Weights};
use rand::RngExt;

/// Decisions before timing.
const WARMUP: usize = 200;
/// Timed decisions.
const DECISIONS: usize = 4000;

fn percentiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

fn policy_file(spec: &PolicySpec) -> Vec<u8> {
    let mut rng = seeded(5);
    let tensors: HashMap<String, Vec<f32>> = spec
        .tensor_shapes()
        .into_iter()
        .map(|(name, shape)| {
            let n: usize = shape.iter().product();
            let fan = shape.iter().skip(1).product::<usize>().max(1) as f32;
            let bound = 1.0 / fan.sqrt();
            let v = (0..n)
                .map(|_| (rng.random::<f32>() * 2.0 - 1.0) * bound)
                .collect();
            (name, v)
        })
        .collect();
    Weights {
        spec: spec.clone(),
        tensors,
        version: 1,
    }
    .to_safetensors()
    .expect("a policy file")
}

fn main() {
    let lp = LidarParams::default();
    let net = NetParams::default();
    let spec = PolicySpec {
        beams: lp.beams,
        net: net.clone(),
    };
    let track = Track::new(0).expect("track");
    let cp = CarParams::default();
    let mut rng = seeded(9);
    let mut scans = Vec::new();
    let mut scan_us = Vec::new();
    let mut raw = vec![0.0f32; lp.beams];
    for k in 0..WARMUP + DECISIONS {
        let s = track.length() * k as f64 / (WARMUP + DECISIONS) as f64;
        let pose = Car::new(track.pose_at(s, 0.0, 0.0)).lidar_pose(&cp);
        let t = Instant::now();
        lidar::scan(&lp, track.walls(), pose, &mut rng, &mut raw).expect("scan");
        scan_us.push(t.elapsed().as_secs_f64() * 1e6);
        scans.push(raw.clone());
    }
    let file = policy_file(&spec);
    let mut policy =
        SteeringPolicy::from_file(&file, lp.beams, &net, lp.max_range_m as f32).expect("policy");
    let mut decide_us = Vec::new();
    let mut classes = 0usize;
    for (k, s) in scans.iter().enumerate() {
        let t = Instant::now();
        classes += policy.decide(s).expect("decides");
        if k >= WARMUP {
            decide_us.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    let mut car = Car::new(track.start());
    let mut step_us = Vec::new();
    for k in 0..DECISIONS {
        let t = Instant::now();
        car.step(&cp, 0.1 * ((k % 7) as f64 - 3.0), 1.0, 0.01);
        step_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let (d50, d99) = percentiles(decide_us);
    let (s50, s99) = percentiles(scan_us[WARMUP..].to_vec());
    let (c50, c99) = percentiles(step_us);
    let peer_scans = &scans[WARMUP..WARMUP + 1000.min(DECISIONS)];
    let mut fresh =
        SteeringPolicy::from_file(&file, lp.beams, &net, lp.max_range_m as f32).expect("policy");
    let checksum: usize = peer_scans
        .iter()
        .map(|s| fresh.decide(s).expect("decides"))
        .sum();
    let torch = python_peer(&file, peer_scans, &net, checksum);

    println!(
        "ground robot realtime path ({} beams, {}; checksum {classes})",
        lp.beams,
        spec.architecture()
    );
    println!("{:<44} | {:>11} | {:>11}", "", "median, µs", "p99, µs");
    println!(
        "{:<44} | {d50:>11.1} | {d99:>11.1}",
        "policy decision (ConvNet features + LSTM step)"
    );
    match &torch {
        Ok((t50, t99, versions)) => {
            println!(
                "{:<44} | {t50:>11.1} | {t99:>11.1}",
                "  the same in PyTorch (1 thread, no_grad)"
            );
            println!(
                "{:<44} | {:>11.2} |",
                "  PyTorch / Rust (median)",
                t50 / d50
            );
            println!("  ({versions})");
        }
        Err(why) => println!("  PyTorch peer not run: {why}"),
    }
    println!(
        "{:<44} | {s50:>11.1} | {s99:>11.1}",
        "LIDAR scan (1081 rays, noise, dropouts)"
    );
    println!(
        "{:<44} | {c50:>11.2} | {c99:>11.2}",
        "car step (bicycle, servo, speed loop)"
    );
    println!("goal: a decision within 100 µs; at the 40 Hz scan rate the budget is 25 000 µs");
}

/// The PyTorch side: median and p99 µs per decision, and its versions line.
fn python_peer(
    file: &[u8],
    scans: &[Vec<f32>],
    net: &NetParams,
    checksum: usize,
) -> Result<(f64, f64, String), String> {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ground_robot_bench");
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("policy.safetensors"), file).map_err(|e| e.to_string())?;
    let flat: Vec<u8> = scans
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(dir.join("scans.f32"), flat).map_err(|e| e.to_string())?;
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bench/ground_robot_torch.py");
    let python = std::env::var("GROUND_ROBOT_PYTHON").unwrap_or_else(|_| "python3".into());
    let channels: Vec<String> = net.channels.iter().map(usize::to_string).collect();
    let out = Command::new(&python)
        .arg(&script)
        .arg("--dir")
        .arg(&dir)
        .args(["--channels", &channels.join(",")])
        .args([
            "--kernel",
            &net.kernel.to_string(),
            "--stride",
            &net.stride.to_string(),
        ])
        .args([
            "--pool",
            &net.pool.to_string(),
            "--features",
            &net.features.to_string(),
        ])
        .args(["--hidden", &net.hidden.to_string(), "--beams", "1081"])
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(err.lines().last().unwrap_or("failed").to_owned());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut lines = text.lines();
    let versions = lines.next().unwrap_or("").to_owned();
    let nums: Vec<f64> = lines
        .next()
        .unwrap_or("")
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    match nums.as_slice() {
        [a, b, sum] if *sum as usize == checksum => Ok((*a, *b, versions)),
        [_, _, sum] => Err(format!(
            "PyTorch chose other classes (checksum {sum} against {checksum}): not the same network"
        )),
        _ => Err(format!("unexpected output: {text}")),
    }
}
