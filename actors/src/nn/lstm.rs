//! A stacked LSTM with a linear head, PyTorch's `nn.LSTM` semantics, allocation-free.
//!
//! Per layer and step (gates in PyTorch's order i, f, g, o; both biases):
//! `[i f g o] = W_ih·x + b_ih + W_hh·h + b_hh`, `c = σ(f)·c + σ(i)·tanh(g)`,
//! `h = σ(o)·tanh(c)`; layer `k + 1` takes layer `k`'s new `h` as its input, and the head maps
//! the top layer's `h` to the output. Tensors are PyTorch's names for a module with attributes
//! `lstm` and `head`: `lstm.weight_ih_l{k}` `[4h, in]`, `lstm.weight_hh_l{k}` `[4h, h]`,
//! `lstm.bias_ih_l{k}`, `lstm.bias_hh_l{k}` `[4h]`, `head.weight` `[out, h]`, `head.bias`.
//!
//! Two uses. [`LstmInference::forward_sequence`] runs a whole sequence from zero state (a
//! regressor of the last `l` observations, as the H₂Arm GRU does), and
//! [`LstmInference::step`] feeds one observation per tick and keeps `(h, c)` between calls
//! ([`reset`](LstmInference::reset) zeroes them). Both go through the same per-step code, so a
//! sequence fed step by step gives the same bits as the whole.
//!
//! [`LstmNet`] is the same network in candle, for training (a forward model fitted to
//! recorded sequences, a policy cloned from demonstrations); it writes the tensors
//! [`LstmInference`] reads.
//!
//! Layout: at load, each layer's `W_ih` and `W_hh` become one padded matrix `[W_ih | W_hh]` and
//! the biases one vector `b_ih + b_hh`; the layer's input vector `[x | h]` lives in one padded
//! buffer whose `h` part *is* the layer's hidden state, so a step is one matrix–vector product
//! and one pass over the gates, with nothing copied but the layer's input.

use std::collections::HashMap;

use candle_core::{DType, Tensor};

use super::ShapeError;
use super::kernels::{self, PaddedMatrix, simd_dispatch};
use super::train::{Trainable, VarStore};
use super::weights::{Architecture, Weights, WeightsError, tensor};

/// The sizes of a stacked recurrent network with a linear head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LstmSpec {
    /// Values per input vector.
    pub input: usize,
    /// Units per layer.
    pub hidden: usize,
    /// Stacked layers.
    pub layers: usize,
    /// Values the head outputs.
    pub output: usize,
}

impl LstmSpec {
    /// Every tensor name and shape of the network, in the order [`LstmNet::new`] draws them.
    pub fn network_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let (i, h, l, o) = (self.input, self.hidden, self.layers, self.output);
        super::recurrent_shapes("lstm", 4, [i, h, l, o])
    }

    /// Refuses sizes that make no network.
    pub fn check(&self) -> Result<(), WeightsError> {
        WeightsError::require(
            [self.input, self.hidden, self.layers, self.output]
                .iter()
                .all(|n| *n > 0),
            "LSTM input, hidden, layers and output must all be at least 1",
        )
    }
}

impl Architecture for LstmSpec {
    fn model(&self) -> String {
        "lstm".into()
    }

    fn architecture(&self) -> String {
        format!(
            "lstm-{}x{}-in{}-out{}",
            self.layers, self.hidden, self.input, self.output
        )
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        self.network_shapes()
    }
}

/// One layer: its weights and its state.
struct Layer {
    /// Values of this layer's input (`spec.input` or `hidden`).
    input: usize,
    /// `[W_ih | W_hh]`, `4h × (input + h)`, rows padded.
    weights: PaddedMatrix,
    /// `b_ih + b_hh`.
    bias: Vec<f32>,
    /// `[x | h | zeros]`: the input of the current step, then the hidden state.
    xh: Vec<f32>,
    /// The cell state.
    c: Vec<f32>,
}

impl Layer {
    fn h(&self) -> &[f32] {
        &self.xh[self.input..self.input + self.c.len()]
    }
}

/// Allocation-free inference of a stacked LSTM with a linear head.
pub struct LstmInference {
    spec: LstmSpec,
    layers: Vec<Layer>,
    head: PaddedMatrix,
    head_bias: Vec<f32>,
    /// The top layer's `h`, padded, for the head.
    head_input: Vec<f32>,
    /// The gate pre-activations of the current layer, `4h`.
    gates: Vec<f32>,
}

impl LstmInference {
    /// Reads and checks the weights for `spec` from safetensors `bytes` as PyTorch writes them
    /// (other tensors in the file are ignored).
    pub fn from_safetensors(bytes: &[u8], spec: &LstmSpec) -> Result<Self, WeightsError> {
        spec.check()?;
        Self::new(spec, &Weights::from_pytorch(bytes, spec)?.tensors)
    }

    /// The engine for `spec` over the named `tensors` ([`LstmSpec::network_shapes`]);
    /// allocates every buffer the forward passes use.
    pub fn new(spec: &LstmSpec, tensors: &HashMap<String, Vec<f32>>) -> Result<Self, WeightsError> {
        spec.check()?;
        let h = spec.hidden;
        let mut layers = Vec::with_capacity(spec.layers);
        for k in 0..spec.layers {
            let input = if k == 0 { spec.input } else { h };
            let w_ih = tensor(tensors, &format!("lstm.weight_ih_l{k}"), 4 * h * input)?;
            let w_hh = tensor(tensors, &format!("lstm.weight_hh_l{k}"), 4 * h * h)?;
            let b_ih = tensor(tensors, &format!("lstm.bias_ih_l{k}"), 4 * h)?;
            let b_hh = tensor(tensors, &format!("lstm.bias_hh_l{k}"), 4 * h)?;
            let weights = PaddedMatrix::from_rows(4 * h, &[(w_ih, input), (w_hh, h)]);
            layers.push(Layer {
                input,
                xh: vec![0.0; weights.stride()],
                weights,
                bias: b_ih.iter().zip(b_hh).map(|(a, b)| a + b).collect(),
                c: vec![0.0; h],
            });
        }
        let head_w = tensor(tensors, "head.weight", spec.output * h)?;
        let head_bias = tensor(tensors, "head.bias", spec.output)?.to_vec();
        let head = PaddedMatrix::from_rows(spec.output, &[(head_w, h)]);
        Ok(Self {
            spec: *spec,
            layers,
            head_input: vec![0.0; head.stride()],
            head,
            head_bias,
            gates: vec![0.0; 4 * h],
        })
    }

    /// The sizes this engine runs.
    pub fn spec(&self) -> &LstmSpec {
        &self.spec
    }

    /// Zeroes the streaming state `(h, c)` of every layer.
    pub fn reset(&mut self) {
        for layer in &mut self.layers {
            layer.xh.iter_mut().for_each(|v| *v = 0.0);
            layer.c.iter_mut().for_each(|v| *v = 0.0);
        }
    }

    /// Runs the sequence `xs` (`steps × input` values, oldest first) from zero state and writes
    /// the head's output after the last step into `out` (`output` values). An empty sequence
    /// gives the head of the zero state. Leaves the streaming state at the sequence's end.
    pub fn forward_sequence(&mut self, xs: &[f32], out: &mut [f32]) -> Result<(), ShapeError> {
        if !xs.len().is_multiple_of(self.spec.input) {
            return Err(ShapeError::Sequence {
                input: self.spec.input,
                got: xs.len(),
            });
        }
        self.check_output(out)?;
        self.sequence(xs, out);
        Ok(())
    }

    /// Feeds one input vector `x` (`input` values), advancing the state kept since the last
    /// [`reset`](Self::reset), and writes the head's output into `out`.
    pub fn step(&mut self, x: &[f32], out: &mut [f32]) -> Result<(), ShapeError> {
        if x.len() != self.spec.input {
            return Err(ShapeError::Input {
                expected: self.spec.input,
                got: x.len(),
            });
        }
        self.check_output(out)?;
        self.one_step(x, out);
        Ok(())
    }

    simd_dispatch! {
        fn sequence(&mut self, xs: &[f32], out: &mut [f32])
            via sequence_avx512, sequence_avx2 => sequence_portable
    }

    simd_dispatch! {
        fn one_step(&mut self, x: &[f32], out: &mut [f32]) via step_avx512, step_avx2 => step_portable
    }

    fn check_output(&self, out: &[f32]) -> Result<(), ShapeError> {
        if out.len() != self.spec.output {
            return Err(ShapeError::Output {
                expected: self.spec.output,
                got: out.len(),
            });
        }
        Ok(())
    }

    #[inline(always)]
    fn sequence_portable(&mut self, xs: &[f32], out: &mut [f32]) {
        self.reset();
        for x in xs.chunks_exact(self.spec.input) {
            self.advance(x);
        }
        self.head(out);
    }

    #[inline(always)]
    fn step_portable(&mut self, x: &[f32], out: &mut [f32]) {
        self.advance(x);
        self.head(out);
    }

    /// One time step through every layer.
    #[inline(always)]
    fn advance(&mut self, x: &[f32]) {
        let hd = self.spec.hidden;
        for k in 0..self.layers.len() {
            let (below, rest) = self.layers.split_at_mut(k);
            let Some(layer) = rest.first_mut() else {
                return;
            };
            let input = layer.input;
            match below.last() {
                None => layer.xh[..input].copy_from_slice(x),
                Some(prev) => layer.xh[..input].copy_from_slice(prev.h()),
            }
            layer
                .weights
                .matvec(&layer.bias, &layer.xh, &mut self.gates);
            // Every slice cut to `hd` up front, so the loop has no bounds checks and vectorises
            // (the activations are branch-free).
            let (i_gate, rest) = self.gates.split_at(hd);
            let (f_gate, rest) = rest.split_at(hd);
            let (g_gate, o_gate) = rest.split_at(hd);
            let o_gate = &o_gate[..hd];
            let c = &mut layer.c[..hd];
            let h = &mut layer.xh[input..input + hd];
            for j in 0..hd {
                let next = kernels::sigmoid(f_gate[j]) * c[j]
                    + kernels::sigmoid(i_gate[j]) * kernels::tanh(g_gate[j]);
                c[j] = next;
                h[j] = kernels::sigmoid(o_gate[j]) * kernels::tanh(next);
            }
        }
    }

    /// The head over the top layer's `h`.
    #[inline(always)]
    fn head(&mut self, out: &mut [f32]) {
        let hd = self.spec.hidden;
        if let Some(top) = self.layers.last() {
            self.head_input[..hd].copy_from_slice(top.h());
        }
        self.head.matvec(&self.head_bias, &self.head_input, out);
    }
}

/// The trainable LSTM in candle: the same function as [`LstmInference`] (PyTorch's gate
/// order and both biases), with autograd.
pub struct LstmNet {
    spec: LstmSpec,
    store: VarStore,
}

impl LstmNet {
    /// Fresh weights, uniform in ±1/√hidden as PyTorch initialises `nn.LSTM` (and, here, the
    /// head), in [`LstmSpec::network_shapes`]' order, from `rng`.
    pub fn new(spec: &LstmSpec, rng: &mut impl rand::Rng) -> Result<Self, WeightsError> {
        spec.check()?;
        let bound = 1.0 / (spec.hidden as f64).sqrt();
        let mut store = VarStore::new();
        for (name, shape) in spec.network_shapes() {
            store
                .add_uniform(&name, &shape, bound, rng)
                .map_err(|_| WeightsError::Spec("candle could not allocate the LSTM"))?;
        }
        Ok(Self { spec: *spec, store })
    }

    /// The sizes.
    pub fn spec(&self) -> &LstmSpec {
        &self.spec
    }

    /// The head's output after every step of `xs` `[batch, steps, input]` from zero state:
    /// `[batch, steps, output]`.
    pub fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        Ok(self.forward_from(xs, None)?.0)
    }

    /// The head's output after every step of `xs` `[batch, steps, input]`, starting from
    /// `state` (zero where `None`), and the state after the last step: truncated
    /// backpropagation through time carries it, detached, from one window to the next, so a
    /// network trained on windows runs one step per observation on the realtime path.
    pub fn forward_from(
        &self,
        xs: &Tensor,
        state: Option<&LstmState>,
    ) -> candle_core::Result<(Tensor, LstmState)> {
        let (batch, steps, _) = xs.dims3()?;
        let h_dim = self.spec.hidden;
        let mut inputs: Vec<Tensor> = (0..steps)
            .map(|t| xs.narrow(1, t, 1)?.squeeze(1))
            .collect::<candle_core::Result<_>>()?;
        let mut last = Vec::with_capacity(self.spec.layers);
        for k in 0..self.spec.layers {
            let w_ih = self.store.get(&format!("lstm.weight_ih_l{k}"))?.t()?;
            let w_hh = self.store.get(&format!("lstm.weight_hh_l{k}"))?.t()?;
            let b_ih = self.store.get(&format!("lstm.bias_ih_l{k}"))?;
            let b_hh = self.store.get(&format!("lstm.bias_hh_l{k}"))?;
            let (mut h, mut c) = match state.and_then(|s| s.layers.get(k)) {
                Some((h, c)) => (h.clone(), c.clone()),
                None => {
                    let z = Tensor::zeros((batch, h_dim), DType::F32, xs.device())?;
                    (z.clone(), z)
                }
            };
            let mut outputs = Vec::with_capacity(steps);
            for x in &inputs {
                let g = (x.matmul(&w_ih)?.broadcast_add(b_ih)? + h.matmul(&w_hh)?)?
                    .broadcast_add(b_hh)?
                    .chunk(4, 1)?;
                let i = candle_nn::ops::sigmoid(&g[0])?;
                let f = candle_nn::ops::sigmoid(&g[1])?;
                let o = candle_nn::ops::sigmoid(&g[3])?;
                c = ((f * &c)? + (i * g[2].tanh()?)?)?;
                h = (o * c.tanh()?)?;
                outputs.push(h.clone());
            }
            last.push((h, c));
            inputs = outputs;
        }
        let hs = Tensor::stack(&inputs, 1)?;
        let out = hs
            .broadcast_matmul(&self.store.get("head.weight")?.t()?)?
            .broadcast_add(self.store.get("head.bias")?)?;
        Ok((out, LstmState { layers: last }))
    }
}

/// The recurrent state of an [`LstmNet`] batch: `(h, c)` per layer, each `[batch, hidden]`.
#[derive(Clone, Debug)]
pub struct LstmState {
    /// `(h, c)` per layer, bottom first.
    pub layers: Vec<(Tensor, Tensor)>,
}

impl LstmState {
    /// The same values cut from the graph, so the next window's gradient stops here.
    pub fn detach(&self) -> Self {
        Self {
            layers: self
                .layers
                .iter()
                .map(|(h, c)| (h.detach(), c.detach()))
                .collect(),
        }
    }
}

impl Trainable for LstmNet {
    fn store(&self) -> &VarStore {
        &self.store
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::assert_close;
    use crate::nn::reference::{self, CandleLstm};
    use crate::nn::tensors::TensorError;
    use candle_core::{Device, Tensor};

    /// Inputs in [−1, 1], scrambled by a multiplicative hash of the index and `seed`.
    fn inputs(steps: usize, input: usize, seed: u32) -> Vec<f32> {
        (0..steps * input)
            .map(|i| {
                let hash = (i as u32 + 1).wrapping_mul(2_654_435_761) ^ seed;
                (hash % 2001) as f32 / 1000.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn equals_candle_forward_on_weights_candle_wrote() {
        for (spec, steps) in [
            (
                LstmSpec {
                    input: 3,
                    hidden: 8,
                    layers: 1,
                    output: 2,
                },
                4,
            ),
            (
                LstmSpec {
                    input: 3,
                    hidden: 13,
                    layers: 2,
                    output: 3,
                },
                10,
            ),
            (
                LstmSpec {
                    input: 5,
                    hidden: 50,
                    layers: 3,
                    output: 7,
                },
                3,
            ),
            (
                LstmSpec {
                    input: 17,
                    hidden: 64,
                    layers: 2,
                    output: 3,
                },
                6,
            ),
        ] {
            let tensors = reference::random_lstm(&spec, 11).expect("weights");
            let bytes = reference::to_safetensors(&tensors).expect("serialise");
            let candle = CandleLstm::from_safetensors(&bytes, &spec).expect("candle net");
            let mut engine = LstmInference::from_safetensors(&bytes, &spec).expect("engine");
            let xs = inputs(steps, spec.input, spec.hidden as u32);
            let x = Tensor::from_slice(&xs, (1, steps, spec.input), &Device::Cpu).expect("x");
            let want = candle
                .forward(&x)
                .and_then(|y| y.flatten_all()?.to_vec1::<f32>())
                .expect("candle forward");
            let mut got = vec![0.0; spec.output];
            engine.forward_sequence(&xs, &mut got).expect("forward");
            assert_close(&got, &want, &format!("{spec:?}"));
            // The build this CPU selects (AVX-512, AVX2) computes the portable build's bits.
            let mut portable = vec![0.0; spec.output];
            engine.sequence_portable(&xs, &mut portable);
            assert_eq!(
                got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                portable.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn streaming_steps_equal_the_whole_sequence() {
        let spec = LstmSpec {
            input: 4,
            hidden: 21,
            layers: 2,
            output: 3,
        };
        let bytes = reference::to_safetensors(&reference::random_lstm(&spec, 5).expect("w"))
            .expect("serialise");
        let mut engine = LstmInference::from_safetensors(&bytes, &spec).expect("engine");
        let xs = inputs(9, spec.input, 7);
        let mut stepped = [0.0; 3];
        let mut whole = [0.0; 3];
        for round in 0..2 {
            engine.reset();
            for (t, x) in xs.chunks_exact(spec.input).enumerate() {
                engine.step(x, &mut stepped).expect("step");
                let mut prefix = [0.0; 3];
                let mut fresh = LstmInference::from_safetensors(&bytes, &spec).expect("engine");
                fresh
                    .forward_sequence(&xs[..(t + 1) * spec.input], &mut prefix)
                    .expect("prefix");
                assert_eq!(stepped, prefix, "round {round}, step {t}");
            }
            engine.forward_sequence(&xs, &mut whole).expect("whole");
            assert_eq!(stepped, whole, "round {round}");
        }
    }

    #[test]
    fn wrong_lengths_are_refused_before_any_work() {
        let spec = LstmSpec {
            input: 3,
            hidden: 8,
            layers: 1,
            output: 2,
        };
        let bytes = reference::to_safetensors(&reference::random_lstm(&spec, 1).expect("w"))
            .expect("serialise");
        let mut engine = LstmInference::from_safetensors(&bytes, &spec).expect("engine");
        let mut out = [0.0; 2];
        engine.step(&[0.1, 0.2, 0.3], &mut out).expect("step");
        let after_one = out;
        assert_eq!(
            engine.step(&[0.1, 0.2], &mut out),
            Err(ShapeError::Input {
                expected: 3,
                got: 2
            })
        );
        assert_eq!(
            engine.forward_sequence(&[0.0; 7], &mut out),
            Err(ShapeError::Sequence { input: 3, got: 7 })
        );
        assert_eq!(
            engine.step(&[0.1, 0.2, 0.3], &mut [0.0; 3]),
            Err(ShapeError::Output {
                expected: 2,
                got: 3
            })
        );
        // The refused calls left the state alone: a second step continues from the first.
        engine.step(&[0.1, 0.2, 0.3], &mut out).expect("step");
        let mut two = [0.0; 2];
        engine
            .forward_sequence(&[0.1, 0.2, 0.3, 0.1, 0.2, 0.3], &mut two)
            .expect("sequence");
        assert_eq!(out, two);
        assert_ne!(out, after_one);
        assert!(matches!(
            LstmInference::from_safetensors(&bytes, &LstmSpec { layers: 0, ..spec }),
            Err(WeightsError::Spec(_))
        ));
    }

    #[test]
    fn bad_files_are_refused_with_the_tensor_named() {
        let spec = LstmSpec {
            input: 3,
            hidden: 8,
            layers: 2,
            output: 2,
        };
        let tensors = reference::random_lstm(&spec, 3).expect("w");
        let bytes = reference::to_safetensors(&tensors).expect("serialise");
        let load = |b: &[u8], s: &LstmSpec| LstmInference::from_safetensors(b, s).err();
        assert!(matches!(
            load(&bytes[..bytes.len() - 10], &spec),
            Some(WeightsError::Tensor(TensorError::NotSafetensors(_)))
        ));
        assert!(matches!(
            load(&bytes, &LstmSpec { hidden: 9, ..spec }),
            Some(WeightsError::Tensor(TensorError::Shape { name, .. })) if name == "lstm.weight_ih_l0"
        ));
        assert!(matches!(
            load(&bytes, &LstmSpec { layers: 3, ..spec }),
            Some(WeightsError::Tensor(TensorError::Missing { name })) if name == "lstm.weight_ih_l2"
        ));
        let mut nan = tensors.clone();
        let bias = Tensor::from_slice(&[0.0, f32::NAN], 2, &Device::Cpu).expect("bias");
        nan.insert("head.bias".into(), bias);
        assert!(matches!(
            load(&reference::to_safetensors(&nan).expect("serialise"), &spec),
            Some(WeightsError::Tensor(TensorError::NonFinite { name, index: 1 })) if name == "head.bias"
        ));
        let mut f64s = tensors;
        let w = f64s["lstm.bias_hh_l1"]
            .to_dtype(candle_core::DType::F64)
            .expect("f64");
        f64s.insert("lstm.bias_hh_l1".into(), w);
        assert!(matches!(
            load(&reference::to_safetensors(&f64s).expect("serialise"), &spec),
            Some(WeightsError::Tensor(TensorError::Dtype { name, .. })) if name == "lstm.bias_hh_l1"
        ));
    }

    #[derive(serde::Deserialize)]
    struct Fixture {
        input: usize,
        hidden: usize,
        layers: usize,
        output: usize,
        /// `[batch, steps, input]`.
        x: Vec<Vec<Vec<f32>>>,
        /// `[batch, steps, output]`: PyTorch's output after every step.
        y: Vec<Vec<Vec<f32>>>,
    }

    #[test]
    fn reproduces_pytorch() {
        let fixture: Fixture =
            serde_json::from_str(include_str!("fixtures/lstm.json")).expect("fixture");
        let spec = LstmSpec {
            input: fixture.input,
            hidden: fixture.hidden,
            layers: fixture.layers,
            output: fixture.output,
        };
        let bytes = include_bytes!("fixtures/lstm.safetensors");
        let mut engine = LstmInference::from_safetensors(bytes, &spec).expect("engine");
        let candle = CandleLstm::from_safetensors(bytes, &spec).expect("candle net");
        for (b, (xs, ys)) in fixture.x.iter().zip(&fixture.y).enumerate() {
            let flat: Vec<f32> = xs.iter().flatten().copied().collect();
            let mut out = vec![0.0; spec.output];
            engine.forward_sequence(&flat, &mut out).expect("forward");
            assert_close(&out, ys.last().expect("steps"), &format!("sequence {b}"));
            engine.reset();
            for (t, (x, y)) in xs.iter().zip(ys).enumerate() {
                engine.step(x, &mut out).expect("step");
                assert_close(&out, y, &format!("sequence {b}, step {t}"));
            }
            let x = Tensor::from_slice(&flat, (1, xs.len(), spec.input), &Device::Cpu).expect("x");
            let want = candle
                .forward(&x)
                .and_then(|y| y.flatten_all()?.to_vec1::<f32>())
                .expect("candle forward");
            assert_close(
                &want,
                ys.last().expect("steps"),
                &format!("candle, sequence {b}"),
            );
        }
    }

    #[test]
    fn the_trained_network_is_what_the_engine_runs_and_training_fits() {
        use rand::SeedableRng;
        let spec = LstmSpec {
            input: 2,
            hidden: 12,
            layers: 2,
            output: 1,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let net = LstmNet::new(&spec, &mut rng).expect("net");
        // A task with memory: the output is the input two steps back.
        let (batch, steps) = (32, 6);
        let xs: Vec<f32> = inputs(batch * steps, 2, 3);
        let ys: Vec<f32> = (0..batch * steps)
            .map(|i| if i % steps >= 2 { xs[2 * (i - 2)] } else { 0.0 })
            .collect();
        let x = Tensor::from_slice(&xs, (batch, steps, 2), &Device::Cpu).expect("x");
        let y = Tensor::from_slice(&ys, (batch, steps, 1), &Device::Cpu).expect("y");
        let (before, after) = crate::nn::train::fit_briefly(net.vars(), 1e-2, 150, || {
            (net.forward(&x).expect("forward") - &y)
                .and_then(|d| d.sqr()?.mean_all())
                .expect("loss")
        });
        assert!(after < 0.2 * before, "{before} → {after}");
        // Streaming the engine over one sequence gives the network's output at every step.
        let mut engine =
            LstmInference::new(&spec, &net.tensors().expect("tensors")).expect("engine");
        let want = net
            .forward(&x)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .expect("forward");
        let mut out = [0.0];
        for b in [0, 17] {
            engine.reset();
            for t in 0..steps {
                let i = b * steps + t;
                engine.step(&xs[2 * i..2 * i + 2], &mut out).expect("step");
                assert_close(&out, &want[i..i + 1], &format!("sequence {b}, step {t}"));
            }
        }
    }

    #[test]
    fn carried_state_makes_two_windows_one_sequence() {
        use rand::SeedableRng;
        let spec = LstmSpec {
            input: 3,
            hidden: 7,
            layers: 2,
            output: 2,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let net = LstmNet::new(&spec, &mut rng).expect("net");
        let (batch, steps) = (2, 9);
        let xs = inputs(batch * steps, 3, 5);
        let x = Tensor::from_slice(&xs, (batch, steps, 3), &Device::Cpu).expect("x");
        let whole = net.forward(&x).expect("whole");
        let (first, state) = net
            .forward_from(&x.narrow(1, 0, 4).expect("head"), None)
            .expect("first window");
        let (second, _) = net
            .forward_from(&x.narrow(1, 4, 5).expect("tail"), Some(&state.detach()))
            .expect("second window");
        let joined = Tensor::cat(&[first, second], 1)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .expect("joined");
        let whole = whole
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("whole");
        assert_close(&joined, &whole, "two windows with the state carried");
        // Without the state the second window starts afresh and differs.
        let (fresh, _) = net
            .forward_from(&x.narrow(1, 4, 5).expect("tail"), None)
            .expect("fresh");
        let fresh = fresh
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("fresh");
        let tail: Vec<f32> = (0..batch)
            .flat_map(|b| whole[(b * steps + 4) * 2..(b * steps + steps) * 2].to_vec())
            .collect();
        assert!(fresh.iter().zip(&tail).any(|(a, b)| (a - b).abs() > 1e-4));
    }
}
