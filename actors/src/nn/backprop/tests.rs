//! The hand-written passes against candle's autograd, and Adam against candle's `AdamW`.

use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use rand::SeedableRng;

use super::*;
use crate::nn::train::{Trainable, adam};
use crate::nn::{Activation, Architecture, LstmNet, LstmSpec, MlpNet, MlpSpec};

fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(seed)
}

fn values(len: usize, seed: u32) -> Vec<f32> {
    (0..len)
        .map(|i| {
            let hash = (i as u32 + 1).wrapping_mul(2_654_435_761) ^ seed;
            (hash % 2001) as f32 / 1000.0 - 1.0
        })
        .collect()
}

/// Each named gradient of candle's `loss` equals ours within 1e-4 of its largest magnitude.
fn assert_grads_match(
    net: &dyn Trainable,
    loss: &Tensor,
    params: &Params,
    ours: &[f32],
    shapes: &[(String, Vec<usize>)],
) {
    let grads = loss.backward().expect("backward");
    for (name, _) in shapes {
        let t = net.store().get(name).expect("tensor");
        let want = grads
            .get(t)
            .expect("gradient")
            .flatten_all()
            .and_then(|g| g.to_vec1::<f32>())
            .expect("values");
        let got = &ours[params.range(name).expect("range")];
        let scale = want.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-4 * scale,
                "{name}[{k}]: ours {g}, candle {w} (scale {scale})"
            );
        }
    }
}

#[test]
fn perceptron_gradients_equal_candles() {
    for activation in [
        Activation::Sigmoid,
        Activation::Tanh,
        Activation::Relu,
        Activation::Elu,
    ] {
        let spec = MlpSpec::new(13, &[64, 32], 6, activation);
        let net = MlpNet::new(&spec, &mut rng(1), 1.0).expect("net");
        let n = 37;
        let (x, y) = (values(n * 13, 7), values(n * 6, 9));
        let mut ours = MlpTrainer::new(&spec, &net.tensors().expect("tensors"), 64).expect("ours");
        let loss = ours.loss_and_grad(&x, &y, n);
        let xt = Tensor::from_slice(&x, (n, 13), &Device::Cpu).expect("x");
        let yt = Tensor::from_slice(&y, (n, 6), &Device::Cpu).expect("y");
        let candle_loss = (net.forward(&xt).expect("forward") - yt)
            .and_then(|d| d.sqr())
            .and_then(|d| d.mean_all())
            .expect("loss");
        let want = candle_loss.to_scalar::<f32>().expect("scalar");
        assert!(
            (loss - want).abs() < 1e-5 * want.max(1.0),
            "{activation:?}: {loss} vs {want}"
        );
        assert_grads_match(
            &net,
            &candle_loss,
            ours.params(),
            ours.grads(),
            &spec.tensor_shapes(),
        );
    }
}

#[test]
fn lstm_gradients_through_time_equal_candles() {
    for layers in [1, 2] {
        let spec = LstmSpec {
            input: 13,
            hidden: 16,
            layers,
            output: 6,
        };
        let net = LstmNet::new(&spec, &mut rng(2)).expect("net");
        let (n, steps) = (9, 4);
        let (x, y) = (values(n * steps * 13, 3), values(n * 6, 5));
        let mut ours =
            LstmTrainer::new(&spec, &net.tensors().expect("tensors"), 16, 5).expect("ours");
        let loss = ours.loss_and_grad(&x, &y, n, steps);
        let xt = Tensor::from_slice(&x, (n, steps, 13), &Device::Cpu).expect("x");
        let yt = Tensor::from_slice(&y, (n, 6), &Device::Cpu).expect("y");
        let last = net
            .forward(&xt)
            .and_then(|o| o.narrow(1, steps - 1, 1))
            .and_then(|o| o.squeeze(1))
            .expect("forward");
        let candle_loss = (last - yt)
            .and_then(|d| d.sqr())
            .and_then(|d| d.mean_all())
            .expect("loss");
        let want = candle_loss.to_scalar::<f32>().expect("scalar");
        assert!(
            (loss - want).abs() < 1e-5 * want.max(1.0),
            "{layers} layers: {loss} vs {want}"
        );
        assert_grads_match(
            &net,
            &candle_loss,
            ours.params(),
            ours.grads(),
            &spec.network_shapes(),
        );
        // A shorter sequence through the same buffers: the outputs after two steps.
        let two = xt.narrow(1, 0, 2).expect("two steps");
        let want = net
            .forward(&two)
            .and_then(|o| o.narrow(1, 1, 1))
            .and_then(|o| o.flatten_all())
            .and_then(|o| o.to_vec1::<f32>())
            .expect("forward");
        let prefix: Vec<f32> = (0..n)
            .flat_map(|b| x[b * steps * 13..(b * steps + 2) * 13].to_vec())
            .collect();
        let got = ours.forward(&prefix, n, 2);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "two steps: {g} vs {w}");
        }
    }
}

#[test]
fn adam_steps_as_candles_adamw_without_decay() {
    let spec = MlpSpec::new(4, &[8], 2, Activation::Tanh);
    let net = MlpNet::new(&spec, &mut rng(4), 1.0).expect("net");
    let mut ours = MlpTrainer::new(&spec, &net.tensors().expect("tensors"), 8).expect("ours");
    let mut opt = Adam::new(ours.params().len(), 1e-2);
    let mut theirs = adam(net.vars(), 1e-2, 0.0).expect("adamw");
    let (x, y) = (values(8 * 4, 1), values(8 * 2, 2));
    let xt = Tensor::from_slice(&x, (8, 4), &Device::Cpu).expect("x");
    let yt = Tensor::from_slice(&y, (8, 2), &Device::Cpu).expect("y");
    for _ in 0..5 {
        ours.loss_and_grad(&x, &y, 8);
        let (p, g) = ours.params_and_grads();
        opt.step(p, g);
        let loss = (net.forward(&xt).expect("forward") - &yt)
            .and_then(|d| d.sqr())
            .and_then(|d| d.mean_all())
            .expect("loss");
        theirs.backward_step(&loss).expect("step");
    }
    let want = net.tensors().expect("tensors");
    for (name, got) in ours.params().to_tensors() {
        for (g, w) in got.iter().zip(&want[&name]) {
            assert!((g - w).abs() < 1e-5, "{name}: {g} vs {w}");
        }
    }
}
