//! The paper's three networks over LIDAR scans, their engines and the policy file.
//!
//! - **ConvNet** ([`ConvClassifier`]): 1-D convolutions with max pooling over the normalised
//!   scan ([`normalise`]), flattened, one dense layer with ReLU — the *feature layer*, "the
//!   layer just before the output layer" — and a dense output of one logit per steering class.
//! - **LSTM alone**: an LSTM over the raw (normalised) scans, one step per scan, its head the
//!   class logits. The paper's point is that this input is too wide for an LSTM alone.
//! - **ConvNet → LSTM** (the proposed method, [`SteeringPolicy`]): the trained ConvNet's
//!   feature layer, frozen, feeds an LSTM, one step per scan, whose head is the class logits.
//!
//! Both LSTMs are *stateful*: trained by truncated backpropagation through time over windows
//! of scans with the state carried from window to window ([`train`]), and run one step per
//! scan from the start of a drive, exactly as the realtime policy runs. A network trained on
//! windows from a zero state would need the whole window re-run every scan to be evaluated as
//! it was trained.
//!
//! The engines are the shared library's allocation-free ones ([`crate::nn`]); the tables are
//! computed with them, so the numbers printed are those of the network the policy runs.

pub mod train;

use std::collections::HashMap;

use crate::nn::{
    Activation, Architecture, ConvInference, ConvSpec, LstmInference, LstmSpec, MlpInference,
    MlpSpec, ShapeError, Weights, WeightsError,
};

/// Steering classes: the joystick's levels, class [`STRAIGHT`] straight ahead.
pub const CLASSES: usize = 11;
/// The class of a centred joystick.
pub const STRAIGHT: usize = CLASSES / 2;

/// Why a scan was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ScanError {
    /// A scan of another length than the network's.
    #[error("a scan of {got} beams, the network reads {expected}")]
    Length {
        /// The network's beams.
        expected: usize,
        /// The scan's.
        got: usize,
    },
    /// A range that is NaN, infinite or negative.
    #[error("beam {beam}: range {value} is not a distance")]
    Range {
        /// Which beam.
        beam: usize,
        /// Its value.
        value: f32,
    },
}

/// The network's input from a scan: each range over `max_range`, a dropout (a range of 0,
/// "no return") and anything beyond the maximum read as the maximum. Refuses a scan of the
/// wrong length or with a range that is not a distance, before writing anything.
pub fn normalise(ranges: &[f32], max_range: f32, out: &mut [f32]) -> Result<(), ScanError> {
    if ranges.len() != out.len() {
        return Err(ScanError::Length {
            expected: out.len(),
            got: ranges.len(),
        });
    }
    if let Some((beam, &value)) = ranges
        .iter()
        .enumerate()
        .find(|(_, r)| !r.is_finite() || **r < 0.0)
    {
        return Err(ScanError::Range { beam, value });
    }
    for (o, &r) in out.iter_mut().zip(ranges) {
        *o = if r == 0.0 {
            1.0
        } else {
            (r / max_range).min(1.0)
        };
    }
    Ok(())
}

/// The baselines' input: the normalised scan averaged over blocks of `block` beams (the last
/// block may be shorter).
pub fn decimate(scan: &[f32], block: usize, out: &mut Vec<f32>) {
    out.extend(
        scan.chunks(block.max(1))
            .map(|c| c.iter().sum::<f32>() / c.len() as f32),
    );
}

/// The networks' sizes (the defaults are this reproduction's choices; `docs/ground_robot.md`
/// gives the reasons).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NetParams {
    /// Output channels of each convolution.
    pub channels: Vec<usize>,
    /// Kernel width of every convolution.
    pub kernel: usize,
    /// Stride of every convolution.
    pub stride: usize,
    /// Max-pooling width after every convolution.
    pub pool: usize,
    /// Units of the feature layer (the layer before the ConvNet's output).
    pub features: usize,
    /// Units of each LSTM.
    pub hidden: usize,
}

impl Default for NetParams {
    fn default() -> Self {
        Self {
            channels: vec![8, 16, 16],
            kernel: 5,
            stride: 2,
            pool: 2,
            features: 64,
            hidden: 32,
        }
    }
}

impl NetParams {
    /// The ConvNet's convolutions over scans of `beams`.
    pub fn conv(&self, beams: usize) -> ConvSpec {
        let mut channels = vec![1];
        channels.extend_from_slice(&self.channels);
        ConvSpec {
            length: beams,
            channels,
            kernel: self.kernel,
            stride: self.stride,
            pool: self.pool,
            activation: Activation::Relu,
        }
    }

    /// The ConvNet's dense part: flattened convolutions → feature layer (ReLU) → classes.
    pub fn head(&self, beams: usize) -> MlpSpec {
        MlpSpec::new(
            self.conv(beams).output(),
            &[self.features],
            CLASSES,
            Activation::Relu,
        )
    }

    /// An LSTM over `input` values per scan, one layer, a head of class logits.
    pub fn lstm(&self, input: usize) -> LstmSpec {
        LstmSpec {
            input,
            hidden: self.hidden,
            layers: 1,
            output: CLASSES,
        }
    }

    /// Refuses sizes that make no network for scans of `beams`.
    pub fn check(&self, beams: usize) -> Result<(), WeightsError> {
        self.conv(beams).check()?;
        self.head(beams).check()?;
        self.lstm(self.features).check()
    }
}

/// The index of the largest logit (the first of equals).
pub fn argmax(logits: &[f32]) -> usize {
    let mut best = 0;
    for (k, v) in logits.iter().enumerate() {
        if *v > logits[best] {
            best = k;
        }
    }
    best
}

/// Accuracy and RMSE (in class units) of predicted classes against the driver's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Score {
    /// Fraction of scans whose class was right.
    pub accuracy: f64,
    /// Root mean square of the class error.
    pub rmse: f64,
    /// Scans scored.
    pub n: usize,
}

impl Score {
    /// The score of `predicted` against `truth` (equal lengths; empty: zeros).
    pub fn of(predicted: &[usize], truth: &[usize]) -> Self {
        let n = predicted.len().min(truth.len());
        if n == 0 {
            return Self::default();
        }
        let (mut right, mut sq) = (0usize, 0.0);
        for (p, t) in predicted.iter().zip(truth) {
            right += usize::from(p == t);
            sq += (*p as f64 - *t as f64).powi(2);
        }
        Self {
            accuracy: right as f64 / n as f64,
            rmse: (sq / n as f64).sqrt(),
            n,
        }
    }
}

/// The trained ConvNet: tensors `conv.net.*` (the convolutions) and `head.net.*` (feature and
/// output layers), PyTorch's names under those prefixes.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvWeights {
    /// Beams per scan.
    pub beams: usize,
    /// The sizes.
    pub net: NetParams,
    /// Name → values.
    pub tensors: HashMap<String, Vec<f32>>,
}

/// Splits `prefix.`-named tensors out of `all`, the prefix removed.
fn under(all: &HashMap<String, Vec<f32>>, prefix: &str) -> HashMap<String, Vec<f32>> {
    all.iter()
        .filter_map(|(k, v)| Some((k.strip_prefix(prefix)?.to_owned(), v.clone())))
        .collect()
}

/// Adds `part`'s tensors to `all` under `prefix.`.
pub(crate) fn with_prefix(
    all: &mut HashMap<String, Vec<f32>>,
    prefix: &str,
    part: HashMap<String, Vec<f32>>,
) {
    all.extend(part.into_iter().map(|(k, v)| (format!("{prefix}.{k}"), v)));
}

/// The ConvNet alone, one scan at a time, allocation-free after construction: the class
/// logits, or the feature layer for the LSTM.
pub struct ConvClassifier {
    conv: ConvInference,
    /// The feature layer alone (its ReLU applied here).
    feature: MlpInference,
    /// The output layer alone.
    output: MlpInference,
    input: Vec<f32>,
    flat: Vec<f32>,
    features: Vec<f32>,
    max_range: f32,
}

impl ConvClassifier {
    /// The engine for `w`, reading scans whose maximum range is `max_range`.
    pub fn new(w: &ConvWeights, max_range: f32) -> Result<Self, WeightsError> {
        let conv_spec = w.net.conv(w.beams);
        let conv = ConvInference::new(&conv_spec, &under(&w.tensors, "conv."))?;
        let head = under(&w.tensors, "head.");
        let flat = conv_spec.output();
        let layer = |k: usize, i: usize, o: usize| -> Result<MlpInference, WeightsError> {
            let spec = MlpSpec::new(i, &[], o, Activation::Relu);
            let take = |part: &str| {
                head.get(&format!("net.{}.{part}", 2 * k))
                    .cloned()
                    .ok_or(WeightsError::Spec("the ConvNet's dense layers are missing"))
            };
            let tensors = HashMap::from([
                ("net.0.weight".to_owned(), take("weight")?),
                ("net.0.bias".to_owned(), take("bias")?),
            ]);
            MlpInference::new(&Weights {
                spec,
                tensors,
                version: 0,
            })
        };
        Ok(Self {
            feature: layer(0, flat, w.net.features)?,
            output: layer(1, w.net.features, CLASSES)?,
            conv,
            input: vec![0.0; w.beams],
            flat: vec![0.0; flat],
            features: vec![0.0; w.net.features],
            max_range,
        })
    }

    /// Beams per scan.
    pub fn beams(&self) -> usize {
        self.input.len()
    }

    /// The feature layer for a scan of raw ranges.
    pub fn features(&mut self, ranges: &[f32]) -> Result<&[f32], ScanError> {
        normalise(ranges, self.max_range, &mut self.input)?;
        self.features_of_normalised()
    }

    /// The feature layer for the scan in `self.input`.
    fn features_of_normalised(&mut self) -> Result<&[f32], ScanError> {
        let flat = self.flat.len();
        let shape = |e: ShapeError| ScanError::Length {
            expected: flat,
            got: match e {
                ShapeError::Input { got, .. } => got,
                _ => 0,
            },
        };
        self.conv
            .forward(&self.input, &mut self.flat)
            .map_err(shape)?;
        self.feature
            .forward(&self.flat, &mut self.features)
            .map_err(shape)?;
        for f in &mut self.features {
            *f = f.max(0.0);
        }
        Ok(&self.features)
    }

    /// The feature layer for an already normalised scan.
    pub fn features_normalised(&mut self, scan: &[f32]) -> Result<&[f32], ScanError> {
        if scan.len() != self.input.len() {
            return Err(ScanError::Length {
                expected: self.input.len(),
                got: scan.len(),
            });
        }
        self.input.copy_from_slice(scan);
        self.features_of_normalised()
    }

    /// The class logits of an already normalised scan.
    pub fn logits_normalised(
        &mut self,
        scan: &[f32],
        logits: &mut [f32; CLASSES],
    ) -> Result<(), ScanError> {
        self.features_normalised(scan)?;
        self.output
            .forward(&self.features, logits)
            .map_err(|_| ScanError::Length {
                expected: CLASSES,
                got: logits.len(),
            })
    }
}

/// The LSTM of a sequence model, with its state: one step per scan.
pub struct SeqClassifier {
    lstm: LstmInference,
}

impl SeqClassifier {
    /// The engine for LSTM tensors `lstm.*` / `head.*` of `spec`.
    pub fn new(spec: &LstmSpec, tensors: &HashMap<String, Vec<f32>>) -> Result<Self, WeightsError> {
        Ok(Self {
            lstm: LstmInference::new(spec, tensors)?,
        })
    }

    /// Zeroes the state (the start of a drive).
    pub fn reset(&mut self) {
        self.lstm.reset();
    }

    /// One step on `x`: the class logits.
    pub fn step(&mut self, x: &[f32], logits: &mut [f32; CLASSES]) -> Result<(), ShapeError> {
        self.lstm.step(x, logits)
    }
}

/// The policy file's architecture: the ConvNet's convolutions and feature layer, and the
/// LSTM over the features.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicySpec {
    /// Beams per scan.
    pub beams: usize,
    /// The sizes.
    pub net: NetParams,
}

impl Architecture for PolicySpec {
    fn model(&self) -> String {
        "ground_robot.steering".into()
    }

    fn architecture(&self) -> String {
        format!(
            "convnet-lstm v1: {} + {} + {}",
            self.net.conv(self.beams).architecture(),
            self.net.head(self.beams).architecture(),
            self.net.lstm(self.net.features).architecture()
        )
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let prefixed = |p: &str, v: Vec<(String, Vec<usize>)>| {
            v.into_iter()
                .map(|(k, s)| (format!("{p}.{k}"), s))
                .collect::<Vec<_>>()
        };
        let mut v = prefixed("conv", self.net.conv(self.beams).tensor_shapes());
        v.extend(prefixed("head", self.net.head(self.beams).tensor_shapes()));
        v.extend(prefixed(
            "seq",
            self.net.lstm(self.net.features).tensor_shapes(),
        ));
        v
    }
}

/// The proposed method as the realtime policy runs it: per scan, the ConvNet's features and
/// one LSTM step; no allocation after construction.
pub struct SteeringPolicy {
    conv: ConvClassifier,
    seq: SeqClassifier,
    logits: [f32; CLASSES],
}

impl SteeringPolicy {
    /// The policy of a file's checked weights.
    pub fn new(w: &Weights<PolicySpec>, max_range: f32) -> Result<Self, WeightsError> {
        let spec = &w.spec;
        let conv = ConvClassifier::new(
            &ConvWeights {
                beams: spec.beams,
                net: spec.net.clone(),
                tensors: w.tensors.clone(),
            },
            max_range,
        )?;
        let seq = SeqClassifier::new(
            &spec.net.lstm(spec.net.features),
            &under(&w.tensors, "seq."),
        )?;
        Ok(Self {
            conv,
            seq,
            logits: [0.0; CLASSES],
        })
    }

    /// Reads a policy file for scans of `beams` with the networks `net` (refused if it was
    /// written for other sizes).
    pub fn from_file(
        bytes: &[u8],
        beams: usize,
        net: &NetParams,
        max_range: f32,
    ) -> Result<Self, WeightsError> {
        let spec = PolicySpec {
            beams,
            net: net.clone(),
        };
        Self::new(&Weights::from_safetensors(bytes, &spec)?, max_range)
    }

    /// Zeroes the LSTM's state (the start of a drive).
    pub fn reset(&mut self) {
        self.seq.reset();
    }

    /// The steering class for a scan of raw ranges; a refused scan leaves the state as it was.
    pub fn decide(&mut self, ranges: &[f32]) -> Result<usize, ScanError> {
        let features = self.conv.features(ranges)?;
        self.seq
            .step(features, &mut self.logits)
            .map_err(|_| ScanError::Length {
                expected: ranges.len(),
                got: ranges.len(),
            })?;
        Ok(argmax(&self.logits))
    }

    /// The logits of the last decision.
    pub fn logits(&self) -> &[f32; CLASSES] {
        &self.logits
    }
}

#[cfg(test)]
mod tests;
