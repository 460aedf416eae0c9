//! Training the forward models with candle: the ANODE from a handful of scattered points, the
//! baselines from the whole demonstration recording.
//!
//! **ANODE** (paper §2.2): `points` samples (25) are drawn at random from the recording;
//! `validation_points` of them (3) are held out to stop early, the rest are fitted. The loss of
//! a sample is the squared distance between the solver's end point and the recorded tip, in
//! normalised units (eqs. 2–6); autograd differentiates through every solver step (the paper
//! used the adjoint method to save memory — with 20 points and a few steps, direct
//! backpropagation is cheaper and exact). Adam, learning rate 10⁻³.
//!
//! **MLP** and **NARX** (§4): every recorded sample, mean squared error, Adam over shuffled
//! mini-batches, a random tenth held out for early stopping.
//!
//! Early stopping: every `validate_every` iterations the held-out loss is measured; the best
//! weights are kept, and training stops after `patience` measurements without improvement.

use candle_core::{DType, Device, Tensor};
use runtime_core::ParamError;
use serde::Deserialize;

use super::model::{ModelKind, ModelSpec, Weights, fit_normalisation};
use super::solver;
use crate::nn::Trainable;
use crate::nn::train::{self, Batches, EarlyStopping, Progress};
use crate::nn::{Affine, MlpNet};

/// The random states for training several models from one stream: every flow (ANODE, NODE)
/// starts from the state the first of them started from, so all are fitted to the same points;
/// the other models draw on from the stream, as they would without the later flows.
#[derive(Debug, Default)]
pub struct Draws {
    first_flow: Option<super::Rng>,
}

impl Draws {
    /// A private copy of the state `kind` starts from, or `None` where it draws from `stream`.
    pub fn private(&mut self, kind: ModelKind, stream: &super::Rng) -> Option<super::Rng> {
        if !kind.is_flow() {
            return None;
        }
        match &self.first_flow {
            Some(first) => Some(first.clone()),
            None => {
                self.first_flow = Some(stream.clone());
                None
            }
        }
    }
}

/// One recorded demonstration sample: rod displacements (encoders) and the camera's tip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Rod displacements, m.
    pub u: [f64; 3],
    /// Measured tip, m.
    pub x: [f64; 3],
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Most optimiser steps (the paper: 9000 for the ANODE).
    #[serde(default = "d::iterations")]
    pub iterations: usize,
    /// Adam's step size.
    #[serde(default = "d::lr")]
    pub learning_rate: f64,
    /// Samples per step (ANODE: at most the fitted points).
    #[serde(default = "d::batch")]
    pub batch_size: usize,
    /// Steps between two held-out measurements.
    #[serde(default = "d::every")]
    pub validate_every: usize,
    /// Measurements without improvement before stopping.
    #[serde(default = "d::patience")]
    pub patience: usize,
    /// Decoupled weight decay (0: plain Adam, as in the paper).
    #[serde(default)]
    pub weight_decay: f64,
    /// ANODE: samples drawn from the recording (the paper: 25).
    #[serde(default = "d::points")]
    pub points: usize,
    /// ANODE: of those, held out for early stopping.
    #[serde(default = "d::validation_points")]
    pub validation_points: usize,
}

mod d {
    pub fn iterations() -> usize {
        9000
    }
    pub fn lr() -> f64 {
        1e-3
    }
    pub fn batch() -> usize {
        64
    }
    pub fn every() -> usize {
        50
    }
    pub fn patience() -> usize {
        20
    }
    pub fn points() -> usize {
        25
    }
    pub fn validation_points() -> usize {
        3
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            iterations: d::iterations(),
            learning_rate: d::lr(),
            batch_size: d::batch(),
            validate_every: d::every(),
            patience: d::patience(),
            weight_decay: 0.0,
            points: d::points(),
            validation_points: d::validation_points(),
        }
    }
}

impl TrainConfig {
    /// Checks the settings; `at` is where they sit in the parameters (`anode`), for the error.
    pub fn check(&self, at: &str) -> Result<(), ParamError> {
        for (name, n) in [
            ("iterations", self.iterations),
            ("batch_size", self.batch_size),
            ("validate_every", self.validate_every),
            ("patience", self.patience),
            ("validation_points", self.validation_points),
        ] {
            if n == 0 {
                return Err(ParamError::new(format!("{at}.{name}"), "must be ≥ 1"));
            }
        }
        ParamError::positive(&format!("{at}.learning_rate"), self.learning_rate)?;
        ParamError::non_negative(&format!("{at}.weight_decay"), self.weight_decay)?;
        if self.points <= self.validation_points {
            return Err(ParamError::new(
                format!("{at}.points"),
                format!("must exceed validation_points ({})", self.validation_points),
            ));
        }
        Ok(())
    }
}

/// What a training run achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainReport {
    /// Samples fitted and held out.
    pub samples: (usize, usize),
    /// Best held-out loss (normalised units) and the step it was reached at.
    pub best: (f64, usize),
    /// Steps taken before stopping.
    pub iterations: usize,
    /// Held-out RMS tip error at the best step, m.
    pub validation_rmse_m: f64,
    /// The flows' (ANODE, NODE) points: indices into the samples, held out first; empty for
    /// the models fitted to every sample.
    pub points: Vec<usize>,
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// candle refused an operation.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// Not enough data.
    #[error("{0}")]
    Data(String),
    /// The loss became NaN.
    #[error("the loss diverged at step {0}")]
    Diverged(usize),
}

/// `v` in network units.
fn rows(v: &[[f64; 3]], affine: &Affine) -> Vec<f32> {
    v.iter()
        .flat_map(|s| (0..3).map(move |i| affine.to_network(i, s[i] as f32)))
        .collect()
}

/// The model's normalised prediction for normalised inputs `input` (`[batch, in]`).
fn forward(spec: &ModelSpec, net: &MlpNet, input: &Tensor) -> candle_core::Result<Tensor> {
    match spec.kind {
        ModelKind::Anode | ModelKind::Node => {
            let batch = input.dim(0)?;
            let z0 = Tensor::zeros((batch, spec.state_dim()), DType::F32, &Device::Cpu)?;
            let z1 = solver::solve(
                spec.method,
                |_, z: &Tensor| net.forward(&Tensor::cat(&[z, input], 1)?),
                z0,
                0.0,
                1.0,
                spec.steps,
            )?;
            z1.narrow(1, 0, 3)
        }
        ModelKind::Mlp | ModelKind::Narx => net.forward(input),
    }
}

/// Trains `spec` on `samples` (a recording in time order); progress through `log(step, loss,
/// held-out loss)`.
pub fn train(
    spec: &ModelSpec,
    samples: &[Sample],
    config: &TrainConfig,
    rng: &mut impl rand::Rng,
    version: u64,
    mut log: impl FnMut(usize, f64, f64),
) -> Result<(Weights, TrainReport), TrainError> {
    // Inputs and targets of every usable example, in physical units.
    let (inputs, targets): (Vec<Vec<[f64; 3]>>, Vec<[f64; 3]>) = match spec.kind {
        ModelKind::Anode | ModelKind::Node | ModelKind::Mlp => {
            samples.iter().map(|s| (vec![s.u], s.x)).unzip()
        }
        ModelKind::Narx => samples
            .windows(2)
            .map(|w| (vec![w[0].x, w[0].u], w[1].x))
            .unzip(),
    };
    if inputs.len() < 10 {
        return Err(TrainError::Data(format!("only {} samples", inputs.len())));
    }
    let mut order: Vec<usize> = (0..inputs.len()).collect();
    train::shuffle(&mut order, rng);
    let (fit, held): (Vec<usize>, Vec<usize>) = if spec.kind.is_flow() {
        if order.len() < config.points {
            return Err(TrainError::Data(format!(
                "{} samples, fewer than the {} points asked for",
                order.len(),
                config.points
            )));
        }
        let chosen = &order[..config.points];
        (
            chosen[config.validation_points..].to_vec(),
            chosen[..config.validation_points].to_vec(),
        )
    } else {
        let held = (order.len() / 10).max(1);
        (order[held..].to_vec(), order[..held].to_vec())
    };
    // Normalisation from what the model may see.
    let seen: Vec<usize> = fit.iter().chain(&held).copied().collect();
    let us: Vec<[f64; 3]> = seen
        .iter()
        .map(|&i| *inputs[i].last().unwrap_or(&[0.0; 3]))
        .collect();
    let xs: Vec<[f64; 3]> = seen.iter().map(|&i| targets[i]).collect();
    let norm = fit_normalisation(&us, &xs);
    let encode = |idx: &[usize]| -> candle_core::Result<(Tensor, Tensor)> {
        let mut input = Vec::new();
        for &i in idx {
            let parts = &inputs[i];
            if parts.len() == 2 {
                input.extend(rows(&parts[..1], &norm.output));
            }
            input.extend(rows(&parts[parts.len() - 1..], &norm.input));
        }
        let width = input.len() / idx.len();
        let target: Vec<[f64; 3]> = idx.iter().map(|&i| targets[i]).collect();
        Ok((
            Tensor::from_vec(input, (idx.len(), width), &Device::Cpu)?,
            Tensor::from_vec(rows(&target, &norm.output), (idx.len(), 3), &Device::Cpu)?,
        ))
    };
    let last_scale = if spec.kind.is_flow() { 0.1 } else { 1.0 };
    let net = MlpNet::new(&spec.shape(), rng, last_scale)?;
    let vars = net.vars();
    let mut opt = train::adam(vars.clone(), config.learning_rate, config.weight_decay)?;
    let (held_in, held_target) = encode(&held)?;
    let mut batches = Batches::new(fit.clone(), config.batch_size);
    let mut best = EarlyStopping::new(Some(config.patience)).starting_from(net.tensors()?);
    let mut step = 0;
    let mut running = 0.0;
    while step < config.iterations {
        let (input, target) = encode(batches.next(rng))?;
        let loss = (forward(spec, &net, &input)? - target)?.sqr()?.mean_all()?;
        let value = f64::from(loss.to_scalar::<f32>()?);
        if !value.is_finite() {
            return Err(TrainError::Diverged(step));
        }
        train::step(&mut opt, &vars, &loss, 0.0)?;
        running += value;
        step += 1;
        if step % config.validate_every == 0 || step == config.iterations {
            let held_loss = f64::from(
                (forward(spec, &net, &held_in)? - &held_target)?
                    .sqr()?
                    .mean_all()?
                    .to_scalar::<f32>()?,
            );
            log(step, running / config.validate_every as f64, held_loss);
            running = 0.0;
            if best.observe(held_loss, step, || net.tensors())? == Progress::Stop {
                break;
            }
        }
    }
    let best_tensors = best.snapshot.take().unwrap_or_default();
    net.set_tensors(&best_tensors)?;
    // Held-out RMS error in metres.
    let pred = forward(spec, &net, &held_in)?.to_vec2::<f32>()?;
    let mut sq = 0.0;
    for (r, &i) in held.iter().enumerate() {
        for k in 0..3 {
            let x = f64::from(norm.output.from_network(k, pred[r][k]));
            sq += (x - targets[i][k]).powi(2);
        }
    }
    let mut weights = Weights {
        spec: spec.clone(),
        tensors: best_tensors,
        version,
    };
    weights.set_normalisation(&norm);
    Ok((
        weights,
        TrainReport {
            samples: (fit.len(), held.len()),
            best: best.best,
            iterations: step,
            validation_rmse_m: (sq / held.len() as f64).sqrt(),
            points: if spec.kind.is_flow() {
                held.iter().chain(&fit).copied().collect()
            } else {
                Vec::new()
            },
        },
    ))
}
