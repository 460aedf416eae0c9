//! The arithmetic the engines share: a weight matrix with zero-padded rows, its matrix–vector
//! product, and the activations.
//!
//! Why padded rows: with every row (and every input vector) a whole number of 16-float chunks,
//! the product has no scalar tail, and the compiler turns the fixed-size chunk loops into SIMD
//! without bounds checks, for AVX-512 (one register per chunk) and AVX2 (two). The padding
//! holds zeros in the weights and in the inputs, so it adds exact zeros and changes no result.
//! Four rows at a time share each load of the input and give the CPU four (or eight)
//! independent accumulator chains; a small network is bound by add latency, not memory.
//!
//! Everything here is `#[inline(always)]`, so that it is compiled into each engine's
//! `#[target_feature]` builds; nothing here allocates except [`PaddedMatrix::from_rows`].

/// Floats per SIMD chunk: one AVX-512 register, two AVX2 registers.
pub const LANES: usize = 16;

/// `n` rounded up to a whole number of [`LANES`].
pub const fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// A row-major `rows × cols` matrix whose rows are stored [`padded`] with zeros.
#[derive(Clone, Debug, PartialEq)]
pub struct PaddedMatrix {
    rows: usize,
    stride: usize,
    values: Vec<f32>,
}

impl PaddedMatrix {
    /// A matrix of `rows` rows made of the column blocks `blocks`, side by side: each block is a
    /// row-major `rows × width` slice with its `width`. (An LSTM layer's `[W_ih | W_hh]` is two
    /// blocks.) The caller has checked the blocks' lengths; a short block leaves zeros.
    pub fn from_rows(rows: usize, blocks: &[(&[f32], usize)]) -> Self {
        let cols: usize = blocks.iter().map(|(_, w)| w).sum();
        let stride = padded(cols);
        let mut values = vec![0.0; rows * stride];
        let mut offset = 0;
        for &(block, width) in blocks {
            if width > 0 {
                for (r, row) in block.chunks_exact(width).take(rows).enumerate() {
                    values[r * stride + offset..r * stride + offset + width].copy_from_slice(row);
                }
            }
            offset += width;
        }
        Self {
            rows,
            stride,
            values,
        }
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The padded row length: the length of the input vector [`matvec`](Self::matvec) takes.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// `out[i] = bias[i] + Σⱼ W[i][j]·x[j]` for `x` of length [`stride`](Self::stride) (zeros
    /// in the padding) and `out`, `bias` of length [`rows`](Self::rows).
    #[inline(always)]
    pub fn matvec(&self, bias: &[f32], x: &[f32], out: &mut [f32]) {
        let s = self.stride;
        let (x, _) = x[..s].as_chunks::<LANES>();
        let out = &mut out[..self.rows];
        let bias = &bias[..self.rows];
        let quads = self.rows / 4;
        for ((w, o), b) in self
            .values
            .chunks_exact(4 * s)
            .zip(out.chunks_exact_mut(4))
            .zip(bias.chunks_exact(4))
        {
            let (r0, rest) = w.split_at(s);
            let (r1, rest) = rest.split_at(s);
            let (r2, r3) = rest.split_at(s);
            let (r0, r1, r2, r3) = (
                r0.as_chunks::<LANES>().0,
                r1.as_chunks::<LANES>().0,
                r2.as_chunks::<LANES>().0,
                r3.as_chunks::<LANES>().0,
            );
            // Four separate accumulators (not an array of them), so that they stay in registers.
            let (mut a0, mut a1, mut a2, mut a3) =
                ([0.0f32; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
            for ((((xc, w0), w1), w2), w3) in x.iter().zip(r0).zip(r1).zip(r2).zip(r3) {
                for k in 0..LANES {
                    a0[k] += w0[k] * xc[k];
                    a1[k] += w1[k] * xc[k];
                    a2[k] += w2[k] * xc[k];
                    a3[k] += w3[k] * xc[k];
                }
            }
            o[0] = b[0] + horizontal_sum(a0);
            o[1] = b[1] + horizontal_sum(a1);
            o[2] = b[2] + horizontal_sum(a2);
            o[3] = b[3] + horizontal_sum(a3);
        }
        for i in quads * 4..self.rows {
            let row = self.values[i * s..(i + 1) * s].as_chunks::<LANES>().0;
            let mut acc = [0.0f32; LANES];
            for (xc, a) in x.iter().zip(row) {
                for k in 0..LANES {
                    acc[k] += a[k] * xc[k];
                }
            }
            out[i] = bias[i] + horizontal_sum(acc);
        }
    }
}

/// The sum of one accumulator chunk, as a pairwise tree (in a fixed order, so every build gets
/// the same bits).
#[inline(always)]
fn horizontal_sum(acc: [f32; LANES]) -> f32 {
    let mut half = [0.0f32; LANES / 2];
    for k in 0..LANES / 2 {
        half[k] = acc[k] + acc[k + LANES / 2];
    }
    let quarter = [
        half[0] + half[4],
        half[1] + half[5],
        half[2] + half[6],
        half[3] + half[7],
    ];
    (quarter[0] + quarter[2]) + (quarter[1] + quarter[3])
}

/// The logistic function `1 / (1 + e⁻ˣ)`, to ~1e-7 absolute.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + crate::fastmath::exp(-x))
}

/// `tanh x = 2σ(2x) − 1`, to ~2e-7 absolute.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    2.0 * sigmoid(2.0 * x) - 1.0
}

/// ELU with α = 1 (PyTorch's default): `x` for `x > 0`, else `eˣ − 1`.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        crate::fastmath::exp(x) - 1.0
    }
}

/// ReLU: `max(x, 0)`.
#[inline(always)]
pub fn relu(x: f32) -> f32 {
    if x > 0.0 { x } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_matvec_equals_the_plain_product_for_every_shape() {
        for rows in [1, 3, 4, 5, 8, 13] {
            for (a, b) in [(1, 0), (3, 5), (16, 0), (7, 9), (17, 16), (40, 33)] {
                let wa: Vec<f32> = (0..rows * a).map(|i| (i as f32 * 0.37).sin()).collect();
                let wb: Vec<f32> = (0..rows * b).map(|i| (i as f32 * 0.11).cos()).collect();
                let m = PaddedMatrix::from_rows(rows, &[(&wa, a), (&wb, b)]);
                assert_eq!(m.stride() % LANES, 0);
                let mut x = vec![0.0; m.stride()];
                for (j, v) in x.iter_mut().take(a + b).enumerate() {
                    *v = (j as f32 * 0.5).sin();
                }
                let bias: Vec<f32> = (0..rows).map(|i| i as f32 * 0.1).collect();
                let mut out = vec![0.0; rows];
                m.matvec(&bias, &x, &mut out);
                for i in 0..rows {
                    let want: f64 = f64::from(bias[i])
                        + (0..a)
                            .map(|j| f64::from(wa[i * a + j]) * f64::from(x[j]))
                            .sum::<f64>()
                        + (0..b)
                            .map(|j| f64::from(wb[i * b + j]) * f64::from(x[a + j]))
                            .sum::<f64>();
                    assert!(
                        (f64::from(out[i]) - want).abs() < 1e-5,
                        "{rows}×({a}+{b}) row {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn activations_are_accurate() {
        for i in -8000..8000 {
            let x = i as f32 * 0.01;
            let s = 1.0 / (1.0 + (-f64::from(x)).exp());
            assert!((f64::from(sigmoid(x)) - s).abs() < 1e-6, "sigmoid({x})");
            assert!(
                (f64::from(tanh(x)) - f64::from(x).tanh()).abs() < 1e-6,
                "tanh({x})"
            );
            let e = if x > 0.0 {
                f64::from(x)
            } else {
                f64::from(x).exp_m1()
            };
            assert!((f64::from(elu(x)) - e).abs() < 1e-6, "elu({x})");
            assert_eq!(relu(x), x.max(0.0));
        }
    }
}
