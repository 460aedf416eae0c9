//! Behavioural cloning: fit a [`CandleGru`] to the teacher's successful trajectories.
//!
//! Each step of a trajectory pairs the observed error `e(t)` with the teacher's action at that
//! step (η* for CDL, u* for MDL). The input of a sample is the regressor
//! `[e(t−l+1), …, e(t)]` (the first error repeated before the start), standardised per axis (the
//! axes have different spreads: without it the network leans on the widest one). The loss is the
//! mean squared error in normalised output units (targets centred and scaled per dimension), minimised by
//! Adam (AdamW with zero weight decay) over shuffled batches; a held-out fraction of the samples
//! picks the best epoch.

use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use rand::RngExt;

use super::gru::{CandleGru, ModelSpec, Normalisation, OutputKind, Weights};
use super::kinematics::MOTORS;

/// One step of a teacher trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Observed error `r − r*`, m.
    pub error: [f64; 3],
    /// Teacher's Cartesian velocity η*, m/s.
    pub eta: [f64; 3],
    /// Teacher's motor speeds u*, rad/s.
    pub motors: [f64; MOTORS],
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the data.
    #[serde(default = "d::epochs")]
    pub epochs: usize,
    /// Adam's step size.
    #[serde(default = "d::lr")]
    pub learning_rate: f64,
    /// Samples per batch.
    #[serde(default = "d::batch")]
    pub batch_size: usize,
    /// Fraction of samples held out to choose the best epoch.
    #[serde(default = "d::validation")]
    pub validation_fraction: f64,
    /// Decoupled weight decay (0: plain Adam, as in the paper).
    #[serde(default)]
    pub weight_decay: f64,
}

mod d {
    pub fn epochs() -> usize {
        60
    }
    pub fn lr() -> f64 {
        2e-3
    }
    pub fn batch() -> usize {
        16
    }
    pub fn validation() -> f64 {
        0.1
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: d::epochs(),
            learning_rate: d::lr(),
            batch_size: d::batch(),
            validation_fraction: d::validation(),
            weight_decay: 0.0,
        }
    }
}

/// Regressors and targets for `spec` from `trajectories`.
pub fn dataset(
    trajectories: &[Vec<Step>],
    spec: &ModelSpec,
) -> (Vec<Vec<[f64; 3]>>, Vec<Vec<f64>>) {
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for traj in trajectories {
        for t in 0..traj.len() {
            let regressor = (0..spec.regressor)
                .map(|back| {
                    let i = (t + back + 1).saturating_sub(spec.regressor);
                    traj[i.min(t)].error
                })
                .collect();
            xs.push(regressor);
            ys.push(match spec.output {
                OutputKind::Cartesian => traj[t].eta.to_vec(),
                OutputKind::Motor => traj[t].motors.to_vec(),
            });
        }
    }
    (xs, ys)
}

/// What a training run achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainReport {
    /// Samples used for fitting and for validation.
    pub samples: (usize, usize),
    /// Training loss of the first and of the last epoch (normalised units).
    pub loss: (f64, f64),
    /// Best validation loss and its epoch.
    pub best: (f64, usize),
}

fn tensor(xs: &[&Vec<[f64; 3]>], l: usize) -> candle_core::Result<Tensor> {
    let flat: Vec<f32> = xs
        .iter()
        .flat_map(|x| x.iter().flatten().map(|v| *v as f32))
        .collect();
    Tensor::from_vec(flat, (xs.len(), l, 3), &Device::Cpu)
}

fn targets(ys: &[&Vec<f64>], offset: &[f32], scale: &[f32]) -> candle_core::Result<Tensor> {
    let o = offset.len();
    let flat: Vec<f32> = ys
        .iter()
        .flat_map(|y| {
            y.iter()
                .enumerate()
                .map(|(k, v)| (*v as f32 - offset[k]) / scale[k])
        })
        .collect();
    Tensor::from_vec(flat, (ys.len(), o), &Device::Cpu)
}

/// Trains a fresh network for `spec`; `progress(epoch, train_loss, validation_loss)` after each
/// epoch.
pub fn train(
    spec: &ModelSpec,
    trajectories: &[Vec<Step>],
    cfg: &TrainConfig,
    rng: &mut impl rand::Rng,
    mut progress: impl FnMut(usize, f64, f64),
) -> candle_core::Result<(CandleGru, TrainReport)> {
    let (xs, ys) = dataset(trajectories, spec);
    if xs.len() < 2 {
        return Err(candle_core::Error::Msg(format!(
            "{} samples are too few to train on",
            xs.len()
        )));
    }
    let o = spec.output_dim();
    let n = ys.len() as f32;
    let offset: Vec<f32> = (0..o)
        .map(|k| ys.iter().map(|y| y[k] as f32).sum::<f32>() / n)
        .collect();
    let scale: Vec<f32> = (0..o)
        .map(|k| {
            let var = ys
                .iter()
                .map(|y| (y[k] as f32 - offset[k]).powi(2))
                .sum::<f32>()
                / n;
            var.sqrt().max(1e-3)
        })
        .collect();
    let count = (xs.len() * spec.regressor) as f32;
    let input_offset: [f32; 3] =
        std::array::from_fn(|k| xs.iter().flatten().map(|e| e[k] as f32).sum::<f32>() / count);
    let input_scale: [f32; 3] = std::array::from_fn(|k| {
        let var = xs
            .iter()
            .flatten()
            .map(|e| (e[k] as f32 - input_offset[k]).powi(2))
            .sum::<f32>()
            / count;
        1.0 / var.sqrt().max(1e-3)
    });
    let norm = Normalisation {
        input_offset,
        input_scale,
        output_scale: scale.clone(),
        output_offset: offset.clone(),
    };
    let mut order: Vec<usize> = (0..xs.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let n_val =
        ((xs.len() as f64 * cfg.validation_fraction).round() as usize).clamp(1, xs.len() - 1);
    let (val_idx, train_idx) = order.split_at(n_val);
    let val_x = tensor(
        &val_idx.iter().map(|&i| &xs[i]).collect::<Vec<_>>(),
        spec.regressor,
    )?;
    let val_y = targets(
        &val_idx.iter().map(|&i| &ys[i]).collect::<Vec<_>>(),
        &offset,
        &scale,
    )?;
    let net = CandleGru::new(spec, rng, &norm)?;
    let params = candle_nn::ParamsAdamW {
        lr: cfg.learning_rate,
        weight_decay: cfg.weight_decay,
        ..Default::default()
    };
    let mut opt = candle_nn::AdamW::new(net.vars(), params)?;
    let mut train_idx = train_idx.to_vec();
    let (mut first, mut last) = (f64::NAN, f64::NAN);
    let mut best = (f64::INFINITY, 0, None::<Weights>);
    for epoch in 1..=cfg.epochs.max(1) {
        for i in (1..train_idx.len()).rev() {
            train_idx.swap(i, rng.random_range(0..=i));
        }
        let (mut sum, mut batches) = (0.0, 0);
        for batch in train_idx.chunks(cfg.batch_size.max(1)) {
            let x = tensor(
                &batch.iter().map(|&i| &xs[i]).collect::<Vec<_>>(),
                spec.regressor,
            )?;
            let y = targets(
                &batch.iter().map(|&i| &ys[i]).collect::<Vec<_>>(),
                &offset,
                &scale,
            )?;
            let loss = (net.forward_normalised(&x)? - y)?.sqr()?.mean_all()?;
            opt.backward_step(&loss)?;
            sum += f64::from(loss.to_scalar::<f32>()?);
            batches += 1;
        }
        let train_loss = sum / batches.max(1) as f64;
        let val_loss = f64::from(
            (net.forward_normalised(&val_x)? - &val_y)?
                .sqr()?
                .mean_all()?
                .to_scalar::<f32>()?,
        );
        if epoch == 1 {
            first = train_loss;
        }
        last = train_loss;
        if val_loss < best.0 {
            best = (val_loss, epoch, Some(net.weights(0)?));
        }
        progress(epoch, train_loss, val_loss);
    }
    if let Some(w) = &best.2 {
        net.set_weights(w)?;
    }
    let report = TrainReport {
        samples: (train_idx.len(), n_val),
        loss: (first, last),
        best: (best.0, best.1),
    };
    Ok((net, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A teacher that moves the error toward zero at a fixed gain.
    fn teacher_trajectories() -> Vec<Vec<Step>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        (0..12)
            .map(|_| {
                let mut e = [
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(0.05..0.15),
                ];
                (0..12)
                    .map(|_| {
                        let eta = e.map(|x| -x / 0.8);
                        let step = Step {
                            error: e,
                            eta,
                            motors: [eta[0], -eta[0], eta[1], -eta[1], eta[2], -eta[2], 0.0],
                        };
                        e = e.map(|x| x * 0.5);
                        step
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn cloning_reduces_the_loss_and_reproduces_the_teacher() {
        let data = teacher_trajectories();
        let spec = ModelSpec {
            name: "cdl".into(),
            layers: 2,
            hidden: 16,
            regressor: 3,
            output: OutputKind::Cartesian,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let cfg = TrainConfig {
            epochs: 80,
            ..Default::default()
        };
        let (net, report) = train(&spec, &data, &cfg, &mut rng, |_, _, _| {}).expect("train");
        assert!(
            report.loss.1 < report.loss.0 * 0.2,
            "loss {:?}",
            report.loss
        );
        // The trained network reproduces the teacher's actions.
        let mut engine =
            super::super::gru::GruInference::new(&spec, net.weights(1).expect("weights"));
        let (xs, ys) = dataset(&data, &spec);
        let (mut worst, mut sq): (f64, f64) = (0.0, 0.0);
        for (x, y) in xs.iter().zip(&ys) {
            let mut out = [0.0; 3];
            engine.forward(x, &mut out);
            for k in 0..3 {
                worst = worst.max((out[k] - y[k]).abs());
                sq += (out[k] - y[k]).powi(2);
            }
        }
        let rms = (sq / (3 * xs.len()) as f64).sqrt();
        // Actions span ±0.19 m/s.
        assert!(
            rms < 0.01 && worst < 0.06,
            "action error rms {rms}, worst {worst} m/s"
        );
    }
}
