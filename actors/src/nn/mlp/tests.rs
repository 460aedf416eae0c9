//! Tests of [`super`]: each form agrees with candle and with PyTorch, every kernel computes
//! the same bits, and bad files and calls are refused with the reason.
use super::*;
use crate::nn::dense::{Dense, Rows};
use crate::nn::reference::{self, CandleMlp};
use crate::nn::tensors::TensorError;
use crate::nn::{Trainable, assert_close};
use candle_core::{Device, Tensor};
use rand::SeedableRng;

#[test]
fn equals_candle_forward_on_weights_candle_wrote() {
    let mut seed = 0;
    for activation in [Activation::Tanh, Activation::Relu, Activation::Elu] {
        for sizes in [
            vec![3, 3],
            vec![3, 64, 64, 64, 3],
            vec![7, 13, 5],
            vec![33, 50, 17, 1],
        ] {
            seed += 1;
            let spec = MlpSpec { sizes, activation };
            let tensors = reference::random_mlp(&spec, seed).expect("weights");
            let bytes = reference::to_safetensors(&tensors).expect("serialise");
            let candle = CandleMlp::from_safetensors(&bytes, &spec).expect("candle net");
            let mut engine = MlpInference::from_safetensors(&bytes, &spec).expect("engine");
            let n_in = spec.sizes[0];
            let n_out = spec.output();
            let batch = 4;
            let xs: Vec<f32> = (0..batch * n_in)
                .map(|i| ((i * 37 + seed as usize) % 41) as f32 / 10.0 - 2.0)
                .collect();
            let x = Tensor::from_slice(&xs, (batch, n_in), &Device::Cpu).expect("x");
            let want = candle
                .forward(&x)
                .and_then(|y| y.flatten_all()?.to_vec1::<f32>())
                .expect("candle forward");
            let mut got = vec![0.0; n_out];
            let widest = engine.mlp.widest();
            let (mut a, mut b_buf) = (vec![0.0; widest], vec![0.0; widest]);
            let mut portable = vec![0.0; padded(n_out)];
            for b in 0..batch {
                let x = &xs[b * n_in..(b + 1) * n_in];
                engine.forward(x, &mut got).expect("forward");
                let what = format!("{spec:?}, sample {b}");
                assert_close(&got, &want[b * n_out..(b + 1) * n_out], &what);
                portable_forward(&engine.mlp, x, &mut a, &mut b_buf, &mut portable);
                assert_eq!(
                    got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    portable[..n_out]
                        .iter()
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                );
            }
        }
    }
}

#[test]
fn bad_files_and_calls_are_refused() {
    let spec = MlpSpec {
        sizes: vec![4, 10, 2],
        activation: Activation::Tanh,
    };
    let tensors = reference::random_mlp(&spec, 9).expect("weights");
    let bytes = reference::to_safetensors(&tensors).expect("serialise");
    let load = |b: &[u8], s: &MlpSpec| MlpInference::from_safetensors(b, s).err();
    assert!(matches!(
        load(&bytes[..30], &spec),
        Some(WeightsError::Tensor(TensorError::NotSafetensors(_)))
    ));
    let wider = MlpSpec {
        sizes: vec![4, 11, 2],
        ..spec.clone()
    };
    assert!(matches!(
        load(&bytes, &wider),
        Some(WeightsError::Tensor(TensorError::Shape { name, .. })) if name == "net.0.weight"
    ));
    let deeper = MlpSpec {
        sizes: vec![4, 10, 2, 2],
        ..spec.clone()
    };
    assert!(matches!(
        load(&bytes, &deeper),
        Some(WeightsError::Tensor(TensorError::Missing { name })) if name == "net.4.weight"
    ));
    let mut nan = tensors;
    let w = Tensor::from_slice(&[f32::NAN; 20], (2, 10), &Device::Cpu).expect("w");
    nan.insert("net.2.weight".into(), w);
    assert!(matches!(
        load(&reference::to_safetensors(&nan).expect("serialise"), &spec),
        Some(WeightsError::Tensor(TensorError::NonFinite { name, index: 0 })) if name == "net.2.weight"
    ));
    for sizes in [vec![4], vec![4, 0, 2]] {
        let spec = MlpSpec {
            sizes,
            ..spec.clone()
        };
        assert!(matches!(load(&bytes, &spec), Some(WeightsError::Spec(_))));
    }
    let mut engine = MlpInference::from_safetensors(&bytes, &spec).expect("engine");
    assert_eq!(
        engine.forward(&[0.0; 3], &mut [0.0; 2]),
        Err(ShapeError::Input {
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        engine.forward(&[0.0; 4], &mut [0.0; 1]),
        Err(ShapeError::Output {
            expected: 2,
            got: 1
        })
    );
}

#[derive(serde::Deserialize)]
struct Fixture {
    sizes: Vec<usize>,
    activation: String,
    /// `[batch, input]`.
    x: Vec<Vec<f32>>,
    /// `[batch, output]`: PyTorch's outputs.
    y: Vec<Vec<f32>>,
}

#[test]
fn reproduces_pytorch() {
    let fixture: Fixture =
        serde_json::from_str(include_str!("../fixtures/mlp.json")).expect("fixture");
    assert_eq!(fixture.activation, "tanh");
    let spec = MlpSpec {
        sizes: fixture.sizes,
        activation: Activation::Tanh,
    };
    let bytes = include_bytes!("../fixtures/mlp.safetensors");
    let mut engine = MlpInference::from_safetensors(bytes, &spec).expect("engine");
    let candle = CandleMlp::from_safetensors(bytes, &spec).expect("candle net");
    let mut out = vec![0.0; spec.output()];
    for (b, (x, y)) in fixture.x.iter().zip(&fixture.y).enumerate() {
        engine.forward(x, &mut out).expect("forward");
        assert_close(&out, y, &format!("sample {b}"));
        let t = Tensor::from_slice(x, (1, x.len()), &Device::Cpu).expect("x");
        let want = candle
            .forward(&t)
            .and_then(|y| y.flatten_all()?.to_vec1::<f32>())
            .expect("candle forward");
        assert_close(&want, y, &format!("candle, sample {b}"));
    }
}

/// One row through every layer in plain loops (the portable build), as [`Mlp::forward`] does.
fn portable_forward(mlp: &Mlp, x: &[f32], a: &mut [f32], b: &mut [f32], out: &mut [f32]) {
    let last = mlp.layers.len() - 1;
    let act = Some(mlp.spec.activation);
    let mut src = x.to_vec();
    for (k, layer) in mlp.layers.iter().enumerate() {
        let n = layer.output;
        let dst: &mut [f32] = if k == last {
            &mut *out
        } else if k % 2 == 0 {
            &mut *a
        } else {
            &mut *b
        };
        let act = if k == last { None } else { act };
        layer.forward_portable(Rows::new(1, &src, src.len()), act, &mut dst[..n]);
        src = dst[..n].to_vec();
    }
}

#[test]
fn batched_inference_matches_candle() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let spec = MlpSpec::new(70, &[64, 32, 16], 67, Activation::Elu);
    let net = MlpNet::new(&spec, &mut rng, 1.0).expect("net");
    let mlp = Mlp::from_tensors(&net.tensors().expect("tensors"), "net", &spec).expect("spec");
    // Whole blocks of rows and rows left over, for every layer width.
    for rows in [1, 5, 21] {
        let x: Vec<f32> = (0..rows * 70)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        let want = net
            .forward(&Tensor::from_vec(x.clone(), (rows, 70), &Device::Cpu).expect("x"))
            .and_then(|t| t.to_vec2::<f32>())
            .expect("forward");
        let w = mlp.widest();
        let (mut a, mut b, mut out) = (
            vec![0.0; rows * w],
            vec![0.0; rows * w],
            vec![0.0; rows * 72],
        );
        mlp.forward(Rows::new(rows, &x, 70), &mut a, &mut b, &mut out);
        for r in 0..rows {
            for j in 0..67 {
                assert!(
                    (out[r * 72 + j] - want[r][j]).abs() < 1e-5,
                    "{rows} rows: row {r} out {j}"
                );
            }
            assert!(out[r * 72 + 67..r * 72 + 72].iter().all(|v| *v == 0.0));
        }
    }
}

/// The kernel this CPU selects computes the portable code's bits, with and without a per-row
/// bias and with each activation, so a run repeats on every machine.
#[test]
fn every_kernel_computes_the_same_bits() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for out_width in [16, 32, 64, 72] {
        let spec = MlpSpec::new(67, &[], out_width, Activation::Elu);
        let net = MlpNet::new(&spec, &mut rng, 1.0).expect("net");
        let mlp = Mlp::from_tensors(&net.tensors().expect("tensors"), "net", &spec).expect("spec");
        let layer: &Dense = &mlp.layers[0];
        let n = layer.output;
        for rows in [1, 4, 7, 13] {
            // Wide enough that every activation's exponential meets its clamps.
            let x: Vec<f32> = (0..rows * 67)
                .map(|i| ((i * 53 % 97) as f32 / 2.0) - 24.0)
                .collect();
            let row_bias: Vec<f32> = (0..rows * n).map(|i| (i % 7) as f32 * 0.1).collect();
            for bias in [None, Some(row_bias.as_slice())] {
                for act in [
                    None,
                    Some(Activation::Elu),
                    Some(Activation::Tanh),
                    Some(Activation::Relu),
                    Some(Activation::Sigmoid),
                ] {
                    let (mut fast, mut slow) = (vec![0.0; rows * n], vec![0.0; rows * n]);
                    let input = Rows::new(rows, &x, 67).with_bias(bias);
                    layer.forward(input, act, &mut fast);
                    layer.forward_portable(input, act, &mut slow);
                    let same = |a: &[f32], b: &[f32]| {
                        a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits())
                    };
                    assert!(
                        same(&fast, &slow),
                        "{out_width} outputs, {rows} rows, {act:?}"
                    );
                    #[cfg(target_arch = "x86_64")]
                    if std::arch::is_x86_feature_detected!("avx2")
                        && std::arch::is_x86_feature_detected!("fma")
                    {
                        let mut avx2 = vec![0.0; rows * n];
                        // SAFETY: the CPU has the features.
                        unsafe { layer.forward_avx2(input, act, &mut avx2) };
                        assert!(
                            same(&avx2, &slow),
                            "AVX2: {out_width} outputs, {rows} rows, {act:?}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn missing_or_misshapen_tensors_are_named() {
    let spec = MlpSpec::new(2, &[3], 1, Activation::Elu);
    let mut t = HashMap::new();
    assert!(matches!(
        Mlp::from_tensors(&t, "net", &spec),
        Err(WeightsError::Tensor(TensorError::Missing { name })) if name == "net.0.weight"
    ));
    t.insert("net.0.weight".to_owned(), vec![0.0; 5]);
    assert!(matches!(
        Mlp::from_tensors(&t, "net", &spec),
        Err(WeightsError::Tensor(TensorError::Shape { expected, .. })) if expected == [6]
    ));
}
