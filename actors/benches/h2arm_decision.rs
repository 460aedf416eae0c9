//! The controller's decision time: a BSP plan against one forward pass of the GRU policies,
//! measured in the same run on the same machine. The GRUs are timed twice: on the whole window,
//! and as the policy runs them, on a window whose first `l − 1` steps were prepared after the
//! previous action (each decision timed alone, the next window prepared untimed between them).
//!
//! Run: `cargo bench -p actors --bench h2arm_decision`

use std::hint::black_box;
use std::time::Instant;

use actors::h2arm::bsp::belief::{PlannerConfig, plan};
use actors::h2arm::gru::{self, ModelSpec, OutputKind};
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;

fn time<F: FnMut()>(mut f: F, iters: usize) -> f64 {
    for _ in 0..iters.min(10) {
        f();
    }
    let start = Instant::now();
    for _ in 0..iters {
        f();
    }
    start.elapsed().as_secs_f64() / iters as f64
}

fn main() {
    let cfg = PlannerConfig::default();
    let starts = [
        Vector3::new(0.09, -0.07, 0.13),
        Vector3::new(-0.11, 0.05, 0.10),
        Vector3::new(0.05, 0.06, 0.15),
        Vector3::new(-0.04, -0.08, 0.12),
    ];
    let cov = Matrix3::from_diagonal(&Vector3::new(4e-4, 4e-4, 1e-3));
    let mut k = 0;
    let bsp_plan = time(
        || {
            k = (k + 1) % starts.len();
            black_box(plan(black_box(&starts[k]), &cov, &cfg, 1e-4));
        },
        200,
    );
    let errors = [
        [0.09, -0.07, 0.13],
        [0.08, -0.06, 0.12],
        [0.07, -0.05, 0.11],
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut rows = Vec::new();
    for (name, layers, hidden, output) in [
        ("CDL 2×50", 2, 50, OutputKind::Cartesian),
        ("MDL 5×500", 5, 500, OutputKind::Motor),
    ] {
        let spec = ModelSpec {
            name: "m".into(),
            layers,
            hidden,
            regressor: 3,
            output,
        };
        let net = spec
            .network(&mut rng, &gru::identity(spec.output_dim()))
            .expect("net");
        let mut engine = gru::engine(&spec.weights(&net, 1).expect("weights")).expect("engine");
        let mut out = vec![0.0; spec.output_dim()];
        let t = time(
            || {
                engine
                    .forward(black_box(&errors), &mut out)
                    .expect("forward")
            },
            if layers > 2 { 200 } else { 20_000 },
        );
        // As the policy ticks: decide (timed), then prepare the next window (not timed).
        let mut window = errors.to_vec();
        let mut decisions = Vec::new();
        for i in 0..if layers > 2 { 220 } else { 2_020 } {
            let t0 = Instant::now();
            engine
                .forward(black_box(&window), &mut out)
                .expect("forward");
            if i >= 20 {
                decisions.push(t0.elapsed().as_secs_f64());
            }
            engine.prepare_next(&window[1..]).expect("prepare");
            let last = window[2];
            window.rotate_left(1);
            window[2] = [last[0] * 0.97, last[1] * 0.97, last[2] * 0.98];
        }
        let prepared = decisions.iter().sum::<f64>() / decisions.len() as f64;
        rows.push((name, t, prepared));
    }
    println!("| controller decision | time per step | BSP plan / this |");
    println!("|---|---:|---:|");
    println!(
        "| BSP: plan (direct transcription, {} waypoints) | {:.3} ms | 1.0× |",
        cfg.horizon,
        bsp_plan * 1e3
    );
    for (name, t, prepared) in rows {
        println!(
            "| GRU {name} forward (l = 3), whole window | {:.1} µs | {:.2}× |",
            t * 1e6,
            bsp_plan / t
        );
        println!(
            "| GRU {name} forward (l = 3), window prepared | {:.1} µs | {:.2}× |",
            prepared * 1e6,
            bsp_plan / prepared
        );
    }
}
