//! Fitting a forward model to babbling recordings, and scoring it as Table I does.
//!
//! The paper (§III-B) trained in Keras with early stopping (patience 100) and a step decay of
//! the learning rate by 70 % after 50 stalled epochs; it gives no optimiser, batch or epoch
//! budget. Ours, stated in `docs/soft_arm.md`: Adam at Keras's default 10⁻³, mini-batches of
//! 64, at most `max_epochs` epochs, both patiences counted in epochs on the validation block's
//! mean squared error (scaled units), "decay by 70 %" read as `lr ← 0.3·lr`. The best
//! validation iterate is kept.
//!
//! Scoring: every window of the test blocks goes through the inference engine
//! ([`ForwardModel`], the one the environment and the simulated arm use), and the error is the
//! Euclidean distance between the predicted and the measured next end-effector point in mm;
//! Table I prints its interquartile range. Beside it: the same for the mid-section (the paper
//! gives a 99 % confidence interval of its mean, 0.79–0.84 mm) and the persistence baseline
//! `x̂_{t+1} = x_t`, the error of a model that learned nothing.

use runtime_core::ParamError;
use serde::Deserialize;

use super::super::dataset::{Part, Recording, Split, TAU_DIM, X_DIM};
use super::super::stats::Spread;
use super::{
    FULL_PAYLOAD_G, ForwardModel, ModelKind, ModelSpec, Scaling, SpecError, Weights, input_len,
    write_input,
};
use crate::nn::backprop::{Adam, LstmTrainer, MlpTrainer, Params};
use crate::nn::train::{self, EarlyStopping, Plateau};
use crate::nn::{LstmNet, MlpNet, Trainable, WeightsError};

/// Fitting settings.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Adam's initial step size (ours: Keras's default).
    #[serde(default = "d::lr")]
    pub learning_rate: f64,
    /// Windows per step (ours).
    #[serde(default = "d::batch")]
    pub batch_size: usize,
    /// Most epochs (ours).
    #[serde(default = "d::max_epochs")]
    pub max_epochs: usize,
    /// Epochs without a better validation loss before stopping (the paper: 100).
    #[serde(default = "d::patience")]
    pub patience: usize,
    /// Stalled epochs before the learning rate is cut (the paper: 50).
    #[serde(default = "d::lr_patience")]
    pub lr_patience: usize,
    /// The cut's factor (the paper: "decay of 70 %", read as × 0.3).
    #[serde(default = "d::lr_factor")]
    pub lr_factor: f64,
    /// Training fraction of each recording (the paper: 0.75).
    #[serde(default = "d::train")]
    pub train_fraction: f64,
    /// Validation fraction (the paper: 0.10; the test block is the rest, 0.15).
    #[serde(default = "d::validation")]
    pub validation_fraction: f64,
}

mod d {
    pub fn lr() -> f64 {
        1e-3
    }
    pub fn batch() -> usize {
        64
    }
    pub fn max_epochs() -> usize {
        300
    }
    pub fn patience() -> usize {
        100
    }
    pub fn lr_patience() -> usize {
        50
    }
    pub fn lr_factor() -> f64 {
        0.3
    }
    pub fn train() -> f64 {
        0.75
    }
    pub fn validation() -> f64 {
        0.10
    }
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            learning_rate: d::lr(),
            batch_size: d::batch(),
            max_epochs: d::max_epochs(),
            patience: d::patience(),
            lr_patience: d::lr_patience(),
            lr_factor: d::lr_factor(),
            train_fraction: d::train(),
            validation_fraction: d::validation(),
        }
    }
}

impl FitConfig {
    /// The split it asks for.
    pub fn split(&self) -> Split {
        Split {
            train: self.train_fraction,
            validation: self.validation_fraction,
        }
    }

    /// Checks every field; errors name it under `at`.
    pub fn check(&self, at: &str) -> Result<(), ParamError> {
        let f = |name: &str| format!("{at}.{name}");
        ParamError::positive(&f("learning_rate"), self.learning_rate)?;
        for (name, v) in [
            ("batch_size", self.batch_size),
            ("max_epochs", self.max_epochs),
            ("patience", self.patience),
            ("lr_patience", self.lr_patience),
        ] {
            if v == 0 {
                return Err(ParamError::new(f(name), "expected at least 1"));
            }
        }
        if !(self.lr_factor > 0.0 && self.lr_factor < 1.0) {
            return Err(ParamError::new(f("lr_factor"), "expected in (0, 1)"));
        }
        let (a, b) = (self.train_fraction, self.validation_fraction);
        if !(a > 0.0 && b > 0.0 && a + b < 1.0) {
            return Err(ParamError::new(
                f("train_fraction"),
                "train and validation fractions must be positive and leave a test block",
            ));
        }
        Ok(())
    }
}

/// Why a model could not be fitted.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// The model's sizes.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// Too few windows in a block to fit or score.
    #[error("{part:?} block: {got} windows, expected at least {needed}")]
    TooFewWindows {
        /// Which block.
        part: Part,
        /// Windows found.
        got: usize,
        /// Windows needed.
        needed: usize,
    },
    /// candle failed.
    #[error("training: {0}")]
    Candle(#[from] candle_core::Error),
    /// The fitted weights did not make a model.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// The loss went non-finite.
    #[error("the training loss diverged at epoch {0}")]
    Diverged(usize),
}

/// One epoch, for progress reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochLog {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches (scaled units).
    pub train_mse: f64,
    /// Validation loss after it.
    pub validation_mse: f64,
    /// The learning rate it ran at.
    pub learning_rate: f64,
}

/// What a fit achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    /// The model.
    pub spec: ModelSpec,
    /// Windows in the training, validation and test blocks.
    pub windows: [usize; 3],
    /// Epochs run.
    pub epochs: usize,
    /// Epoch of the kept weights and its validation loss.
    pub best: (usize, f64),
    /// Test error of the end-effector, mm: Table I's IQR.
    pub ee_mm: Spread,
    /// Test error of the mid-section, mm.
    pub mid_mm: Spread,
    /// Mean mid-section error, mm, and the half-width of its 99 % confidence interval.
    pub mid_mean_mm: (f64, f64),
    /// The persistence baseline's end-effector error, mm.
    pub persistence_mm: Spread,
    /// Wall time of the fit, s.
    pub seconds: f64,
    /// Optimiser steps taken.
    pub steps: usize,
}

/// Every window of one block, in scaled units, with the raw values the scoring needs.
struct Block {
    inputs: Vec<f32>,
    targets: Vec<f32>,
    raw: Vec<RawWindow>,
}

/// A window in raw units, for scoring through the engine.
struct RawWindow {
    payload_g: f64,
    taus: Vec<[f64; TAU_DIM]>,
    xs: Vec<[f64; X_DIM]>,
    target: [f64; X_DIM],
}

impl Block {
    fn new(spec: &ModelSpec, recs: &[Recording], part: Part, split: Split, sc: &Scaling) -> Self {
        let (s, len) = (spec.steps(), input_len(spec));
        let mut b = Block {
            inputs: Vec::new(),
            targets: Vec::new(),
            raw: Vec::new(),
        };
        let (mut tau, mut x, mut input) = (
            vec![0f32; s * TAU_DIM],
            vec![0f32; s * X_DIM],
            vec![0f32; len],
        );
        for rec in recs {
            let w = (rec.payload_g / FULL_PAYLOAD_G) as f32;
            for t in rec.windows(part, split, spec.history) {
                let steps = &rec.samples[t - spec.history..=t];
                for (k, smp) in steps.iter().enumerate() {
                    let xr = smp.x();
                    for i in 0..TAU_DIM {
                        tau[k * TAU_DIM + i] = sc.tau.to_network(i, smp.tau_kpa[i] as f32);
                    }
                    for i in 0..X_DIM {
                        x[k * X_DIM + i] = sc.x.to_network(i, xr[i] as f32);
                    }
                }
                write_input(spec, w, &tau, &x, &mut input);
                b.inputs.extend_from_slice(&input);
                let target = rec.samples[t + 1].x();
                b.targets
                    .extend((0..X_DIM).map(|i| sc.x.to_network(i, target[i] as f32)));
                b.raw.push(RawWindow {
                    payload_g: rec.payload_g,
                    taus: steps.iter().map(|v| v.tau_kpa).collect(),
                    xs: steps.iter().map(|v| v.x()).collect(),
                    target,
                });
            }
        }
        b
    }

    fn len(&self) -> usize {
        self.raw.len()
    }

    fn empty() -> Self {
        Block {
            inputs: Vec::new(),
            targets: Vec::new(),
            raw: Vec::new(),
        }
    }
}

/// The network being fitted, by the hand-written passes of [`crate::nn::backprop`].
enum Net {
    Ann(MlpTrainer),
    Lstm(LstmTrainer),
}

impl Net {
    /// A fresh network for `spec`, initialised as the candle networks draw it.
    fn new(spec: &ModelSpec, rng: &mut impl rand::Rng, capacity: usize) -> Result<Self, FitError> {
        Ok(match spec.kind {
            ModelKind::Lstm => {
                let tensors = LstmNet::new(&spec.lstm(), rng)?.tensors()?;
                Net::Lstm(LstmTrainer::new(
                    &spec.lstm(),
                    &tensors,
                    capacity,
                    spec.steps(),
                )?)
            }
            _ => {
                let tensors = MlpNet::new(&spec.mlp(), rng, 1.0)?.tensors()?;
                Net::Ann(MlpTrainer::new(&spec.mlp(), &tensors, capacity)?)
            }
        })
    }

    fn loss_and_grad(&mut self, x: &[f32], y: &[f32], n: usize, steps: usize) -> f32 {
        match self {
            Net::Ann(m) => m.loss_and_grad(x, y, n),
            Net::Lstm(l) => l.loss_and_grad(x, y, n, steps),
        }
    }

    fn forward(&mut self, x: &[f32], n: usize, steps: usize) -> &[f32] {
        match self {
            Net::Ann(m) => m.forward(x, n),
            Net::Lstm(l) => l.forward(x, n, steps),
        }
    }

    fn step(&mut self, opt: &mut Adam) {
        let (p, g) = match self {
            Net::Ann(m) => m.params_and_grads(),
            Net::Lstm(l) => l.params_and_grads(),
        };
        opt.step(p, g);
    }

    fn params(&self) -> &Params {
        match self {
            Net::Ann(m) => m.params(),
            Net::Lstm(l) => l.params(),
        }
    }
}

/// Rows of the validation block per forward pass.
const VALIDATION_CHUNK: usize = 256;

/// A fit in progress, one epoch at a time: the trainer actor runs an epoch per tick, so a long
/// fit reports progress and stops on Ctrl-C between epochs. [`fit`] runs one to the end.
pub struct Fitter {
    spec: ModelSpec,
    config: FitConfig,
    scaling: Scaling,
    test: Block,
    net: Net,
    opt: Adam,
    train: Block,
    validation: Block,
    batch: (Vec<f32>, Vec<f32>),
    windows: [usize; 3],
    order: Vec<usize>,
    stop: EarlyStopping<std::collections::HashMap<String, Vec<f32>>>,
    plateau: Plateau,
    epochs: usize,
    steps: usize,
    done: bool,
    version: u64,
    started: std::time::Instant,
}

impl Fitter {
    /// Prepares a fit of `spec` to the recordings' training blocks (scaling, windows, a fresh
    /// network); the weights will carry `version`.
    pub fn new(
        spec: &ModelSpec,
        recordings: &[Recording],
        config: &FitConfig,
        rng: &mut impl rand::Rng,
        version: u64,
    ) -> Result<Self, FitError> {
        spec.check()?;
        let started = std::time::Instant::now();
        let split = config.split();
        let train_x: Vec<[f64; X_DIM]> = recordings
            .iter()
            .flat_map(|r| r.samples[r.part(Part::Train, split)].iter())
            .filter(|s| s.is_finite())
            .map(|s| s.x())
            .collect();
        let scaling = Scaling::fit(&train_x);
        let mut blocks: Vec<Block> = [Part::Train, Part::Validation, Part::Test]
            .into_iter()
            .map(|p| Block::new(spec, recordings, p, split, &scaling))
            .collect();
        let needed = [config.batch_size.min(64), 1, 1];
        for (b, (part, need)) in blocks.iter().zip(
            [Part::Train, Part::Validation, Part::Test]
                .into_iter()
                .zip(needed),
        ) {
            if b.len() < need {
                return Err(FitError::TooFewWindows {
                    part,
                    got: b.len(),
                    needed: need,
                });
            }
        }
        let capacity = config.batch_size.max(VALIDATION_CHUNK);
        let net = Net::new(spec, rng, capacity)?;
        let opt = Adam::new(net.params().len(), config.learning_rate);
        let windows = [blocks[0].len(), blocks[1].len(), blocks[2].len()];
        let test = blocks.pop().unwrap_or_else(Block::empty);
        let validation = blocks.pop().unwrap_or_else(Block::empty);
        let train = blocks.pop().unwrap_or_else(Block::empty);
        let stop =
            EarlyStopping::new(Some(config.patience)).starting_from(net.params().to_tensors());
        let len = input_len(spec);
        let batch = (vec![0.0; capacity * len], vec![0.0; capacity * X_DIM]);
        Ok(Self {
            spec: spec.clone(),
            config: config.clone(),
            scaling,
            test,
            order: (0..windows[0]).collect(),
            net,
            opt,
            train,
            validation,
            batch,
            windows,
            stop,
            plateau: Plateau::new(config.lr_factor, config.lr_patience, 1e-6),
            epochs: 0,
            steps: 0,
            done: false,
            version,
            started,
        })
    }

    /// What is being fitted.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Whether early stopping or the epoch budget ended it.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Epochs run so far.
    pub fn epochs(&self) -> usize {
        self.epochs
    }

    /// Optimiser steps taken so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// One epoch over the shuffled training windows, then the validation loss, the
    /// learning-rate schedule and early stopping. `None` once the fit is done.
    pub fn epoch(&mut self, rng: &mut impl rand::Rng) -> Result<Option<EpochLog>, FitError> {
        if self.done {
            return Ok(None);
        }
        self.epochs += 1;
        let epoch = self.epochs;
        train::shuffle(&mut self.order, rng);
        let (mut sum, mut batches) = (0.0, 0usize);
        let (len, steps) = (input_len(&self.spec), self.spec.steps());
        let (xb, yb) = &mut self.batch;
        for chunk in self.order.chunks(self.config.batch_size) {
            for (r, &i) in chunk.iter().enumerate() {
                xb[r * len..(r + 1) * len]
                    .copy_from_slice(&self.train.inputs[i * len..(i + 1) * len]);
                yb[r * X_DIM..(r + 1) * X_DIM]
                    .copy_from_slice(&self.train.targets[i * X_DIM..(i + 1) * X_DIM]);
            }
            let n = chunk.len();
            let loss = self
                .net
                .loss_and_grad(&xb[..n * len], &yb[..n * X_DIM], n, steps);
            sum += f64::from(loss);
            self.net.step(&mut self.opt);
            batches += 1;
            self.steps += 1;
        }
        let train_mse = sum / batches.max(1) as f64;
        let validation_mse = self.validation_mse();
        if !train_mse.is_finite() || !validation_mse.is_finite() {
            self.done = true;
            return Err(FitError::Diverged(epoch));
        }
        let log = EpochLog {
            epoch,
            train_mse,
            validation_mse,
            learning_rate: self.opt.learning_rate(),
        };
        if let Some(lr) = self
            .plateau
            .observe(validation_mse, self.opt.learning_rate())
        {
            self.opt.set_learning_rate(lr);
        }
        let net = &self.net;
        let p = self.stop.observe(validation_mse, epoch, || {
            Ok::<_, FitError>(net.params().to_tensors())
        })?;
        if p == train::Progress::Stop || epoch >= self.config.max_epochs {
            self.done = true;
        }
        Ok(Some(log))
    }

    /// The mean squared error over the validation block (scaled units).
    fn validation_mse(&mut self) -> f64 {
        let (len, steps) = (input_len(&self.spec), self.spec.steps());
        let v = &self.validation;
        let mut sum = 0.0f64;
        for start in (0..v.len()).step_by(VALIDATION_CHUNK) {
            let n = VALIDATION_CHUNK.min(v.len() - start);
            let y = self
                .net
                .forward(&v.inputs[start * len..(start + n) * len], n, steps);
            let t = &v.targets[start * X_DIM..(start + n) * X_DIM];
            sum += y
                .iter()
                .zip(t)
                .map(|(a, b)| f64::from((a - b) * (a - b)))
                .sum::<f64>();
        }
        sum / (v.len() * X_DIM).max(1) as f64
    }

    /// The best validation iterate's weights, scored on the test blocks.
    pub fn finish(mut self) -> Result<(Weights, FitReport), FitError> {
        let tensors = self.stop.snapshot.take().unwrap_or_default();
        let mut weights = Weights {
            spec: self.spec.clone(),
            tensors,
            version: self.version,
        };
        weights.set_scaling(&self.scaling);
        let mut model = ForwardModel::new(&weights)?;
        let (ee, mid, persistence) = score(&mut model, &self.test)?;
        let mid_mean = mean_ci99(&mid);
        let report = FitReport {
            spec: self.spec.clone(),
            windows: self.windows,
            epochs: self.epochs,
            best: (self.stop.best.1, self.stop.best.0),
            ee_mm: Spread::of(ee),
            mid_mm: Spread::of(mid),
            mid_mean_mm: mid_mean,
            persistence_mm: Spread::of(persistence),
            seconds: self.started.elapsed().as_secs_f64(),
            steps: self.steps,
        };
        Ok((weights, report))
    }
}

/// Fits `spec` to the recordings' training blocks, keeps the best validation iterate and
/// scores it on the test blocks. `progress` sees every epoch.
pub fn fit(
    spec: &ModelSpec,
    recordings: &[Recording],
    config: &FitConfig,
    rng: &mut impl rand::Rng,
    version: u64,
    mut progress: impl FnMut(&EpochLog),
) -> Result<(Weights, FitReport), FitError> {
    let mut fitter = Fitter::new(spec, recordings, config, rng, version)?;
    while let Some(log) = fitter.epoch(rng)? {
        progress(&log);
    }
    fitter.finish()
}

type Errors = (Vec<f64>, Vec<f64>, Vec<f64>);

/// End-effector, mid-section and persistence errors (mm) over a block, through the engine.
fn score(model: &mut ForwardModel, block: &Block) -> Result<Errors, FitError> {
    let dist = |a: &[f64], b: &[f64]| {
        1e3 * a
            .iter()
            .zip(b)
            .map(|(p, q)| (p - q) * (p - q))
            .sum::<f64>()
            .sqrt()
    };
    let mut out = (Vec::new(), Vec::new(), Vec::new());
    for RawWindow {
        payload_g,
        taus,
        xs,
        target,
    } in &block.raw
    {
        let y = model
            .predict(*payload_g, taus, xs)
            .map_err(|_| WeightsError::Spec("forward model window of the wrong length"))?;
        out.0.push(dist(&y[..3], &target[..3]));
        out.1.push(dist(&y[3..], &target[3..]));
        let last = xs[xs.len() - 1];
        out.2.push(dist(&last[..3], &target[..3]));
    }
    Ok(out)
}

/// The mean and the half-width of its 99 % confidence interval (normal approximation).
fn mean_ci99(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, 2.576 * (var / n).sqrt())
}
