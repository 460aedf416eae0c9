//! A multilayer perceptron, PyTorch's `nn.Sequential` of `Linear` layers with one activation
//! between each two, allocation-free.
//!
//! For `sizes = [n₀, n₁, …, n_L]` the network is `L` linear layers, `n_k → n_{k+1}`, with the
//! activation after every one but the last (a policy's output is unbounded; squash it outside if
//! needed). Tensors are PyTorch's names for a module whose attribute `net` is the `Sequential`:
//! the linear layers sit at the even indices and the activations (no parameters) between them,
//! so layer `k` is `net.{2k}.weight` `[n_{k+1}, n_k]` and `net.{2k}.bias` `[n_{k+1}]`.
//!
//! Each layer's output is written into its own padded buffer (the next layer's input), so the
//! zero padding the matrix products rely on is never overwritten.

use super::kernels::{self, PaddedMatrix};
use super::tensors::TensorFile;
use super::{LoadError, ShapeError};

/// The activation between the linear layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `nn.Tanh`.
    Tanh,
    /// `nn.ReLU`.
    Relu,
    /// `nn.ELU` with α = 1.
    Elu,
}

/// The layer sizes and activation of a perceptron.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpSpec {
    /// Input size, the hidden sizes, then the output size.
    pub sizes: Vec<usize>,
    /// The activation after every layer but the last.
    pub activation: Activation,
}

impl MlpSpec {
    /// Every tensor name and shape the weights file must hold.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = Vec::with_capacity(2 * self.sizes.len());
        for (k, pair) in self.sizes.windows(2).enumerate() {
            v.push((format!("net.{}.weight", 2 * k), vec![pair[1], pair[0]]));
            v.push((format!("net.{}.bias", 2 * k), vec![pair[1]]));
        }
        v
    }

    /// Refuses sizes that make no network.
    pub fn check(&self) -> Result<(), LoadError> {
        if self.sizes.len() < 2 {
            return Err(LoadError::Spec(
                "an MLP needs at least an input and an output size",
            ));
        }
        if self.sizes.contains(&0) {
            return Err(LoadError::Spec("MLP layer sizes must be at least 1"));
        }
        Ok(())
    }

    fn input(&self) -> usize {
        self.sizes.first().copied().unwrap_or(0)
    }

    fn output(&self) -> usize {
        self.sizes.last().copied().unwrap_or(0)
    }
}

struct Dense {
    weights: PaddedMatrix,
    bias: Vec<f32>,
}

/// Allocation-free inference of a perceptron.
pub struct MlpInference {
    spec: MlpSpec,
    layers: Vec<Dense>,
    /// `activations[k]`: the input of layer `k`, padded with zeros.
    activations: Vec<Vec<f32>>,
}

impl MlpInference {
    /// Reads and checks the weights for `spec` from safetensors `bytes` (other tensors in the
    /// file are ignored) and allocates every buffer the forward pass uses.
    pub fn from_safetensors(bytes: &[u8], spec: &MlpSpec) -> Result<Self, LoadError> {
        spec.check()?;
        let file = TensorFile::open(bytes)?;
        let mut layers = Vec::with_capacity(spec.sizes.len() - 1);
        let mut activations = Vec::with_capacity(spec.sizes.len() - 1);
        for (k, pair) in spec.sizes.windows(2).enumerate() {
            let (n_in, n_out) = (pair[0], pair[1]);
            let w = file.read(&format!("net.{}.weight", 2 * k), &[n_out, n_in])?;
            let bias = file.read(&format!("net.{}.bias", 2 * k), &[n_out])?;
            let weights = PaddedMatrix::from_rows(n_out, &[(&w, n_in)]);
            activations.push(vec![0.0; weights.stride()]);
            layers.push(Dense { weights, bias });
        }
        Ok(Self {
            spec: spec.clone(),
            layers,
            activations,
        })
    }

    /// The sizes this engine runs.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// Writes the network's output for input `x` (`sizes[0]` values) into `out` (the last
    /// size's values).
    pub fn forward(&mut self, x: &[f32], out: &mut [f32]) -> Result<(), ShapeError> {
        if x.len() != self.spec.input() {
            return Err(ShapeError::Input {
                expected: self.spec.input(),
                got: x.len(),
            });
        }
        if out.len() != self.spec.output() {
            return Err(ShapeError::Output {
                expected: self.spec.output(),
                got: out.len(),
            });
        }
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.forward_avx512(x, out) };
                return Ok(());
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.forward_avx2(x, out) };
                return Ok(());
            }
        }
        self.forward_portable(x, out);
        Ok(())
    }

    /// [`forward`](Self::forward) compiled for AVX-512 (the same operations in the same order,
    /// so the same bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn forward_avx512(&mut self, x: &[f32], out: &mut [f32]) {
        self.forward_portable(x, out);
    }

    /// [`forward`](Self::forward) compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn forward_avx2(&mut self, x: &[f32], out: &mut [f32]) {
        self.forward_portable(x, out);
    }

    #[inline(always)]
    fn forward_portable(&mut self, x: &[f32], out: &mut [f32]) {
        if let Some(first) = self.activations.first_mut() {
            first[..x.len()].copy_from_slice(x);
        }
        let last = self.layers.len() - 1;
        let activation = self.spec.activation;
        for (k, layer) in self.layers.iter().enumerate() {
            if k == last {
                layer.weights.matvec(&layer.bias, &self.activations[k], out);
                break;
            }
            let (done, rest) = self.activations.split_at_mut(k + 1);
            let (input, output) = (&done[k], &mut rest[0]);
            let n = layer.weights.rows();
            layer.weights.matvec(&layer.bias, input, &mut output[..n]);
            let y = &mut output[..n];
            match activation {
                Activation::Tanh => y.iter_mut().for_each(|v| *v = kernels::tanh(*v)),
                Activation::Relu => y.iter_mut().for_each(|v| *v = kernels::relu(*v)),
                Activation::Elu => y.iter_mut().for_each(|v| *v = kernels::elu(*v)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::reference::{self, CandleMlp};
    use crate::nn::tensors::TensorError;
    use candle_core::{Device, Tensor};

    /// `got` equals `want` within 1e-5, relative to `max(1, |want|)`.
    fn assert_close(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}");
        for (k, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-5 * w.abs().max(1.0),
                "{what} output {k}: {g} vs {w}"
            );
        }
    }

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
                let mut portable = vec![0.0; n_out];
                for b in 0..batch {
                    let x = &xs[b * n_in..(b + 1) * n_in];
                    engine.forward(x, &mut got).expect("forward");
                    let what = format!("{spec:?}, sample {b}");
                    assert_close(&got, &want[b * n_out..(b + 1) * n_out], &what);
                    engine.forward_portable(x, &mut portable);
                    assert_eq!(
                        got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        portable.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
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
            Some(LoadError::Tensor(TensorError::NotSafetensors(_)))
        ));
        let wider = MlpSpec {
            sizes: vec![4, 11, 2],
            ..spec.clone()
        };
        assert!(matches!(
            load(&bytes, &wider),
            Some(LoadError::Tensor(TensorError::Shape { name, .. })) if name == "net.0.weight"
        ));
        let deeper = MlpSpec {
            sizes: vec![4, 10, 2, 2],
            ..spec.clone()
        };
        assert!(matches!(
            load(&bytes, &deeper),
            Some(LoadError::Tensor(TensorError::Missing { name })) if name == "net.4.weight"
        ));
        let mut nan = tensors;
        let w = Tensor::from_slice(&[f32::NAN; 20], (2, 10), &Device::Cpu).expect("w");
        nan.insert("net.2.weight".into(), w);
        assert!(matches!(
            load(&reference::to_safetensors(&nan).expect("serialise"), &spec),
            Some(LoadError::Tensor(TensorError::NonFinite { name, index: 0 })) if name == "net.2.weight"
        ));
        for sizes in [vec![4], vec![4, 0, 2]] {
            let spec = MlpSpec {
                sizes,
                ..spec.clone()
            };
            assert!(matches!(load(&bytes, &spec), Some(LoadError::Spec(_))));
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
            serde_json::from_str(include_str!("fixtures/mlp.json")).expect("fixture");
        assert_eq!(fixture.activation, "tanh");
        let spec = MlpSpec {
            sizes: fixture.sizes,
            activation: Activation::Tanh,
        };
        let bytes = include_bytes!("fixtures/mlp.safetensors");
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
}
