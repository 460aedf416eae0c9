//! Per-call time of the allocation-free engines against candle's forward on the same weights:
//! the H₂Arm GRU policies (CDL, MDL), an LSTM and an MLP.
//!
//! Each figure is the median, over rounds, of the mean time per call within a round (a round
//! is enough calls to last ~2 ms), after a warm-up. candle runs its best CPU forward: the input
//! tensor built once and reused, plain tensors (no `Var`, so no graph is recorded), candle-nn's
//! layers. For the GRUs the training network `CandleGru` (which holds `Var`s) is timed too, and
//! the ratio is against the faster of the two. Every pair is first checked to compute the same
//! outputs.
//!
//! Run: `cargo bench -p actors --bench inference`

use std::hint::black_box;
use std::time::Instant;

use actors::h2arm::gru::{CandleGru, GruInference, ModelSpec, Normalisation, OutputKind};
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
    let net =
        CandleGru::new(&spec, &mut rng, &Normalisation::identity(out_dim)).expect("training net");
    let weights = net.weights(1).expect("weights");
    let bytes = weights.to_safetensors(&spec).expect("serialise");
    let sizes = LstmSpec {
        input: 3,
        hidden,
        layers,
        output: out_dim,
    };
    let stack = CandleGruStack::from_safetensors(&bytes, &sizes).expect("candle-nn net");
    let mut engine = GruInference::new(&spec, weights);
    let errors = [
        [0.09, -0.07, 0.13],
        [0.08, -0.06, 0.12],
        [0.07, -0.05, 0.11],
    ];
    let flat: Vec<f32> = errors.iter().flatten().map(|v| *v as f32).collect();
    let x = Tensor::from_slice(&flat, (1, 3, 3), &Device::Cpu).expect("x");
    let mut out = vec![0.0f64; out_dim];
    engine.forward(&errors, &mut out);
    let ours: Vec<f32> = out.iter().map(|v| *v as f32).collect();
    assert_same(&ours, &to_vec(stack.forward(&x)), name);
    assert_same(&ours, &to_vec(net.forward(&x)), name);
    Row {
        name: name.into(),
        ours: time(|| engine.forward(black_box(&errors), &mut out)),
        candle_nn: time(|| {
            black_box(stack.forward(black_box(&x)).expect("forward"));
        }),
        candle_training: Some(time(|| {
            black_box(net.forward(black_box(&x)).expect("forward"));
        })),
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
    println!(
        "| network | ours | candle-nn forward | candle training net (Vars) | candle (best) / ours |"
    );
    println!("|---|---:|---:|---:|---:|");
    for r in &rows {
        let best = r
            .candle_training
            .map_or(r.candle_nn, |t| t.min(r.candle_nn));
        println!(
            "| {} | {} | {} | {} | {:.1}× |",
            r.name,
            us(r.ours),
            us(r.candle_nn),
            r.candle_training.map_or("—".into(), us),
            best / r.ours
        );
    }
    let met = |ok: bool| if ok { "met" } else { "NOT met" };
    let ratio_ok = rows.iter().all(|r| {
        let best = r
            .candle_training
            .map_or(r.candle_nn, |t| t.min(r.candle_nn));
        best / r.ours >= 3.0
    });
    println!();
    println!(
        "goal CDL ≤ 10 µs per decision: {}",
        met(rows[0].ours <= 10e-6)
    );
    println!(
        "goal MDL ≤ 1 ms per decision: {}",
        met(rows[1].ours <= 1e-3)
    );
    println!(
        "goal ≥ 3× faster than candle's forward, every row: {}",
        met(ratio_ok)
    );
}
