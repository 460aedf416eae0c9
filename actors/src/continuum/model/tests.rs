//! Tests of [`super`]: the batched inference agrees with the candle model it was trained as,
//! weights files round-trip, and bad files are refused with the reason.

use candle_core::{Device, Tensor};

use super::*;
use crate::continuum::seeded;
use crate::continuum::solver;
use crate::nn::{MlpNet, TensorError, Trainable};

pub(crate) fn random_weights(spec: &ModelSpec, seed: u64) -> Weights {
    let net = MlpNet::new(&spec.shape(), &mut seeded(seed), 1.0).expect("net");
    let mut w = Weights {
        spec: spec.clone(),
        tensors: net.tensors().expect("tensors"),
        version: 7,
    };
    w.set_normalisation(&Normalisation {
        input: Affine {
            offset: vec![0.001, 0.0, -0.001],
            scale: vec![300.0, 330.0, 310.0],
            form: ScaleForm::Gain,
        },
        output: Affine {
            offset: vec![0.0, 0.0, 0.1],
            scale: vec![30.0, 35.0, 200.0],
            form: ScaleForm::Gain,
        },
    });
    w
}

/// The ANODE through the generic solver on candle tensors (the training path).
fn candle_anode(w: &Weights, u: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let spec = &w.spec;
    let net = MlpNet::new(&spec.shape(), &mut seeded(0), 1.0).expect("net");
    net.set_tensors(&w.tensors).expect("set");
    let n = w.normalisation().expect("normalisation");
    let rows: Vec<f32> = u
        .iter()
        .flat_map(|r| {
            (0..3)
                .map(|i| n.input.to_network(i, r[i]))
                .collect::<Vec<_>>()
        })
        .collect();
    let input = Tensor::from_vec(rows, (u.len(), 3), &Device::Cpu).expect("input");
    let z0 = Tensor::zeros(
        (u.len(), spec.state_dim()),
        candle_core::DType::F32,
        &Device::Cpu,
    )
    .expect("z0");
    let z = solver::solve(
        spec.method,
        |_, z: &Tensor| net.forward(&Tensor::cat(&[z, &input], 1)?),
        z0,
        0.0,
        1.0,
        spec.steps,
    )
    .expect("solve");
    z.narrow(1, 0, 3)
        .and_then(|t| t.to_vec2::<f32>())
        .expect("out")
        .into_iter()
        .map(|r| std::array::from_fn(|i| n.output.from_network(i, r[i])))
        .collect()
}

#[test]
fn batched_anode_matches_the_training_solver_for_both_methods() {
    for (kind, method, steps) in [
        (ModelKind::Anode, Method::Abm4, 6),
        (ModelKind::Anode, Method::Rk4, 3),
        (ModelKind::Anode, Method::Abm4, 2),
        (ModelKind::Node, Method::Abm4, 4),
    ] {
        let spec = ModelSpec {
            method,
            steps,
            ..ModelSpec::paper(kind)
        };
        let w = random_weights(&spec, 4);
        // More rows than one chunk, so chunking is exercised.
        let u: Vec<[f32; 3]> = (0..45)
            .map(|k| {
                let k = k as f32;
                [
                    0.003 * (k * 0.3).sin(),
                    0.003 * (k * 0.7).cos(),
                    0.002 * (k * 0.1).sin(),
                ]
            })
            .collect();
        let want = candle_anode(&w, &u);
        let mut model = ForwardModel::new(&w).expect("model");
        let flat: Vec<f32> = u.iter().flatten().copied().collect();
        let mut out = vec![0.0; flat.len()];
        model.predict(&vec![0.0; flat.len()], &flat, &mut out);
        for (r, want) in want.iter().enumerate() {
            for i in 0..3 {
                let got = out[3 * r + i];
                assert!(
                    (got - want[i]).abs() < 2e-5,
                    "{kind:?} {method:?} row {r} axis {i}: {got} vs {}",
                    want[i]
                );
            }
        }
        assert_eq!(model.evaluations_per_row(), method.evaluations(steps));
    }
}

#[test]
fn weights_round_trip_and_bad_files_are_refused() {
    let spec = ModelSpec::paper(ModelKind::Narx);
    let w = random_weights(&spec, 2);
    let bytes = w.to_safetensors().expect("write");
    assert_eq!(bytes, w.to_safetensors().expect("write"), "canonical bytes");
    let back = Weights::from_safetensors(&bytes, &spec).expect("read");
    assert_eq!(back, w);
    // Not a file at all.
    assert!(matches!(
        Weights::from_safetensors(b"garbage", &spec),
        Err(WeightsError::Tensor(TensorError::NotSafetensors(_)))
    ));
    // Another architecture.
    let other = ModelSpec {
        hidden: vec![8],
        ..spec.clone()
    };
    let e = Weights::from_safetensors(&bytes, &other).expect_err("architecture");
    assert!(e.to_string().contains("narx-64x32x16"), "{e}");
    // A NaN.
    let mut bad = w.clone();
    bad.tensors.get_mut("net.2.weight").expect("tensor")[3] = f32::NAN;
    let e =
        Weights::from_safetensors(&bad.to_safetensors().expect("write"), &spec).expect_err("NaN");
    assert!(
        matches!(e, WeightsError::Tensor(TensorError::NonFinite { ref name, .. }) if name == "net.2.weight"),
        "{e}"
    );
    // A zero scale would divide by zero.
    let mut bad = w.clone();
    bad.tensors
        .insert("norm.x_scale".into(), vec![1.0, 0.0, 1.0]);
    let e =
        Weights::from_safetensors(&bad.to_safetensors().expect("write"), &spec).expect_err("zero");
    assert!(matches!(e, WeightsError::ZeroScale(_)), "{e}");
    // A tensor missing: not written, and not usable for inference either.
    let mut bad = w;
    bad.tensors.remove("norm.u_offset");
    assert!(bad.to_safetensors().is_err());
    assert!(matches!(
        ForwardModel::new(&bad),
        Err(WeightsError::Tensor(TensorError::Missing { .. }))
    ));
}

#[test]
fn jacobian_of_a_static_model_matches_its_differences() {
    let spec = ModelSpec::paper(ModelKind::Mlp);
    let mut model = ForwardModel::new(&random_weights(&spec, 5)).expect("model");
    let (x, u) = ([0.0, 0.0, 0.1], [0.001, -0.0005, 0.002]);
    let j = model.jacobian(&x, &u, 1e-4);
    let base = model.predict_one(&x, &u);
    for c in 0..3 {
        let mut du = u;
        du[c] += 1e-5;
        let moved = model.predict_one(&x, &du);
        for r in 0..3 {
            let fd = (moved[r] - base[r]) / 1e-5;
            assert!(
                (fd - j[r][c]).abs() < 0.02 * j[r][c].abs().max(1.0),
                "J[{r}][{c}] {} vs {fd}",
                j[r][c]
            );
        }
    }
}

#[test]
fn the_node_is_the_flow_without_augmented_dimensions() {
    let node = ModelSpec::paper(ModelKind::Node);
    assert_eq!(node.state_dim(), 3);
    assert_eq!(node.shape().input(), 6);
    assert_eq!(node.architecture(), "node-64x32x16-abm4x4");
    assert!(node.check().is_ok());
    let anode = ModelSpec::paper(ModelKind::Anode);
    assert_eq!(anode.state_dim(), 67);
    assert_eq!(anode.architecture(), "anode-p64-64x32x16-abm4x4");
    // Augmented dimensions on a NODE are a contradiction, refused with the reason.
    let bad = ModelSpec {
        augment: Some(8),
        ..node.clone()
    };
    assert_eq!(bad.check(), Err(SpecError::NodeAugmented));
    assert!(
        ModelSpec {
            augment: Some(0),
            ..node
        }
        .check()
        .is_ok()
    );
    // A NODE's weights are not an ANODE's.
    let w = random_weights(&ModelSpec::paper(ModelKind::Node), 3);
    let bytes = w.to_safetensors().expect("bytes");
    assert!(Weights::from_safetensors(&bytes, &anode).is_err());
    let back = Weights::from_safetensors(&bytes, &ModelSpec::paper(ModelKind::Node)).expect("own");
    assert_eq!(back.spec.kind, ModelKind::Node);
}
