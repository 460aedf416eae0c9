//! candle implementations of the same networks, built from the same safetensors files: the
//! reference the engines are tested against and the baseline the `inference` bench races.
//!
//! They use candle-nn's own layers ([`candle_nn::rnn::lstm`], [`candle_nn::rnn::gru`],
//! [`candle_nn::linear()`]), not a port of our loops, so that a shared misreading of PyTorch's
//! layout would show as a mismatch against the PyTorch fixtures. Their tensors are plain
//! (not `Var`s), so candle records no graph for gradients: this is candle's forward as fast as it
//! runs on the CPU.
//!
//! Also here: random weights (uniform in ±1/√fan, as PyTorch initialises these layers) as candle
//! tensors, and [`to_safetensors`], the bytes candle writes for them.

use std::collections::HashMap;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::rnn::{GRU, GRUConfig, LSTM, LSTMConfig, RNN};
use candle_nn::{Linear, VarBuilder};
use rand::SeedableRng;

use super::kernels::Activation;
use super::lstm::LstmSpec;
use super::mlp::MlpSpec;
use super::weights::Architecture;

/// The safetensors bytes of `tensors`, as candle writes them: `candle_core::safetensors::save`
/// serialises the same map through candle's `View` of a tensor, to a file instead.
pub fn to_safetensors(
    tensors: &HashMap<String, Tensor>,
) -> Result<Vec<u8>, safetensors::SafeTensorError> {
    safetensors::serialize(tensors, None)
}

fn uniform(shape: &[usize], bound: f64, rng: &mut impl rand::Rng) -> candle_core::Result<Tensor> {
    let n: usize = shape.iter().product();
    Tensor::from_vec(super::train::uniform(n, bound, rng), shape, &Device::Cpu)
}

/// Random weights for `spec` under [`LstmSpec::tensor_shapes`]' names, from `seed`.
pub fn random_lstm(spec: &LstmSpec, seed: u64) -> candle_core::Result<HashMap<String, Tensor>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let bound = 1.0 / (spec.hidden as f64).sqrt();
    spec.tensor_shapes()
        .into_iter()
        .map(|(name, shape)| Ok((name, uniform(&shape, bound, &mut rng)?)))
        .collect()
}

/// Random weights for `spec` under [`MlpSpec::tensor_shapes`]' names, from `seed`.
pub fn random_mlp(spec: &MlpSpec, seed: u64) -> candle_core::Result<HashMap<String, Tensor>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    spec.tensor_shapes()
        .into_iter()
        .enumerate()
        .map(|(i, (name, shape))| {
            let fan_in = spec.sizes.get(i / 2).copied().unwrap_or(1).max(1);
            let bound = 1.0 / (fan_in as f64).sqrt();
            Ok((name, uniform(&shape, bound, &mut rng)?))
        })
        .collect()
}

/// A stacked LSTM and linear head in candle-nn, reading [`LstmInference`]'s tensors.
///
/// [`LstmInference`]: super::LstmInference
pub struct CandleLstm {
    layers: Vec<LSTM>,
    head: Linear,
}

impl CandleLstm {
    /// The network for `spec` from safetensors `bytes`.
    pub fn from_safetensors(bytes: &[u8], spec: &LstmSpec) -> candle_core::Result<Self> {
        let vb = VarBuilder::from_slice_safetensors(bytes, DType::F32, &Device::Cpu)?;
        let layers = (0..spec.layers)
            .map(|k| {
                let input = if k == 0 { spec.input } else { spec.hidden };
                let config = LSTMConfig {
                    layer_idx: k,
                    ..LSTMConfig::default()
                };
                candle_nn::rnn::lstm(input, spec.hidden, config, vb.pp("lstm"))
            })
            .collect::<candle_core::Result<_>>()?;
        let head = candle_nn::linear(spec.hidden, spec.output, vb.pp("head"))?;
        Ok(Self { layers, head })
    }

    /// The head's output after the last step of `xs` `[batch, steps, input]` (at least one
    /// step), from zero state: `[batch, output]`.
    pub fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = xs.clone();
        let mut last = None;
        for layer in &self.layers {
            let states = layer.seq(&x)?;
            last = states.last().map(|s| s.h().clone());
            x = layer.states_to_tensor(&states)?;
        }
        let h = last.ok_or_else(|| candle_core::Error::Msg("an empty sequence".into()))?;
        self.head.forward(&h)
    }
}

/// A stacked GRU (`gru.*`) and linear head (`head.*`) in candle-nn: the reference for the
/// PyTorch GRU fixture, and candle's forward without gradient tracking for the bench (the
/// training network [`super::GruNet`] holds `Var`s). The sizes are an
/// [`LstmSpec`]'s four numbers.
pub struct CandleGruStack {
    layers: Vec<GRU>,
    head: Linear,
}

impl CandleGruStack {
    /// The network for `spec` from safetensors `bytes` holding PyTorch's `nn.GRU` names under
    /// `gru.` (other tensors, such as the H₂Arm normalisation, are ignored).
    pub fn from_safetensors(bytes: &[u8], spec: &LstmSpec) -> candle_core::Result<Self> {
        let mut tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?;
        let mut layers = Vec::with_capacity(spec.layers);
        for k in 0..spec.layers {
            // candle-nn's GRU reads layer 0's names only: give it layer k's under those.
            let mut own = HashMap::new();
            for part in ["weight_ih", "weight_hh", "bias_ih", "bias_hh"] {
                let name = format!("gru.{part}_l{k}");
                let t = tensors
                    .remove(&name)
                    .ok_or_else(|| candle_core::Error::CannotFindTensor { path: name })?;
                own.insert(format!("{part}_l0"), t);
            }
            let vb = VarBuilder::from_tensors(own, DType::F32, &Device::Cpu);
            let input = if k == 0 { spec.input } else { spec.hidden };
            layers.push(candle_nn::rnn::gru(
                input,
                spec.hidden,
                GRUConfig::default(),
                vb,
            )?);
        }
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
        let head = candle_nn::linear(spec.hidden, spec.output, vb.pp("head"))?;
        Ok(Self { layers, head })
    }

    /// The head's output after the last step of `xs` `[batch, steps, input]` (at least one
    /// step), from zero state: `[batch, output]`.
    pub fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = xs.clone();
        let mut last = None;
        for layer in &self.layers {
            let states = layer.seq(&x)?;
            last = states.last().map(|s| s.h().clone());
            // candle-nn's GRU `states_to_tensor` concatenates the steps along the features
            // (`[batch, steps·h]`); the next layer wants them stacked, as the LSTM's are.
            let hs: Vec<Tensor> = states.iter().map(|s| s.h().clone()).collect();
            x = Tensor::stack(&hs, 1)?;
        }
        let h = last.ok_or_else(|| candle_core::Error::Msg("an empty sequence".into()))?;
        self.head.forward(&h)
    }
}

/// A perceptron in candle-nn, reading [`MlpInference`]'s tensors.
///
/// [`MlpInference`]: super::MlpInference
pub struct CandleMlp {
    layers: Vec<Linear>,
    activation: Activation,
}

impl CandleMlp {
    /// The network for `spec` from safetensors `bytes`.
    pub fn from_safetensors(bytes: &[u8], spec: &MlpSpec) -> candle_core::Result<Self> {
        let vb = VarBuilder::from_slice_safetensors(bytes, DType::F32, &Device::Cpu)?;
        let layers = spec
            .sizes
            .windows(2)
            .enumerate()
            .map(|(k, pair)| candle_nn::linear(pair[0], pair[1], vb.pp("net").pp(2 * k)))
            .collect::<candle_core::Result<_>>()?;
        Ok(Self {
            layers,
            activation: spec.activation,
        })
    }

    /// The outputs for `x` `[batch, input]`: `[batch, output]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = x.clone();
        let last = self.layers.len().saturating_sub(1);
        for (k, layer) in self.layers.iter().enumerate() {
            x = layer.forward(&x)?;
            if k < last {
                x = self.activation.candle(&x)?;
            }
        }
        Ok(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::tensors::TensorFile;
    use crate::nn::{Affine, GruInference, GruSpec, Normalisation, ScaleForm};

    #[test]
    fn bytes_equal_what_candle_saves_to_a_file() {
        let spec = LstmSpec {
            input: 3,
            hidden: 5,
            layers: 2,
            output: 2,
        };
        let tensors = random_lstm(&spec, 4).expect("weights");
        let path =
            std::env::temp_dir().join(format!("nn-reference-{}.safetensors", std::process::id()));
        candle_core::safetensors::save(&tensors, &path).expect("candle save");
        let saved = std::fs::read(&path).expect("read back");
        let _ = std::fs::remove_file(&path);
        assert_eq!(to_safetensors(&tensors).expect("serialise"), saved);
        // And the reader sees candle's tensors, values included.
        let file = TensorFile::open(&saved).expect("open");
        let want = tensors["lstm.weight_hh_l1"]
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>());
        assert_eq!(
            file.read("lstm.weight_hh_l1", &[20, 5]).expect("read"),
            want.expect("values")
        );
    }

    #[derive(serde::Deserialize)]
    struct GruFixture {
        input: usize,
        hidden: usize,
        layers: usize,
        output: usize,
        /// `[batch, steps, input]`.
        x: Vec<Vec<Vec<f32>>>,
        /// `[batch, output]`: PyTorch's head output after the last step.
        y: Vec<Vec<f32>>,
    }

    /// The PyTorch `nn.GRU` fixture through [`GruInference`] (with identity normalisation)
    /// and through candle-nn's GRU.
    #[test]
    fn pytorch_gru_fixture_matches_gru_inference_and_candle() {
        let fixture: GruFixture =
            serde_json::from_str(include_str!("fixtures/gru.json")).expect("fixture");
        let bytes = include_bytes!("fixtures/gru.safetensors");
        let gru = GruSpec {
            input: fixture.input,
            hidden: fixture.hidden,
            layers: fixture.layers,
            output: fixture.output,
            window: fixture.x[0].len(),
        };
        assert_eq!((fixture.input, fixture.output), (3, 3));
        let file = TensorFile::open(bytes).expect("open");
        let tensors: HashMap<String, Vec<f32>> = gru
            .tensor_shapes()
            .into_iter()
            .map(|(name, shape)| {
                let values = file.read(&name, &shape).expect("PyTorch tensor");
                (name, values)
            })
            .collect();
        let norm = Normalisation {
            input: Affine::identity(3, ScaleForm::Gain),
            output: Affine::identity(3, ScaleForm::Spread),
        };
        let mut engine = GruInference::new(&gru, &tensors, norm).expect("engine");
        let spec = LstmSpec {
            input: fixture.input,
            hidden: fixture.hidden,
            layers: fixture.layers,
            output: fixture.output,
        };
        let candle = CandleGruStack::from_safetensors(bytes, &spec).expect("candle net");
        for (b, (xs, y)) in fixture.x.iter().zip(&fixture.y).enumerate() {
            let errors: Vec<[f64; 3]> = xs
                .iter()
                .map(|x| [f64::from(x[0]), f64::from(x[1]), f64::from(x[2])])
                .collect();
            let mut got = [0.0; 3];
            engine.forward(&errors, &mut got).expect("forward");
            let flat: Vec<f32> = xs.iter().flatten().copied().collect();
            let x = Tensor::from_slice(&flat, (1, xs.len(), 3), &Device::Cpu).expect("x");
            let from_candle = candle
                .forward(&x)
                .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
                .expect("candle forward");
            for k in 0..3 {
                let want = f64::from(y[k]);
                let tolerance = 1e-5 * want.abs().max(1.0);
                assert!(
                    (got[k] - want).abs() <= tolerance,
                    "{b}/{k}: {} vs {want}",
                    got[k]
                );
                let c = f64::from(from_candle[k]);
                assert!(
                    (c - want).abs() <= tolerance,
                    "candle {b}/{k}: {c} vs {want}"
                );
            }
        }
    }
}
