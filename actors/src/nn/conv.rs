//! A 1-D convolutional feature extractor: PyTorch's `nn.Sequential` of `Conv1d`, an
//! activation and `MaxPool1d` per layer, over a multi-channel signal (a range scan's beams,
//! a window of joint readings). Its output, flattened channel by channel, feeds a recurrent or
//! dense head.
//!
//! Layer `k` is `net.{3k}` (`Conv1d(c_k, c_{k+1}, kernel, stride)`, no padding: tensors
//! `net.{3k}.weight` `[c_{k+1}, c_k, kernel]` and `net.{3k}.bias` `[c_{k+1}]`), its activation
//! `net.{3k+1}` and its pooling `net.{3k+2}` (`MaxPool1d(pool)`, stride `pool`, the tail that
//! fills no window dropped), as PyTorch numbers a `Sequential`'s children. A signal of length
//! `L` leaves a layer with length `⌊(⌊(L − kernel)/stride⌋ + 1)/pool⌋`.
//!
//! Two forms of one network: [`ConvInference`], allocation-free loops for the realtime path,
//! and [`ConvNet`], the same in candle (receptive fields times the kernels, a max reduction)
//! with autograd, for training.

use std::collections::HashMap;

use candle_core::{Tensor, Var};

use super::ShapeError;
use super::kernels::{Activation, dot};
use super::train::{Trainable, VarStore};
use super::weights::{Architecture, WeightsError, tensor};

/// The sizes of a 1-D convolutional feature extractor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    /// Values per input channel.
    pub length: usize,
    /// Input channels, then each layer's output channels.
    pub channels: Vec<usize>,
    /// Kernel width of every layer.
    pub kernel: usize,
    /// Convolution stride of every layer.
    pub stride: usize,
    /// Max-pooling width (and stride) after every layer; 1: none.
    pub pool: usize,
    /// The activation after every convolution.
    pub activation: Activation,
}

impl ConvSpec {
    /// The signal's length after each layer, first to last (`None` where a layer's input is
    /// shorter than its kernel or its pooling window).
    pub fn lengths(&self) -> Option<Vec<usize>> {
        let mut len = self.length;
        let mut v = Vec::with_capacity(self.channels.len().saturating_sub(1));
        for _ in 1..self.channels.len() {
            if len < self.kernel || self.stride == 0 || self.pool == 0 {
                return None;
            }
            let conv = (len - self.kernel) / self.stride + 1;
            len = conv / self.pool;
            if len == 0 {
                return None;
            }
            v.push(len);
        }
        Some(v)
    }

    /// Values of the flattened output (last channels × last length).
    pub fn output(&self) -> usize {
        let last = self.lengths().and_then(|l| l.last().copied()).unwrap_or(0);
        last * self.channels.last().copied().unwrap_or(0)
    }

    /// Refuses sizes that make no network.
    pub fn check(&self) -> Result<(), WeightsError> {
        WeightsError::require(
            self.channels.len() >= 2 && !self.channels.contains(&0) && self.kernel > 0,
            "a convolution needs input and output channels (at least 1) and a kernel",
        )?;
        WeightsError::require(
            self.lengths().is_some(),
            "the signal is too short for the kernels, strides and pooling",
        )
    }
}

impl Architecture for ConvSpec {
    fn model(&self) -> String {
        "conv1d".into()
    }

    fn architecture(&self) -> String {
        let c: Vec<String> = self.channels.iter().map(usize::to_string).collect();
        format!(
            "conv1d-{}-l{}-k{}s{}p{}-{}",
            c.join("x"),
            self.length,
            self.kernel,
            self.stride,
            self.pool,
            self.activation.name()
        )
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        self.channels
            .windows(2)
            .enumerate()
            .flat_map(|(k, c)| {
                [
                    (
                        format!("net.{}.weight", 3 * k),
                        vec![c[1], c[0], self.kernel],
                    ),
                    (format!("net.{}.bias", 3 * k), vec![c[1]]),
                ]
            })
            .collect()
    }
}

struct ConvLayer {
    /// `[out][in · kernel]`: each output channel's weights, input channel by input channel.
    weights: Vec<f32>,
    bias: Vec<f32>,
    channels_in: usize,
    length_in: usize,
    /// The convolution's output length (before pooling).
    conv_len: usize,
    /// The output's length (after pooling).
    length_out: usize,
}

/// Allocation-free inference of a [`ConvSpec`].
pub struct ConvInference {
    spec: ConvSpec,
    layers: Vec<ConvLayer>,
    /// Each layer's output `[channels][length]`, the next one's input.
    signals: Vec<Vec<f32>>,
    /// Every output channel's convolution before pooling, `[out][conv_len]`.
    conv: Vec<f32>,
    /// One receptive field, `[in · kernel]`, gathered for the dot product.
    field: Vec<f32>,
    /// [`ConvSpec::output`], computed once (the spec's own computation allocates).
    output: usize,
}

impl ConvInference {
    /// The engine for `spec` over the named `tensors` ([`Architecture::tensor_shapes`]).
    pub fn new(spec: &ConvSpec, tensors: &HashMap<String, Vec<f32>>) -> Result<Self, WeightsError> {
        spec.check()?;
        let lengths = spec.lengths().unwrap_or_default();
        let mut layers = Vec::with_capacity(lengths.len());
        let mut signals = Vec::with_capacity(lengths.len());
        let mut length_in = spec.length;
        let (mut widest_conv, mut widest_field) = (0, 0);
        for (k, c) in spec.channels.windows(2).enumerate() {
            let (c_in, c_out) = (c[0], c[1]);
            let n = c_in * spec.kernel;
            let weights = tensor(tensors, &format!("net.{}.weight", 3 * k), c_out * n)?.to_vec();
            let bias = tensor(tensors, &format!("net.{}.bias", 3 * k), c_out)?.to_vec();
            let conv_len = (length_in - spec.kernel) / spec.stride + 1;
            let length_out = lengths[k];
            widest_conv = widest_conv.max(c_out * conv_len);
            widest_field = widest_field.max(n);
            signals.push(vec![0.0; c_out * length_out]);
            layers.push(ConvLayer {
                weights,
                bias,
                channels_in: c_in,
                length_in,
                conv_len,
                length_out,
            });
            length_in = length_out;
        }
        Ok(Self {
            spec: spec.clone(),
            layers,
            signals,
            conv: vec![0.0; widest_conv],
            field: vec![0.0; widest_field],
            output: spec.output(),
        })
    }

    /// The sizes this engine runs.
    pub fn spec(&self) -> &ConvSpec {
        &self.spec
    }

    /// Runs the signal `x` (`channels[0] × length` values, channel by channel) and writes the
    /// flattened features (channel by channel) into `out` ([`ConvSpec::output`] values).
    pub fn forward(&mut self, x: &[f32], out: &mut [f32]) -> Result<(), ShapeError> {
        let expected = self.spec.channels[0] * self.spec.length;
        if x.len() != expected {
            return Err(ShapeError::Input {
                expected,
                got: x.len(),
            });
        }
        if out.len() != self.output {
            return Err(ShapeError::Output {
                expected: self.output,
                got: out.len(),
            });
        }
        let (kernel, stride, pool) = (self.spec.kernel, self.spec.stride, self.spec.pool);
        let act = self.spec.activation;
        for k in 0..self.layers.len() {
            let (done, rest) = self.signals.split_at_mut(k);
            let input: &[f32] = match done.last() {
                Some(prev) => prev,
                None => x,
            };
            let layer = &self.layers[k];
            let n = layer.channels_in * kernel;
            let len = layer.conv_len;
            let output = &mut rest[0];
            // Each receptive field is gathered once and dotted with every output channel's
            // kernel; `conv` holds all channels' convolutions `[out][t]` before pooling.
            for t in 0..len {
                for i in 0..layer.channels_in {
                    let start = i * layer.length_in + t * stride;
                    self.field[i * kernel..(i + 1) * kernel]
                        .copy_from_slice(&input[start..start + kernel]);
                }
                for (o, (w, b)) in layer.weights.chunks_exact(n).zip(&layer.bias).enumerate() {
                    self.conv[o * len + t] = act.apply(b + dot(w, &self.field[..n]));
                }
            }
            for o in 0..layer.bias.len() {
                let conv = &self.conv[o * len..(o + 1) * len];
                for (p, slot) in output[o * layer.length_out..(o + 1) * layer.length_out]
                    .iter_mut()
                    .enumerate()
                {
                    *slot = conv[p * pool..(p + 1) * pool]
                        .iter()
                        .copied()
                        .fold(f32::NEG_INFINITY, f32::max);
                }
            }
        }
        if let Some(last) = self.signals.last() {
            out.copy_from_slice(last);
        }
        Ok(())
    }
}

/// The trainable extractor in candle: the same function as [`ConvInference`], with autograd.
pub struct ConvNet {
    spec: ConvSpec,
    store: VarStore,
    layers: Vec<(Var, Var)>,
}

impl ConvNet {
    /// Fresh weights, uniform in ±1/√(c_in · kernel) as PyTorch initialises `Conv1d` (each
    /// layer's weight, then its bias), from `rng`.
    pub fn new(spec: &ConvSpec, rng: &mut impl rand::Rng) -> Result<Self, WeightsError> {
        spec.check()?;
        let mut store = VarStore::new();
        let mut layers = Vec::new();
        let failed = |_| WeightsError::Spec("candle could not allocate the convolution");
        for (k, c) in spec.channels.windows(2).enumerate() {
            let bound = 1.0 / ((c[0] * spec.kernel) as f64).sqrt();
            let w = store
                .add_uniform(
                    &format!("net.{}.weight", 3 * k),
                    &[c[1], c[0], spec.kernel],
                    bound,
                    rng,
                )
                .map_err(failed)?;
            let b = store
                .add_uniform(&format!("net.{}.bias", 3 * k), &[c[1]], bound, rng)
                .map_err(failed)?;
            layers.push((w, b));
        }
        Ok(Self {
            spec: spec.clone(),
            store,
            layers,
        })
    }

    /// `x` `[batch, channels, length]` → the flattened features `[batch, output]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let batch = x.dim(0)?;
        let (kernel, stride) = (self.spec.kernel, self.spec.stride);
        let mut h = x.clone();
        for (w, b) in &self.layers {
            // The convolution as a product with the receptive fields (im2col): candle's own
            // `conv1d` gave wrong kernel gradients here (checked against finite differences).
            let (n, c, len) = h.dims3()?;
            let out_len = (len - kernel) / stride + 1;
            let taps = (0..kernel)
                .map(|j| {
                    let at: Vec<u32> = (0..out_len).map(|t| (t * stride + j) as u32).collect();
                    h.index_select(&Tensor::new(at.as_slice(), x.device())?, 2)
                })
                .collect::<candle_core::Result<Vec<_>>>()?;
            let fields = Tensor::stack(&taps, 3)?.permute((0, 2, 1, 3))?.reshape((
                n,
                out_len,
                c * kernel,
            ))?;
            let c_out = w.as_tensor().dim(0)?;
            h = fields
                .broadcast_matmul(&w.as_tensor().reshape((c_out, c * kernel))?.t()?)?
                .broadcast_add(b.as_tensor())?
                .transpose(1, 2)?;
            h = self.spec.activation.candle(&h)?;
            if self.spec.pool > 1 {
                let (n, c, l) = h.dims3()?;
                let kept = l / self.spec.pool * self.spec.pool;
                // The largest of each window as a reduction over a reshaped axis: its gradient
                // goes to the window's largest element (candle's `max_pool2d` backward gave
                // wrong gradients here, checked against finite differences).
                h = h
                    .narrow(2, 0, kept)?
                    .reshape((n, c, kept / self.spec.pool, self.spec.pool))?
                    .max(3)?;
            }
        }
        h.reshape((batch, ()))
    }
}

impl Trainable for ConvNet {
    fn store(&self) -> &VarStore {
        &self.store
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use rand::SeedableRng;

    fn spec() -> ConvSpec {
        ConvSpec {
            length: 40,
            channels: vec![2, 6, 4],
            kernel: 5,
            stride: 2,
            pool: 2,
            activation: Activation::Relu,
        }
    }

    #[test]
    fn lengths_follow_pytorchs_rule_and_bad_sizes_are_refused() {
        // (40 − 5)/2 + 1 = 18 → pool 9; (9 − 5)/2 + 1 = 3 → pool 1.
        assert_eq!(spec().lengths(), Some(vec![9, 1]));
        assert_eq!(spec().output(), 4);
        let short = ConvSpec {
            length: 6,
            ..spec()
        };
        assert!(matches!(short.check(), Err(WeightsError::Spec(_))));
        let none = ConvSpec {
            channels: vec![2],
            ..spec()
        };
        assert!(none.check().is_err());
    }

    #[test]
    fn the_engine_computes_what_the_candle_network_computes() {
        for activation in [Activation::Relu, Activation::Tanh, Activation::Elu] {
            for pool in [1, 2, 3] {
                let spec = ConvSpec {
                    activation,
                    pool,
                    length: 64,
                    ..spec()
                };
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(pool as u64);
                let net = ConvNet::new(&spec, &mut rng).expect("net");
                let mut engine =
                    ConvInference::new(&spec, &net.tensors().expect("tensors")).expect("engine");
                let batch = 3;
                let xs: Vec<f32> = (0..batch * 2 * 64)
                    .map(|i| ((i * 29 % 53) as f32 / 13.0) - 2.0)
                    .collect();
                let x = Tensor::from_slice(&xs, (batch, 2, 64), &Device::Cpu).expect("x");
                let want = net
                    .forward(&x)
                    .and_then(|t| t.to_vec2::<f32>())
                    .expect("forward");
                let mut got = vec![0.0; spec.output()];
                for (b, want) in want.iter().enumerate() {
                    engine
                        .forward(&xs[b * 128..(b + 1) * 128], &mut got)
                        .expect("forward");
                    for (g, w) in got.iter().zip(want) {
                        assert!(
                            (g - w).abs() < 1e-5,
                            "{activation:?} pool {pool}: {g} vs {w}"
                        );
                    }
                }
                assert_eq!(
                    engine.forward(&xs[..127], &mut got),
                    Err(ShapeError::Input {
                        expected: 128,
                        got: 127
                    })
                );
            }
        }
    }

    /// A two-layer network over 24-sample signals (convolution `stride`), and `batch` smooth
    /// signals for it.
    fn small_net(stride: usize, batch: usize) -> (ConvSpec, ConvNet, Tensor) {
        let spec = ConvSpec {
            length: 24,
            channels: vec![1, 4, 2],
            kernel: 3,
            stride,
            pool: 2,
            activation: Activation::Tanh,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let net = ConvNet::new(&spec, &mut rng).expect("net");
        let xs: Vec<f32> = (0..batch * 24)
            .map(|i| ((i / 24) as f32 * 0.3 + (i % 24) as f32 * 0.2).sin())
            .collect();
        let x = Tensor::from_slice(&xs, (batch, 1, 24), &Device::Cpu).expect("x");
        (spec, net, x)
    }

    /// Backpropagation through the convolutions and the pooling agrees with central
    /// differences of the loss.
    #[test]
    fn gradients_match_finite_differences() {
        let (_, net, x) = small_net(2, 4);
        let loss = |net: &ConvNet| {
            net.forward(&x)
                .and_then(|y| (y - 0.25)?.sqr()?.mean_all())
                .expect("loss")
        };
        let grads = loss(&net).backward().expect("backward");
        let base = net.tensors().expect("tensors");
        for name in ["net.0.weight", "net.0.bias", "net.3.weight", "net.3.bias"] {
            let v = net.store.get(name).expect("var");
            let g = grads
                .get(v)
                .and_then(|g| g.flatten_all().ok()?.to_vec1::<f32>().ok())
                .expect("gradient");
            for (k, g) in g.iter().enumerate().take(6) {
                let at = |d: f32| {
                    let mut t = base.clone();
                    t.get_mut(name).expect("tensor")[k] += d;
                    net.set_tensors(&t).expect("set");
                    f64::from(loss(&net).to_scalar::<f32>().expect("loss"))
                };
                let fd = (at(1e-3) - at(-1e-3)) / 2e-3;
                assert!(
                    (f64::from(*g) - fd).abs() < 2e-3 * fd.abs().max(0.05),
                    "{name}[{k}]: {g} vs {fd}"
                );
            }
            net.set_tensors(&base).expect("restore");
        }
    }

    #[test]
    fn training_through_the_pooling_fits_a_target() {
        let batch = 16;
        let (spec, net, x) = small_net(1, batch);
        let y = Tensor::zeros(
            (batch, spec.output()),
            candle_core::DType::F32,
            &Device::Cpu,
        )
        .and_then(|z| z + 0.25)
        .expect("y");
        let (before, after) = crate::nn::train::fit_briefly(net.vars(), 1e-2, 100, || {
            (net.forward(&x).expect("forward") - &y)
                .and_then(|d| d.sqr()?.mean_all())
                .expect("loss")
        });
        assert!(after < 0.1 * before, "{before} → {after}");
    }
}
