//! Training the steering networks in candle, and their predictions through the engines.
//!
//! The data are drives: scans in time order with the driver's class for each, grouped in
//! runs ([`Drives`]). The tail of every training run (`validation` of it) is held out for
//! early stopping; the test runs are never seen here.
//!
//! - [`ConvTraining`]: the ConvNet on single scans, cross-entropy, Adam, shuffled batches, an
//!   epoch per call (so the trainer actor reports progress and stops on Ctrl-C between
//!   epochs), the best held-out epoch kept.
//! - [`SeqTraining`]: an LSTM over per-scan inputs (the ConvNet's features, or the raw scan),
//!   trained statefully: each run is cut into streams of `stream` scans, a batch of streams
//!   goes through in windows of `window` scans, the state carried (detached) from one window
//!   to the next, so the network learns to run one step per scan from a drive's start. Its
//!   held-out loss streams the engine over each whole training run and scores the tail.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::ops::Range;

use candle_core::{Device, Tensor, Var};

use super::{CLASSES, ConvClassifier, ConvWeights, NetParams, ScanError, SeqClassifier, argmax};
use crate::nn::train::{Batches, EarlyStopping, Progress, adam, shuffle, step};
use crate::nn::{ConvNet, LstmNet, LstmSpec, MlpNet, Trainable, WeightsError};

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// The networks' sizes or weights were refused.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// A scan the engines refused.
    #[error(transparent)]
    Scan(#[from] ScanError),
    /// Nothing to train on.
    #[error("no training scans (every run is shorter than two scans)")]
    Empty,
}

/// Scans in time order, grouped in runs.
#[derive(Clone, Copy, Debug)]
pub struct Drives<'a> {
    /// Normalised scans, `beams` values each, row after row.
    pub scans: &'a [f32],
    /// Values per scan.
    pub beams: usize,
    /// The driver's class per scan.
    pub classes: &'a [usize],
    /// The runs, each a range of rows.
    pub runs: &'a [Range<usize>],
}

impl Drives<'_> {
    /// Row `i`.
    pub fn scan(&self, i: usize) -> &[f32] {
        &self.scans[i * self.beams..(i + 1) * self.beams]
    }

    /// Each run split into its first part and its held-out tail (`validation` of it, at
    /// least one scan where the run has two and `validation > 0`).
    pub fn split(&self, validation: f64) -> (Vec<Range<usize>>, Vec<Range<usize>>) {
        let (mut fit, mut held) = (Vec::new(), Vec::new());
        for r in self.runs {
            let n = r.len();
            let mut tail = (n as f64 * validation).round() as usize;
            if validation > 0.0 && n >= 2 {
                tail = tail.clamp(1, n - 1);
            }
            fit.push(r.start..r.end - tail);
            if tail > 0 {
                held.push(r.end - tail..r.end);
            }
        }
        (fit, held)
    }
}

/// Training settings of the three networks (defaults: this reproduction's choices).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrainParams {
    /// Most epochs of the ConvNet.
    pub epochs: usize,
    /// Most epochs of each LSTM.
    pub seq_epochs: usize,
    /// Scans per ConvNet batch.
    pub batch: usize,
    /// Streams per LSTM batch.
    pub streams: usize,
    /// Scans per stream (each starts from a zero state).
    pub stream: usize,
    /// Scans per window of truncated backpropagation through time.
    pub window: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Epochs without a better held-out loss before stopping.
    pub patience: usize,
    /// The tail of each training run held out for early stopping.
    pub validation: f64,
    /// Gradient clipping (global norm; 0: none).
    pub clip: f64,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            epochs: 30,
            seq_epochs: 30,
            batch: 64,
            streams: 16,
            stream: 240,
            window: 16,
            learning_rate: 1e-3,
            patience: 5,
            validation: 0.2,
            clip: 1.0,
        }
    }
}

impl TrainParams {
    /// Refuses settings that train nothing.
    pub fn check(&self) -> Result<(), &'static str> {
        if [
            self.epochs,
            self.seq_epochs,
            self.batch,
            self.streams,
            self.window,
        ]
        .contains(&0)
            || self.stream < self.window
        {
            return Err("epochs, batches and the window must be at least 1, stream ≥ window");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err("learning_rate must be positive");
        }
        if !(0.0..0.9).contains(&self.validation) || self.clip.is_nan() || self.clip < 0.0 {
            return Err("validation in [0, 0.9), clip ≥ 0");
        }
        Ok(())
    }
}

/// One epoch's losses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Epoch {
    /// Epochs done.
    pub epoch: usize,
    /// Mean training cross-entropy.
    pub train_loss: f64,
    /// Held-out cross-entropy.
    pub held_out: f64,
    /// Training is over (the epochs are spent or the held-out loss stalled).
    pub done: bool,
}

fn labels(classes: &[usize], rows: impl Iterator<Item = usize>) -> candle_core::Result<Tensor> {
    let y: Vec<u32> = rows.map(|i| classes[i] as u32).collect();
    let n = y.len();
    Tensor::from_vec(y, n, &Device::Cpu)
}

fn all_rows(ranges: &[Range<usize>]) -> Vec<usize> {
    ranges.iter().flat_map(|r| r.clone()).collect()
}

/// The ConvNet in training; see the module docs.
pub struct ConvTraining {
    conv: ConvNet,
    head: MlpNet,
    opt: candle_nn::AdamW,
    vars: Vec<Var>,
    batches: Batches,
    batches_per_epoch: usize,
    /// Batches of the running epoch still to do (0: none running).
    left: usize,
    /// Its summed training loss so far.
    total: f64,
    held: Vec<usize>,
    stop: EarlyStopping<HashMap<String, Vec<f32>>>,
    epoch: usize,
    net: NetParams,
    p: TrainParams,
    beams: usize,
}

impl ConvTraining {
    /// Fresh networks for `d`'s scans, from `rng`.
    pub fn new(
        d: &Drives,
        net: &NetParams,
        p: &TrainParams,
        rng: &mut super::super::Rng,
    ) -> Result<Self, TrainError> {
        net.check(d.beams)?;
        let (fit, held) = d.split(p.validation);
        let rows = all_rows(&fit);
        if rows.is_empty() {
            return Err(TrainError::Empty);
        }
        let conv = ConvNet::new(&net.conv(d.beams), rng)?;
        let head = MlpNet::new(&net.head(d.beams), rng, 1.0)?;
        let mut vars = conv.vars();
        vars.extend(head.vars());
        let opt = adam(vars.clone(), p.learning_rate, 0.0)?;
        let batches_per_epoch = rows.len().div_ceil(p.batch);
        Ok(Self {
            conv,
            head,
            opt,
            vars,
            batches: Batches::new(rows, p.batch),
            batches_per_epoch,
            left: 0,
            total: 0.0,
            held: all_rows(&held),
            stop: EarlyStopping::new(Some(p.patience)),
            epoch: 0,
            net: net.clone(),
            p: p.clone(),
            beams: d.beams,
        })
    }

    fn logits(&self, d: &Drives, rows: &[usize]) -> candle_core::Result<Tensor> {
        let mut x = Vec::with_capacity(rows.len() * d.beams);
        for &i in rows {
            x.extend_from_slice(d.scan(i));
        }
        let x = Tensor::from_vec(x, (rows.len(), 1, d.beams), &Device::Cpu)?;
        self.head.forward(&self.conv.forward(&x)?)
    }

    fn snapshot(&self) -> candle_core::Result<HashMap<String, Vec<f32>>> {
        conv_snapshot(&self.conv, &self.head)
    }

    /// One whole epoch, then the held-out loss.
    pub fn epoch(&mut self, d: &Drives, rng: &mut super::super::Rng) -> Result<Epoch, TrainError> {
        loop {
            if let Some(e) = self.advance(d, rng, usize::MAX)? {
                return Ok(e);
            }
        }
    }

    /// At most `batches` optimiser steps of the running epoch (a new one if none runs); the
    /// epoch's losses once it is complete. Steps in chunks train exactly as whole epochs do.
    pub fn advance(
        &mut self,
        d: &Drives,
        rng: &mut super::super::Rng,
        batches: usize,
    ) -> Result<Option<Epoch>, TrainError> {
        if self.left == 0 {
            self.left = self.batches_per_epoch;
            self.total = 0.0;
        }
        let n = self.left.min(batches.max(1));
        for _ in 0..n {
            let rows = self.batches.next(rng).to_vec();
            let loss = candle_nn::loss::cross_entropy(
                &self.logits(d, &rows)?,
                &labels(d.classes, rows.iter().copied())?,
            )?;
            self.total += f64::from(loss.to_scalar::<f32>()?);
            step(&mut self.opt, &self.vars, &loss, self.p.clip)?;
        }
        self.left -= n;
        if self.left > 0 {
            return Ok(None);
        }
        self.epoch += 1;
        let train_loss = self.total / self.batches_per_epoch as f64;
        let held_out = if self.held.is_empty() {
            train_loss
        } else {
            let mut sum = 0.0;
            for chunk in self.held.chunks(512) {
                let loss = candle_nn::loss::cross_entropy(
                    &self.logits(d, chunk)?,
                    &labels(d.classes, chunk.iter().copied())?,
                )?;
                sum += f64::from(loss.to_scalar::<f32>()?) * chunk.len() as f64;
            }
            sum / self.held.len() as f64
        };
        let progress = self.stop.observe(held_out, self.epoch, || {
            conv_snapshot(&self.conv, &self.head)
        })?;
        Ok(Some(Epoch {
            epoch: self.epoch,
            train_loss,
            held_out,
            done: progress == Progress::Stop || self.epoch >= self.p.epochs,
        }))
    }

    /// The best held-out epoch's weights.
    pub fn finish(self) -> Result<ConvWeights, TrainError> {
        let tensors = match self.stop.snapshot {
            Some(ref s) => s.clone(),
            None => self.snapshot()?,
        };
        Ok(ConvWeights {
            beams: self.beams,
            net: self.net,
            tensors,
        })
    }
}

/// The ConvNet's tensors under `conv.` and `head.`.
fn conv_snapshot(conv: &ConvNet, head: &MlpNet) -> candle_core::Result<HashMap<String, Vec<f32>>> {
    let mut all = HashMap::new();
    super::with_prefix(&mut all, "conv", conv.tensors()?);
    super::with_prefix(&mut all, "head", head.tensors()?);
    Ok(all)
}

/// Per-scan inputs of an LSTM (features or raw scans), in the rows of [`Drives`].
#[derive(Clone, Copy, Debug)]
pub struct Inputs<'a> {
    /// `dim` values per row.
    pub values: &'a [f32],
    /// Values per row.
    pub dim: usize,
}

impl Inputs<'_> {
    fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.dim..(i + 1) * self.dim]
    }
}

/// An LSTM in training; see the module docs.
pub struct SeqTraining {
    lstm: LstmNet,
    opt: candle_nn::AdamW,
    vars: Vec<Var>,
    /// Streams grouped by length (equal lengths batch together).
    streams: BTreeMap<usize, Vec<usize>>,
    /// Each run's fitted part and its held-out tail (start, split, end).
    runs: Vec<(usize, usize, usize)>,
    /// The running epoch's batches still to do, (stream length, stream starts); `None`: no
    /// epoch runs.
    pending: Option<VecDeque<(usize, Vec<usize>)>>,
    /// Its summed training loss and optimiser steps so far.
    total: (f64, usize),
    stop: EarlyStopping<HashMap<String, Vec<f32>>>,
    epoch: usize,
    p: TrainParams,
    spec: LstmSpec,
}

impl SeqTraining {
    /// A fresh LSTM over `inputs`, for the runs of `d`.
    pub fn new(
        d: &Drives,
        inputs: Inputs,
        net: &NetParams,
        p: &TrainParams,
        rng: &mut super::super::Rng,
    ) -> Result<Self, TrainError> {
        let spec = net.lstm(inputs.dim);
        let lstm = LstmNet::new(&spec, rng)?;
        let (fit, held) = d.split(p.validation);
        let mut streams: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for r in &fit {
            let mut s = r.start;
            while s + 1 < r.end {
                let len = (r.end - s).min(p.stream);
                if len >= 2 {
                    streams.entry(len).or_default().push(s);
                }
                s += len;
            }
        }
        if streams.is_empty() {
            return Err(TrainError::Empty);
        }
        let runs = fit
            .iter()
            .map(|f| {
                let end = held
                    .iter()
                    .find(|h| h.start == f.end)
                    .map_or(f.end, |h| h.end);
                (f.start, f.end, end)
            })
            .collect();
        let vars = lstm.vars();
        let opt = adam(vars.clone(), p.learning_rate, 0.0)?;
        Ok(Self {
            lstm,
            opt,
            vars,
            streams,
            runs,
            pending: None,
            total: (0.0, 0),
            stop: EarlyStopping::new(Some(p.patience)),
            epoch: 0,
            p: p.clone(),
            spec,
        })
    }

    /// One whole epoch over every stream, then the held-out loss.
    pub fn epoch(
        &mut self,
        d: &Drives,
        inputs: Inputs,
        rng: &mut super::super::Rng,
    ) -> Result<Epoch, TrainError> {
        loop {
            if let Some(e) = self.advance(d, inputs, rng, usize::MAX)? {
                return Ok(e);
            }
        }
    }

    /// At most `batches` batches of streams of the running epoch (a new one if none runs);
    /// the epoch's losses once it is complete. Chunks train exactly as whole epochs do: the
    /// epoch's shuffles are drawn at its start, in the same order.
    pub fn advance(
        &mut self,
        d: &Drives,
        inputs: Inputs,
        rng: &mut super::super::Rng,
        batches: usize,
    ) -> Result<Option<Epoch>, TrainError> {
        if self.pending.is_none() {
            let mut pending = VecDeque::new();
            for (len, starts) in &self.streams {
                let mut starts = starts.clone();
                shuffle(&mut starts, rng);
                for batch in starts.chunks(self.p.streams) {
                    pending.push_back((*len, batch.to_vec()));
                }
            }
            self.pending = Some(pending);
            self.total = (0.0, 0);
        }
        for _ in 0..batches.max(1) {
            let Some((len, batch)) = self.pending.as_mut().and_then(VecDeque::pop_front) else {
                break;
            };
            let b = batch.len();
            let mut state = None;
            let mut t = 0;
            while t < len {
                let w = self.p.window.min(len - t);
                let mut x = Vec::with_capacity(b * w * inputs.dim);
                let mut rows = Vec::with_capacity(b * w);
                for &s in &batch {
                    for k in 0..w {
                        x.extend_from_slice(inputs.row(s + t + k));
                        rows.push(s + t + k);
                    }
                }
                let x = Tensor::from_vec(x, (b, w, inputs.dim), &Device::Cpu)?;
                let (out, next) = self.lstm.forward_from(&x, state.as_ref())?;
                let loss = candle_nn::loss::cross_entropy(
                    &out.reshape((b * w, CLASSES))?,
                    &labels(d.classes, rows.into_iter())?,
                )?;
                self.total.0 += f64::from(loss.to_scalar::<f32>()?);
                self.total.1 += 1;
                step(&mut self.opt, &self.vars, &loss, self.p.clip)?;
                state = Some(next.detach());
                t += w;
            }
        }
        if self.pending.as_ref().is_some_and(|p| !p.is_empty()) {
            return Ok(None);
        }
        self.pending = None;
        let (total, count) = self.total;
        self.epoch += 1;
        let train_loss = total / count.max(1) as f64;
        let tensors = self.lstm.tensors()?;
        let held_out = self.held_out(d, inputs, &tensors)?.unwrap_or(train_loss);
        let progress = self
            .stop
            .observe(held_out, self.epoch, || Ok::<_, TrainError>(tensors))?;
        Ok(Some(Epoch {
            epoch: self.epoch,
            train_loss,
            held_out,
            done: progress == Progress::Stop || self.epoch >= self.p.seq_epochs,
        }))
    }

    /// The engine streamed over each training run from its start; cross-entropy of the
    /// held-out tails (`None` where there are none).
    fn held_out(
        &self,
        d: &Drives,
        inputs: Inputs,
        tensors: &HashMap<String, Vec<f32>>,
    ) -> Result<Option<f64>, TrainError> {
        let mut engine = SeqClassifier::new(&self.spec, tensors)?;
        let mut logits = [0.0; CLASSES];
        let (mut sum, mut n) = (0.0, 0usize);
        for &(start, split, end) in &self.runs {
            engine.reset();
            for i in start..end {
                engine
                    .step(inputs.row(i), &mut logits)
                    .map_err(|_| TrainError::Empty)?;
                if i >= split {
                    sum += cross_entropy(&logits, d.classes[i]);
                    n += 1;
                }
            }
        }
        Ok((n > 0).then(|| sum / n as f64))
    }

    /// The best held-out epoch's LSTM tensors (`lstm.*`, `head.*`).
    pub fn finish(self) -> Result<HashMap<String, Vec<f32>>, TrainError> {
        match self.stop.snapshot {
            Some(s) => Ok(s),
            None => Ok(self.lstm.tensors()?),
        }
    }

    /// The LSTM's sizes.
    pub fn spec(&self) -> &LstmSpec {
        &self.spec
    }
}

/// `−log softmax(logits)[class]`.
fn cross_entropy(logits: &[f32; CLASSES], class: usize) -> f64 {
    let m = logits.iter().fold(f32::NEG_INFINITY, |a, b| a.max(*b)) as f64;
    let z: f64 = logits.iter().map(|l| (*l as f64 - m).exp()).sum();
    m + z.ln() - logits[class] as f64
}

/// The ConvNet's class for every row of `rows`.
pub fn predict_conv(
    c: &mut ConvClassifier,
    d: &Drives,
    rows: &[Range<usize>],
) -> Result<Vec<usize>, TrainError> {
    let mut logits = [0.0; CLASSES];
    let mut out = Vec::new();
    for i in rows.iter().flat_map(|r| r.clone()) {
        c.logits_normalised(d.scan(i), &mut logits)?;
        out.push(argmax(&logits));
    }
    Ok(out)
}

/// The ConvNet's feature layer for every row of `d` (`features` values per row).
pub fn features(c: &mut ConvClassifier, d: &Drives) -> Result<Vec<f32>, TrainError> {
    let n = d.classes.len();
    let mut out = Vec::new();
    for i in 0..n {
        out.extend_from_slice(c.features_normalised(d.scan(i))?);
    }
    Ok(out)
}

/// The LSTM's class for every row of `rows`, streamed from a zero state at each range's
/// start, one step per scan (as the policy runs).
pub fn predict_seq(
    s: &mut SeqClassifier,
    inputs: Inputs,
    rows: &[Range<usize>],
) -> Result<Vec<usize>, TrainError> {
    let mut logits = [0.0; CLASSES];
    let mut out = Vec::new();
    for r in rows {
        s.reset();
        for i in r.clone() {
            s.step(inputs.row(i), &mut logits)
                .map_err(|_| TrainError::Empty)?;
            out.push(argmax(&logits));
        }
    }
    Ok(out)
}

/// The classes of `rows`, in order.
pub fn truth(d: &Drives, rows: &[Range<usize>]) -> Vec<usize> {
    rows.iter()
        .flat_map(|r| r.clone())
        .map(|i| d.classes[i])
        .collect()
}
