//! Behavioural cloning: fit a [`GruNet`] to the teacher's successful trajectories, with the
//! shared training glue of [`crate::nn::train`].
//!
//! Each step of a trajectory pairs the observed error `e(t)` with the teacher's action at that
//! step (η* for CDL, u* for MDL). The input of a sample is the regressor
//! `[e(t−l+1), …, e(t)]` (the first error repeated before the start), standardised per axis (the
//! axes have different spreads: without it the network leans on the widest one). The loss is the
//! mean squared error in normalised output units (targets centred and scaled per dimension), minimised by
//! Adam (AdamW with zero weight decay) over shuffled batches; a held-out fraction of the samples
//! picks the best epoch. Options, all off by default (the paper's setup): weight decay, input
//! noise, gradient clipping, and mirrored copies of the trajectories (`mirror_x`). The
//! trajectories can be saved to and loaded from a JSON file ([`save_trajectories`],
//! [`load_trajectories`]) to retrain without collecting again.

use candle_core::{Device, Tensor};

use super::gru::{GruNet, ModelSpec, OutputKind};
use super::kinematics::MOTORS;
use crate::nn::Trainable;
use crate::nn::train::{self, EarlyStopping};
use crate::nn::{Affine, Normalisation, ScaleForm};
use runtime_core::actor::gaussian;

/// One step of a teacher trajectory.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Step {
    /// Observed error `r − r*`, m.
    pub error: [f64; 3],
    /// Teacher's Cartesian velocity η*, m/s.
    pub eta: [f64; 3],
    /// Teacher's motor speeds u*, rad/s.
    pub motors: [f64; MOTORS],
}

impl Step {
    /// The step mirrored about the arm's vertical plane (image x → −x): the same arm, the same
    /// teacher, the blob on the other side. The base yaw turns the other way (its two motors
    /// negated); the pitch joints and the extension are unchanged.
    pub fn mirrored_x(&self) -> Self {
        let mut m = *self;
        m.error[0] = -m.error[0];
        m.eta[0] = -m.eta[0];
        m.motors[0] = -m.motors[0];
        m.motors[1] = -m.motors[1];
        m
    }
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
    /// Standard deviation of Gaussian noise added to every error of a training regressor,
    /// drawn afresh for each batch, m (0: none). Measurement-like noise: it smooths the fitted
    /// map around the teacher's states.
    #[serde(default)]
    pub input_noise: f64,
    /// Largest global norm of a batch's gradient; larger ones are scaled down to it (0: no
    /// clipping).
    #[serde(default)]
    pub gradient_clip: f64,
    /// Also train on every trajectory mirrored about the arm's vertical plane
    /// ([`Step::mirrored_x`]): uses the arm's left–right symmetry, and puts mirrored Ref1/Ref2
    /// states into the Ref3/Ref4 corners — not the paper's setup, which tests extrapolation there.
    #[serde(default)]
    pub mirror_x: bool,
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
            input_noise: 0.0,
            gradient_clip: 0.0,
            mirror_x: false,
        }
    }
}

/// A file of teacher trajectories (JSON), so that training and evaluation can be rerun without
/// collecting again (the trainer's `save_dataset` / `load_dataset`).
#[derive(serde::Serialize, serde::Deserialize)]
struct DatasetFile {
    /// Format marker.
    format: String,
    trajectories: Vec<Vec<Step>>,
}

const DATASET_FORMAT: &str = "h2arm-teacher-trajectories-v1";

/// Writes `trajectories` to `path` (JSON; floats round-trip exactly).
pub fn save_trajectories(
    path: &std::path::Path,
    trajectories: &[Vec<Step>],
) -> std::io::Result<()> {
    let file = DatasetFile {
        format: DATASET_FORMAT.into(),
        trajectories: trajectories.to_vec(),
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(
        path,
        serde_json::to_vec(&file).map_err(std::io::Error::other)?,
    )
}

/// Reads trajectories written by [`save_trajectories`].
pub fn load_trajectories(path: &std::path::Path) -> std::io::Result<Vec<Vec<Step>>> {
    let file: DatasetFile =
        serde_json::from_slice(&std::fs::read(path)?).map_err(std::io::Error::other)?;
    if file.format != DATASET_FORMAT {
        return Err(std::io::Error::other(format!(
            "{}: format `{}`, expected `{DATASET_FORMAT}`",
            path.display(),
            file.format
        )));
    }
    Ok(file.trajectories)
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

/// `xs`, each value plus N(0, sigma²).
fn with_noise(xs: &[&Vec<[f64; 3]>], sigma: f64, rng: &mut impl rand::Rng) -> Vec<Vec<[f64; 3]>> {
    xs.iter()
        .map(|x| {
            x.iter()
                .map(|e| e.map(|v| v + sigma * gaussian(rng)))
                .collect()
        })
        .collect()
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
) -> candle_core::Result<(GruNet, TrainReport)> {
    let mirrored: Vec<Vec<Step>>;
    let trajectories = if cfg.mirror_x {
        mirrored = trajectories
            .iter()
            .flat_map(|t| [t.clone(), t.iter().map(Step::mirrored_x).collect()])
            .collect();
        &mirrored[..]
    } else {
        trajectories
    };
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
        input: Affine {
            offset: input_offset.to_vec(),
            scale: input_scale.to_vec(),
            form: ScaleForm::Gain,
        },
        output: Affine {
            offset: offset.clone(),
            scale: scale.clone(),
            form: ScaleForm::Spread,
        },
    };
    let mut order: Vec<usize> = (0..xs.len()).collect();
    train::shuffle(&mut order, rng);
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
    let net = spec.network(rng, &norm)?;
    let vars = net.vars();
    let mut opt = train::adam(vars.clone(), cfg.learning_rate, cfg.weight_decay)?;
    let mut train_idx = train_idx.to_vec();
    let (mut first, mut last) = (f64::NAN, f64::NAN);
    let mut best = EarlyStopping::new(None);
    for epoch in 1..=cfg.epochs.max(1) {
        train::shuffle(&mut train_idx, rng);
        let (mut sum, mut batches) = (0.0, 0);
        for batch in train_idx.chunks(cfg.batch_size.max(1)) {
            let batch_x: Vec<_> = batch.iter().map(|&i| &xs[i]).collect();
            let x = if cfg.input_noise > 0.0 {
                let noisy = with_noise(&batch_x, cfg.input_noise, rng);
                tensor(&noisy.iter().collect::<Vec<_>>(), spec.regressor)?
            } else {
                tensor(&batch_x, spec.regressor)?
            };
            let y = targets(
                &batch.iter().map(|&i| &ys[i]).collect::<Vec<_>>(),
                &offset,
                &scale,
            )?;
            let loss = (net.forward_normalised(&x)? - y)?.sqr()?.mean_all()?;
            train::step(&mut opt, &vars, &loss, cfg.gradient_clip)?;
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
        best.observe(val_loss, epoch, || net.tensors())?;
        progress(epoch, train_loss, val_loss);
    }
    if let Some(w) = &best.snapshot {
        net.set_tensors(w)?;
    }
    let report = TrainReport {
        samples: (train_idx.len(), n_val),
        loss: (first, last),
        best: best.best,
    };
    Ok((net, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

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
            super::super::gru::engine(&spec.weights(&net, 1).expect("weights")).expect("engine");
        let (xs, ys) = dataset(&data, &spec);
        let (mut worst, mut sq): (f64, f64) = (0.0, 0.0);
        for (x, y) in xs.iter().zip(&ys) {
            let mut out = [0.0; 3];
            engine.forward(x, &mut out).expect("forward");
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

    #[test]
    fn regularised_cloning_still_fits_the_teacher() {
        let data = teacher_trajectories();
        let spec = ModelSpec {
            name: "mdl".into(),
            layers: 2,
            hidden: 16,
            regressor: 3,
            output: OutputKind::Motor,
        };
        let cfg = TrainConfig {
            epochs: 40,
            input_noise: 0.003,
            gradient_clip: 1.0,
            weight_decay: 0.01,
            ..Default::default()
        };
        let run = |seed| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let (net, report) = train(&spec, &data, &cfg, &mut rng, |_, _, _| {}).expect("train");
            (spec.weights(&net, 1).expect("weights"), report)
        };
        let (w, report) = run(3);
        assert!(
            report.loss.1 < report.loss.0 * 0.3,
            "loss {:?}",
            report.loss
        );
        // Noise and clipping are seeded: the same seed, the same weights.
        assert_eq!(run(3).0, w);
    }

    #[test]
    fn trajectories_round_trip_through_a_file() {
        let data = teacher_trajectories();
        let path = std::env::temp_dir().join(format!("bc-dataset-{}.json", std::process::id()));
        save_trajectories(&path, &data).expect("save");
        let back = load_trajectories(&path).expect("load");
        std::fs::remove_file(&path).ok();
        assert_eq!(back, data, "floats round-trip exactly");
        let other = std::env::temp_dir().join(format!("bc-other-{}.json", std::process::id()));
        std::fs::write(&other, br#"{"format":"something-else","trajectories":[]}"#).expect("write");
        assert!(load_trajectories(&other).is_err());
        std::fs::remove_file(&other).ok();
    }

    #[test]
    fn mirroring_turns_the_yaw_the_other_way_and_nothing_else() {
        use super::super::kinematics::joint_rates_for_motors;
        let step = Step {
            error: [0.1, -0.05, 0.12],
            eta: [-0.05, 0.02, -0.04],
            motors: [-0.33, 0.33, 0.06, -0.06, 0.09, -0.09, 3.05],
        };
        let m = step.mirrored_x();
        assert_eq!(m.mirrored_x(), step);
        assert_eq!(m.error, [-0.1, -0.05, 0.12]);
        assert_eq!(m.eta, [0.05, 0.02, -0.04]);
        let (q, qm) = (
            joint_rates_for_motors(&step.motors),
            joint_rates_for_motors(&m.motors),
        );
        assert_eq!(qm, [-q[0], q[1], q[2], q[3]]);
        // Training on mirrored copies doubles the samples.
        let data = teacher_trajectories();
        let spec = ModelSpec {
            name: "cdl".into(),
            layers: 1,
            hidden: 4,
            regressor: 2,
            output: OutputKind::Cartesian,
        };
        let cfg = TrainConfig {
            epochs: 1,
            mirror_x: true,
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (_, report) = train(&spec, &data, &cfg, &mut rng, |_, _, _| {}).expect("train");
        let samples: usize = data.iter().map(Vec::len).sum();
        assert_eq!(report.samples.0 + report.samples.1, 2 * samples);
    }
}
