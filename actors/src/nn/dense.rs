//! A linear layer for batched evaluation: many rows (MPPI's samples, an energy model's
//! candidate actions, one observation) through the same weights.
//!
//! Each weight is stored transposed (`[input][output]`) and zero-padded to a multiple of
//! [`LANES`] outputs, so that the inner loop runs over whole SIMD registers held in place
//! (const-generic accumulators, the sum over inputs split into two or four independent partial
//! sums so a narrow layer does not wait on multiply–add latency). Where the CPU has AVX-512 or
//! AVX2 + FMA the loop is compiled for them, selected at run time, so the binary runs
//! anywhere; 16-, 32- and 64-output layers use the intrinsics kernels of [`super::simd`]. Every
//! build computes the same bits: each output is one chain of fused multiply–adds (the bias,
//! then each input in order).

use super::kernels::Activation;
#[cfg(target_arch = "x86_64")]
use super::simd;

/// Defines `$name`, [`Dense::forward`] compiled for `$feature`: layers of the listed widths run
/// the intrinsics kernel `$kernel::<V, R>` (`V` registers per row, `R` rows per block, chosen
/// per width so the accumulators stay in registers), others the portable loops.
macro_rules! simd_forward {
    ($(#[$doc:meta])* $vis:vis fn $name:ident, $feature:literal, $kernel:ident,
     [$($width:literal => ($v:literal, $r:literal)),*]) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        $vis fn $name(
            &self,
            rows: usize,
            x: &[f32],
            stride_in: usize,
            row_bias: Option<&[f32]>,
            out: &mut [f32],
            act: Option<Activation>,
        ) {
            let (wt, input, bias) = (&self.wt, self.input, &self.bias);
            // SAFETY: this function is only called where the CPU has the features.
            unsafe {
                match self.output {
                    $($width => simd::$kernel::<$v, $r>(
                        wt, input, bias, row_bias, x, stride_in, rows, out, act,
                    ),)*
                    _ => self.forward_portable(rows, x, stride_in, row_bias, out, act),
                }
            }
        }
    };
}

/// Outputs are padded to a multiple of this.
pub const LANES: usize = 8;

/// Rounds `n` up to a multiple of [`LANES`].
pub fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// One linear layer for batched inference.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Inputs read from each row (a row may be wider: see `stride_in`).
    pub input: usize,
    /// Padded outputs written per row.
    pub output: usize,
    /// `[input][output]`, transposed and padded with zeros.
    pub wt: Vec<f32>,
    /// Padded bias.
    pub bias: Vec<f32>,
}

impl Dense {
    /// From PyTorch's `[out, in]` weight and `[out]` bias, padding outputs to `out_padded`.
    pub fn from_torch(w: &[f32], b: &[f32], input: usize, out: usize, out_padded: usize) -> Self {
        let mut wt = vec![0.0; input * out_padded];
        for o in 0..out {
            for i in 0..input {
                wt[i * out_padded + o] = w[o * input + i];
            }
        }
        let mut bias = vec![0.0; out_padded];
        bias[..out].copy_from_slice(&b[..out]);
        Self {
            input,
            output: out_padded,
            wt,
            bias,
        }
    }

    /// `out[r] = act(x[r] · W + bias_r)` for `rows` rows; `x` rows are `stride_in` apart; the
    /// bias of row r is `row_bias[r]` if given (a per-row bias of `output` values), else the
    /// layer's own; no activation where `act` is `None`.
    pub fn forward(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: Option<Activation>,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.forward_avx512(rows, x, stride_in, row_bias, out, act) };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.forward_avx2(rows, x, stride_in, row_bias, out, act) };
                return;
            }
        }
        self.forward_portable(rows, x, stride_in, row_bias, out, act);
    }

    simd_forward!(
        /// [`forward`](Self::forward) for AVX2: the intrinsics kernels for 16, 32 or 64 outputs.
        pub(crate) fn forward_avx2, "avx2,fma", rows_avx2, [16 => (2, 6), 32 => (4, 3), 64 => (8, 1)]
    );

    simd_forward!(
        /// [`forward`](Self::forward) for AVX-512: the intrinsics kernels for 16, 32 or 64 outputs.
        fn forward_avx512, "avx512f,avx2,fma", rows_avx512, [16 => (1, 8), 32 => (2, 6), 64 => (4, 4)]
    );

    /// [`forward`](Self::forward) in plain loops (for any other width, and any other CPU).
    #[inline(always)]
    pub(crate) fn forward_portable(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: Option<Activation>,
    ) {
        // Partial sums per width, measured on this machine's Xeon: enough independent
        // accumulators to hide the multiply–add latency, few enough to stay in registers.
        match self.output {
            // 16, 32 and 64 outputs: one chain per output, the AVX-512 kernel's order.
            8 => self.rows_fixed::<8, 4>(rows, x, stride_in, row_bias, out, act),
            16 => self.rows_fixed::<16, 1>(rows, x, stride_in, row_bias, out, act),
            24 => self.rows_fixed::<24, 2>(rows, x, stride_in, row_bias, out, act),
            32 => self.rows_fixed::<32, 1>(rows, x, stride_in, row_bias, out, act),
            48 => self.rows_fixed::<48, 2>(rows, x, stride_in, row_bias, out, act),
            64 => self.rows_fixed::<64, 1>(rows, x, stride_in, row_bias, out, act),
            72 => self.rows_fixed::<72, 2>(rows, x, stride_in, row_bias, out, act),
            128 => self.rows_fixed::<128, 2>(rows, x, stride_in, row_bias, out, act),
            _ => self.rows_any(rows, x, stride_in, row_bias, out, act),
        }
    }

    #[inline(always)]
    fn rows_fixed<const N: usize, const P: usize>(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: Option<Activation>,
    ) {
        for r in 0..rows {
            self.row_split::<N, P>(r, x, stride_in, row_bias, out, act);
        }
    }

    /// One row with the sum over inputs split into `P` independent partial sums: a narrow
    /// layer has too few accumulators to hide the multiply–add latency otherwise.
    #[inline(always)]
    fn row_split<const N: usize, const P: usize>(
        &self,
        r: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: Option<Activation>,
    ) {
        let (wt, _) = self.wt[..self.input * N].as_chunks::<N>();
        let xr = &x[r * stride_in..r * stride_in + self.input];
        let mut acc = [[0.0f32; N]; P];
        match row_bias {
            Some(b) => acc[0].copy_from_slice(&b[r * N..(r + 1) * N]),
            None => acc[0].copy_from_slice(&self.bias[..N]),
        }
        let (wc, wrest) = wt.as_chunks::<P>();
        let (xc, xrest) = xr.as_chunks::<P>();
        for (ws, xs) in wc.iter().zip(xc) {
            for p in 0..P {
                let a = xs[p];
                for j in 0..N {
                    acc[p][j] = a.mul_add(ws[p][j], acc[p][j]);
                }
            }
        }
        for (w, a) in wrest.iter().zip(xrest) {
            for j in 0..N {
                acc[0][j] = a.mul_add(w[j], acc[0][j]);
            }
        }
        let mut sum = acc[0];
        for part in &acc[1..] {
            for j in 0..N {
                sum[j] += part[j];
            }
        }
        if let Some(a) = act {
            for v in &mut sum {
                *v = a.apply(*v);
            }
        }
        out[r * N..(r + 1) * N].copy_from_slice(&sum);
    }

    fn rows_any(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: Option<Activation>,
    ) {
        let n = self.output;
        for r in 0..rows {
            let o = &mut out[r * n..(r + 1) * n];
            match row_bias {
                Some(b) => o.copy_from_slice(&b[r * n..(r + 1) * n]),
                None => o.copy_from_slice(&self.bias),
            }
            let xr = &x[r * stride_in..r * stride_in + self.input];
            for (a, w) in xr.iter().zip(self.wt.chunks_exact(n)) {
                for j in 0..n {
                    o[j] = a.mul_add(w[j], o[j]);
                }
            }
            if let Some(a) = act {
                for v in o.iter_mut() {
                    *v = a.apply(*v);
                }
            }
        }
    }
}
