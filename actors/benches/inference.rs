//! Per-call time of the allocation-free engines against candle's forward on the same weights:
//! the H₂Arm GRU policies (CDL, MDL), an LSTM and an MLP.
//!
//! Each figure is the median, over rounds, of the mean time per call within a round (a round
//! is enough calls to last ~2 ms), after a warm-up. candle runs its best CPU forward: the input
//! tensor built once and reused, plain tensors (no `Var`, so no graph is recorded), candle-nn's
//! layers. For the GRUs the training network `GruNet` (which holds `Var`s) is timed too, and
//! the ratio is against the faster of the two. Every pair is first checked to compute the same
//! outputs.
//!
//! The GRU policies are also timed as the policy actor runs them: a decision on a window whose
//! first `l − 1` steps were prepared after the previous action (`GruInference::prepare_next`),
//! then the preparation of the next window — a run of shifting windows, each call timed alone,
//! the median reported. The decision is the latency from observation to action; the
//! preparation is the rest of the tick's work.
//!
//! Run: `cargo bench -p actors --bench inference`

use std::hint::black_box;
use std::time::Instant;

use actors::h2arm::gru::{self, GruInference, ModelSpec, OutputKind};
use actors::nn::reference::{self, CandleGruStack, CandleLstm, CandleMlp};
use actors::nn::{Activation, LstmInference, LstmSpec, MlpInference, MlpSpec};
use candle_core::{Device, Tensor};
use rand::SeedableRng;

/// Median seconds per call of `f`.
fn time<F: FnMut()>(mut f: F) -> f64 {
    let start = Instant::now();
    let mut warm = 0;
    while warm < 20 || start.elapsed().as_secs_f64() < 0.05 {
        f();
        warm += 1;
    }
    let once = start.elapsed().as_secs_f64() / f64::from(warm);
    let per_round = ((2e-3 / once) as usize).max(1);
    let mut rounds: Vec<f64> = (0..41)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_round {
                f();
            }
            t.elapsed().as_secs_f64() / per_round as f64
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    rounds[rounds.len() / 2]
}

fn assert_same(ours: &[f32], candle: &[f32], what: &str) {
    for (a, b) in ours.iter().zip(candle) {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs().max(1.0),
            "{what}: {a} vs {b}"
        );
    }
}

fn to_vec(t: candle_core::Result<Tensor>) -> Vec<f32> {
    t.and_then(|t| t.flatten_all()?.to_vec1::<f32>())
        .expect("candle forward")
}

struct Row {
    name: String,
    ours: f64,
    candle_nn: f64,
    candle_training: Option<f64>,
    /// Decision on a prepared window, and the preparation after it.
    prepared: Option<(f64, f64)>,
}

/// Median seconds of a decision on a prepared window and of preparing the next window, over a
/// run of shifting windows (each call timed alone).
fn decision_cycle(engine: &mut GruInference, first: &[[f64; 3]], out: &mut [f64]) -> (f64, f64) {
    let mut window = first.to_vec();
    let (mut decide, mut prepare) = (Vec::new(), Vec::new());
    for i in 0..421 {
        let t0 = Instant::now();
        engine.forward(black_box(&window), out).expect("forward");
        let t1 = Instant::now();
        engine
            .prepare_next(black_box(&window[1..]))
            .expect("prepare");
        let t2 = Instant::now();
        if i >= 20 {
            decide.push((t1 - t0).as_secs_f64());
            prepare.push((t2 - t1).as_secs_f64());
        }
        let last = window[window.len() - 1];
        window.rotate_left(1);
        let k = window.len() - 1;
        window[k] = [last[0] * 0.97, last[1] * 0.97, last[2] * 0.98];
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(&mut decide), median(&mut prepare))
}

fn gru_row(name: &str, layers: usize, hidden: usize, output: OutputKind) -> Row {
    let spec = ModelSpec {
        name: "m".into(),
        layers,
        hidden,
        regressor: 3,
        output,
    };
    let out_dim = spec.output_dim();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let net = spec
        .network(&mut rng, &gru::identity(out_dim))
        .expect("training net");
    let weights = spec.weights(&net, 1).expect("weights");
    let bytes = weights.to_safetensors().expect("serialise");
    let sizes = LstmSpec {
        input: 3,
        hidden,
        layers,
        output: out_dim,
    };
    let stack = CandleGruStack::from_safetensors(&bytes, &sizes).expect("candle-nn net");
    let mut engine = gru::engine(&weights).expect("engine");
    let errors = [
        [0.09, -0.07, 0.13],
        [0.08, -0.06, 0.12],
        [0.07, -0.05, 0.11],
    ];
    let flat: Vec<f32> = errors.iter().flatten().map(|v| *v as f32).collect();
    let x = Tensor::from_slice(&flat, (1, 3, 3), &Device::Cpu).expect("x");
    let mut out = vec![0.0f64; out_dim];
    engine.forward(&errors, &mut out).expect("forward");
    let ours: Vec<f32> = out.iter().map(|v| *v as f32).collect();
    assert_same(&ours, &to_vec(stack.forward(&x)), name);
    assert_same(&ours, &to_vec(net.forward(&x)), name);
    // A decision on a prepared window computes the same bits.
    engine.prepare_next(&errors[1..]).expect("prepare");
    let mut prepared = vec![0.0f64; out_dim];
    engine.forward(&errors, &mut prepared).expect("forward");
    assert_eq!(prepared, out, "{name}: prepared window");
    let cycle = decision_cycle(&mut engine, &errors, &mut prepared);
    // The whole window each time: another window's preparation is never used.
    engine.prepare_next(&[[1.0; 3]; 2]).expect("prepare");
    Row {
        name: name.into(),
        ours: time(|| {
            engine
                .forward(black_box(&errors), &mut out)
                .expect("forward")
        }),
        candle_nn: time(|| {
            black_box(stack.forward(black_box(&x)).expect("forward"));
        }),
        candle_training: Some(time(|| {
            black_box(net.forward(black_box(&x)).expect("forward"));
        })),
        prepared: Some(cycle),
    }
}

fn lstm_row() -> Row {
    let spec = LstmSpec {
        input: 3,
        hidden: 64,
        layers: 2,
        output: 3,
    };
    let steps = 10;
    let bytes = reference::to_safetensors(&reference::random_lstm(&spec, 1).expect("weights"))
        .expect("serialise");
    let candle = CandleLstm::from_safetensors(&bytes, &spec).expect("candle net");
    let mut engine = LstmInference::from_safetensors(&bytes, &spec).expect("engine");
    let xs: Vec<f32> = (0..steps * spec.input)
        .map(|i| (i as f32 * 0.7).sin())
        .collect();
    let x = Tensor::from_slice(&xs, (1, steps, spec.input), &Device::Cpu).expect("x");
    let mut out = [0.0; 3];
    engine.forward_sequence(&xs, &mut out).expect("forward");
    assert_same(&out, &to_vec(candle.forward(&x)), "LSTM");
    Row {
        name: format!("LSTM 2×64 (l = {steps})"),
        ours: time(|| {
            engine
                .forward_sequence(black_box(&xs), &mut out)
                .expect("forward");
        }),
        candle_nn: time(|| {
            black_box(candle.forward(black_box(&x)).expect("forward"));
        }),
        candle_training: None,
        prepared: None,
    }
}

fn mlp_row() -> Row {
    let spec = MlpSpec {
        sizes: vec![3, 64, 64, 64, 3],
        activation: Activation::Tanh,
    };
    let bytes = reference::to_safetensors(&reference::random_mlp(&spec, 1).expect("weights"))
        .expect("serialise");
    let candle = CandleMlp::from_safetensors(&bytes, &spec).expect("candle net");
    let mut engine = MlpInference::from_safetensors(&bytes, &spec).expect("engine");
    let input = [0.3, -0.2, 0.5];
    let x = Tensor::from_slice(&input, (1, 3), &Device::Cpu).expect("x");
    let mut out = [0.0; 3];
    engine.forward(&input, &mut out).expect("forward");
    assert_same(&out, &to_vec(candle.forward(&x)), "MLP");
    Row {
        name: "MLP 3-64-64-64-3 tanh".into(),
        ours: time(|| {
            engine
                .forward(black_box(&input), &mut out)
                .expect("forward")
        }),
        candle_nn: time(|| {
            black_box(candle.forward(black_box(&x)).expect("forward"));
        }),
        candle_training: None,
        prepared: None,
    }
}

fn us(t: f64) -> String {
    if t < 1e-4 {
        format!("{:.2} µs", t * 1e6)
    } else {
        format!("{:.0} µs", t * 1e6)
    }
}

fn main() {
    let rows = [
        gru_row("H₂Arm CDL: GRU 2×50 (l = 3)", 2, 50, OutputKind::Cartesian),
        gru_row("H₂Arm MDL: GRU 5×500 (l = 3)", 5, 500, OutputKind::Motor),
        lstm_row(),
        mlp_row(),
    ];
    let best = |r: &Row| {
        r.candle_training
            .map_or(r.candle_nn, |t| t.min(r.candle_nn))
    };
    println!(
        "| network | ours, whole window | ours, decision on a prepared window | ours, preparing the next | candle-nn forward | candle training net (Vars) | candle (best) / ours whole | candle (best) / ours decision |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for r in &rows {
        let (decision, ahead, ratio) = match r.prepared {
            Some((d, a)) => (us(d), us(a), format!("{:.1}×", best(r) / d)),
            None => ("—".into(), "—".into(), "—".into()),
        };
        println!(
            "| {} | {} | {decision} | {ahead} | {} | {} | {:.1}× | {ratio} |",
            r.name,
            us(r.ours),
            us(r.candle_nn),
            r.candle_training.map_or("—".into(), us),
            best(r) / r.ours,
        );
    }
    let met = |ok: bool| if ok { "met" } else { "NOT met" };
    // The decision: observation to action (on a prepared window where the engine has one).
    let decision = |r: &Row| r.prepared.map_or(r.ours, |p| p.0);
    println!();
    println!(
        "goal CDL ≤ 10 µs per decision: {} (whole window: {})",
        met(decision(&rows[0]) <= 10e-6),
        met(rows[0].ours <= 10e-6)
    );
    println!(
        "goal MDL ≤ 1 ms per decision: {} (whole window: {})",
        met(decision(&rows[1]) <= 1e-3),
        met(rows[1].ours <= 1e-3)
    );
    println!(
        "goal ≥ 3× faster than candle's forward per decision, every row: {} (whole window: {})",
        met(rows.iter().all(|r| best(r) / decision(r) >= 3.0)),
        met(rows.iter().all(|r| best(r) / r.ours >= 3.0))
    );
}
