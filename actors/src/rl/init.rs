//! Orthogonal initialisation, as Stable-Baselines v2 starts its policies (`ortho_init`): each
//! weight matrix a scaled orthogonal matrix, each bias zero.
//!
//! Why not PyTorch's uniform initialisation, which the rest of the library uses: the paper's
//! values are SB2's, and SB2's small mean head (gain 0.01) starts the policy with μ ≈ 0, so
//! the first batches explore with σ = 1 around the centre of the action range rather than
//! around a random linear map of the observation.

use std::collections::HashMap;

use nalgebra::DMatrix;
use rand::RngExt;

use crate::nn::{MlpNet, Trainable};

/// One draw of the standard normal distribution (Box–Muller; the second value is dropped).
pub fn standard_normal<R: rand::Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // in (0, 1]: ln is finite
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A `rows × cols` matrix (row-major) with orthonormal rows or columns, whichever are fewer,
/// times `gain`: the Q of the QR decomposition of a Gaussian matrix, its columns' signs fixed
/// by R's diagonal so that Q is uniformly distributed (PyTorch's `orthogonal_`).
pub fn orthogonal<R: rand::Rng + ?Sized>(
    rows: usize,
    cols: usize,
    gain: f64,
    rng: &mut R,
) -> Vec<f32> {
    // QR of the tall orientation; transposed back for a wide matrix.
    let (tall, short) = (rows.max(cols), rows.min(cols));
    let a = DMatrix::from_fn(tall, short, |_, _| standard_normal(rng));
    let qr = a.qr();
    let mut q = qr.q();
    let r = qr.r();
    for j in 0..short {
        if r[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let m = if rows >= cols { q } else { q.transpose() };
    // nalgebra stores column-major; the weights are row-major.
    let mut out = Vec::with_capacity(rows * cols);
    for i in 0..rows {
        for j in 0..cols {
            out.push((m[(i, j)] * gain) as f32);
        }
    }
    out
}

/// Re-initialises `net`: every hidden layer's weight orthogonal with `hidden_gain`, the output
/// layer's with `head_gain`, every bias zero (layer by layer, in order).
pub fn orthogonal_mlp<R: rand::Rng + ?Sized>(
    net: &MlpNet,
    hidden_gain: f64,
    head_gain: f64,
    rng: &mut R,
) -> candle_core::Result<()> {
    let layers = net.spec().layers();
    let mut tensors = HashMap::new();
    for (k, (input, output)) in layers.iter().enumerate() {
        let gain = if k + 1 == layers.len() {
            head_gain
        } else {
            hidden_gain
        };
        tensors.insert(
            format!("net.{}.weight", 2 * k),
            orthogonal(*output, *input, gain, rng),
        );
        tensors.insert(format!("net.{}.bias", 2 * k), vec![0.0; *output]);
    }
    net.set_tensors(&tensors)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_matrices_have_orthonormal_rows_or_columns_times_the_gain() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (rows, cols) in [(6, 3), (3, 6), (5, 5)] {
            let w = orthogonal(rows, cols, 2.0, &mut rng);
            let m = DMatrix::from_row_slice(rows, cols, &w).map(f64::from);
            // The Gram matrix of the shorter side is gain² · I.
            let gram = if rows >= cols {
                m.transpose() * &m
            } else {
                &m * m.transpose()
            };
            let eye = DMatrix::<f64>::identity(gram.nrows(), gram.ncols()) * 4.0;
            assert!((gram - eye).amax() < 1e-5, "{rows}×{cols}");
        }
        let a = orthogonal(4, 4, 1.0, &mut rng);
        assert_ne!(a, orthogonal(4, 4, 1.0, &mut rng), "draws differ");
    }

    #[test]
    fn standard_normal_has_mean_zero_and_unit_variance() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| standard_normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }
}
