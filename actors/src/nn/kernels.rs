//! The arithmetic the engines share: the activations, the row-major dot product and
//! matrix–vector product (the GRU's), a weight matrix with zero-padded rows and its product
//! (the LSTM's), and [`simd_dispatch!`], which compiles an engine's forward pass for AVX-512,
//! AVX2 + FMA and any CPU and picks one at run time. (The batched layers' kernels, whose
//! weights are stored transposed, are [`super::dense`].)
//!
//! Why two row-major layouts: the GRU's trained H₂Arm policies were validated with the plain
//! dot product (its order of additions fixes their bits, and so the study's trace digests),
//! and it reads each row once for every step of a window (memory-bound for a 5 × 500 GRU);
//! the padded matrix computes four rows at a time over whole SIMD chunks, which is faster for
//! the latency-bound small layers of a streaming LSTM.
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

/// ELU with α = 1 (PyTorch's default): `x` for `x > 0`, else `eˣ − 1` (the argument of `exp`
/// clamped at −30, below which `eˣ − 1` is −1 in `f32`, so that NaN cannot arise).
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        crate::fastmath::exp(x.max(-30.0)) - 1.0
    }
}

/// ReLU: `max(x, 0)`.
#[inline(always)]
pub fn relu(x: f32) -> f32 {
    if x > 0.0 { x } else { 0.0 }
}

/// An activation between layers, PyTorch's module of the same name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `nn.Tanh`.
    Tanh,
    /// `nn.ReLU`.
    Relu,
    /// `nn.ELU` with α = 1.
    Elu,
    /// `nn.Sigmoid`.
    Sigmoid,
}

impl Activation {
    /// The activation of `x`.
    #[inline(always)]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Tanh => tanh(x),
            Activation::Relu => relu(x),
            Activation::Elu => elu(x),
            Activation::Sigmoid => sigmoid(x),
        }
    }

    /// Its name in architecture strings.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
            Activation::Elu => "elu",
            Activation::Sigmoid => "sigmoid",
        }
    }

    /// The same activation on a candle tensor (for training).
    pub fn candle(self, x: &candle_core::Tensor) -> candle_core::Result<candle_core::Tensor> {
        match self {
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.relu(),
            Activation::Elu => x.elu(1.0),
            Activation::Sigmoid => candle_nn::ops::sigmoid(x),
        }
    }
}

/// A dot product with eight independent accumulators over fixed-size chunks, which the compiler
/// turns into SIMD (no bounds checks, no serial dependency); the tail past the last chunk is
/// summed separately.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (ca, ta) = a.as_chunks::<8>();
    let (cb, tb) = b.as_chunks::<8>();
    let mut acc = [0.0f32; 8];
    for (x, y) in ca.iter().zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f32 = ta.iter().zip(tb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

/// `out[i] = b[i] + w[i] · x` for a row-major `w` of `out.len()` rows of `x.len()` values.
#[inline(always)]
pub fn matvec(w: &[f32], b: &[f32], x: &[f32], out: &mut [f32]) {
    let n = x.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = b[i] + dot(&w[i * n..(i + 1) * n], x);
    }
}

/// Defines the method `$name(&mut self, args…)` that runs `$portable` (an `#[inline(always)]`
/// method with the same arguments) compiled for AVX-512, for AVX2 + FMA, or for the baseline
/// CPU, whichever this CPU has, with the two extra builds `$avx512` and `$avx2`. The builds do
/// the same operations in the same order (Rust never fuses a multiply and an add by itself),
/// so they give the same bits.
macro_rules! simd_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident(&mut self $(, $arg:ident: $ty:ty)*)
        via $avx512:ident, $avx2:ident => $portable:ident) => {
        $(#[$meta])*
        $vis fn $name(&mut self $(, $arg: $ty)*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features the function is compiled for.
                    unsafe { self.$avx512($($arg),*) };
                    return;
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU has the features the function is compiled for.
                    unsafe { self.$avx2($($arg),*) };
                    return;
                }
            }
            self.$portable($($arg),*);
        }

        #[doc = concat!("[`", stringify!($name), "`](Self::", stringify!($name), ") compiled for AVX-512.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx2,fma")]
        fn $avx512(&mut self $(, $arg: $ty)*) {
            self.$portable($($arg),*);
        }

        #[doc = concat!("[`", stringify!($name), "`](Self::", stringify!($name), ") compiled for AVX2 + FMA.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn $avx2(&mut self $(, $arg: $ty)*) {
            self.$portable($($arg),*);
        }
    };
}
pub(crate) use simd_dispatch;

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
        for i in -30000..8000 {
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
            let s = Activation::Sigmoid.apply(x);
            assert!((f64::from(s) - 1.0 / (1.0 + (-f64::from(x)).exp())).abs() < 1e-6);
        }
    }
}
