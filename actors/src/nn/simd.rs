//! The AVX-512 and AVX2 kernels of [`Dense`](super::dense::Dense) for layers of 16, 32 or 64
//! outputs, and the activations on SIMD registers.
//!
//! A block of `R` rows is computed at once: for each input, the layer's `V` weight vectors
//! (16 outputs each, 8 for AVX2) are loaded once and multiply–added into the `R × V`
//! accumulators, which stay in registers (20 of AVX-512's 32 for 64 outputs × 4 rows).
//! Compared with one row at a time, that is a quarter of the weight loads, and `R × V` independent chains hide the latency of
//! the multiply–add. Written with intrinsics because the compiler's auto-vectoriser, given the
//! same loop over arrays, spilled the accumulators.
//!
//! Every output is the same chain of fused multiply–adds as in the portable code (the bias,
//! then each input in order), and each activation is the same operations in the same order as
//! its scalar form in [`super::kernels`] (the exponential of [`crate::fastmath::exp`]), so the
//! result is the same bits as on a machine without AVX-512. Both kernels are one body
//! ([`kernel!`]), and both sets of activations one body ([`activations!`]), instantiated with
//! each instruction set's register type and intrinsics.

#![allow(unsafe_code)]

use std::arch::x86_64::*;

use super::dense::{Dense, Rows};
use super::kernels::Activation;

// The activations as const-generic parameters of the kernels.
const NONE: u8 = 0;
const ELU: u8 = 1;
const RELU: u8 = 2;
const SIGMOID: u8 = 3;
const TANH: u8 = 4;

/// The activation a kernel's const parameter names.
const fn activation(a: u8) -> Option<Activation> {
    match a {
        ELU => Some(Activation::Elu),
        RELU => Some(Activation::Relu),
        SIGMOID => Some(Activation::Sigmoid),
        TANH => Some(Activation::Tanh),
        _ => None,
    }
}

/// Defines `$rows`: `out[r] = act(x[r] · W + bias_r)` for `rows` rows of a layer with
/// `$lanes·V` outputs and `input` inputs (`wt` is `[input][$lanes·V]`; the bias of row r is
/// `row_bias[r]` if given), in blocks of `R` rows and then one by one.
macro_rules! kernel {
    ($rows:ident, $blocks:ident, $block:ident, $feature:literal, $lanes:literal, $act:ident,
     $zero:ident, $load:ident, $store:ident, $splat:ident, $fma:ident) => {
        /// See [`kernel!`].
        ///
        /// # Safety
        ///
        #[doc = concat!("The CPU must have ", $feature, ". The slices are checked (the function panics if one is short).")]
        #[target_feature(enable = $feature)]
        pub(super) unsafe fn $rows<const V: usize, const R: usize>(
            layer: &Dense,
            rows: Rows<'_>,
            act: Option<Activation>,
            out: &mut [f32],
        ) {
            let n = $lanes * V;
            let count = rows.count;
            assert!(layer.wt.len() >= layer.input * n && layer.bias.len() >= n);
            assert!(count == 0 || rows.x.len() >= (count - 1) * rows.stride + layer.input);
            assert!(out.len() >= count * n);
            if let Some(b) = rows.bias {
                assert!(b.len() >= count * n);
            }
            // SAFETY: the slices were checked for every row, and the CPU has the features.
            // One instantiation per activation: chosen once per call, not per register.
            unsafe {
                match act {
                    None => $blocks::<V, R, NONE>(layer, rows, out),
                    Some(Activation::Elu) => $blocks::<V, R, ELU>(layer, rows, out),
                    Some(Activation::Relu) => $blocks::<V, R, RELU>(layer, rows, out),
                    Some(Activation::Sigmoid) => $blocks::<V, R, SIGMOID>(layer, rows, out),
                    Some(Activation::Tanh) => $blocks::<V, R, TANH>(layer, rows, out),
                }
            }
        }

        #[doc = concat!("The rows of `", stringify!($rows), "` with activation `A`, in blocks of `R`. Safety: the caller checked the slices.")]
        #[target_feature(enable = $feature)]
        #[inline]
        unsafe fn $blocks<const V: usize, const R: usize, const A: u8>(
            layer: &Dense,
            rows: Rows<'_>,
            out: &mut [f32],
        ) {
            let blocked = rows.count / R * R;
            // SAFETY: as for the caller.
            unsafe {
                for r0 in (0..blocked).step_by(R) {
                    $block::<V, R, A>(layer, rows, r0, out);
                }
                for r in blocked..rows.count {
                    $block::<V, 1, A>(layer, rows, r, out);
                }
            }
        }

        #[doc = concat!("Rows `r0..r0 + R` of `", stringify!($rows), "`. Safety: the caller checked the slices.")]
        #[target_feature(enable = $feature)]
        #[inline]
        unsafe fn $block<const V: usize, const R: usize, const A: u8>(
            layer: &Dense,
            rows: Rows<'_>,
            r0: usize,
            out: &mut [f32],
        ) {
            let act = activation(A);
            let n = $lanes * V;
            let (wt, input, bias) = (&layer.wt, layer.input, &layer.bias);
            let (x, stride_in, row_bias) = (rows.x, rows.stride, rows.bias);
            // SAFETY: every pointer stays inside the slices `$rows` checked.
            unsafe {
                let mut acc = [[$zero(); V]; R];
                for (q, a) in acc.iter_mut().enumerate() {
                    let b = match row_bias {
                        Some(b) => b.as_ptr().add((r0 + q) * n),
                        None => bias.as_ptr(),
                    };
                    for (v, lane) in a.iter_mut().enumerate() {
                        *lane = $load(b.add($lanes * v));
                    }
                }
                let w = wt.as_ptr();
                let xp = x.as_ptr();
                for i in 0..input {
                    let mut wv = [$zero(); V];
                    for (v, lane) in wv.iter_mut().enumerate() {
                        *lane = $load(w.add(i * n + $lanes * v));
                    }
                    for (q, a) in acc.iter_mut().enumerate() {
                        let xq = $splat(*xp.add((r0 + q) * stride_in + i));
                        for (lane, wl) in a.iter_mut().zip(&wv) {
                            *lane = $fma(xq, *wl, *lane);
                        }
                    }
                }
                let o = out.as_mut_ptr();
                for (q, a) in acc.iter().enumerate() {
                    for (v, lane) in a.iter().enumerate() {
                        let s = match act {
                            Some(a) => $act(a, *lane),
                            None => *lane,
                        };
                        $store(o.add((r0 + q) * n + $lanes * v), s);
                    }
                }
            }
        }
    };
}

kernel!(
    rows_avx512,
    blocks_avx512,
    block_avx512,
    "avx512f",
    16,
    activation16,
    _mm512_setzero_ps,
    _mm512_loadu_ps,
    _mm512_storeu_ps,
    _mm512_set1_ps,
    _mm512_fmadd_ps
);
kernel!(
    rows_avx2,
    blocks_avx2,
    block_avx2,
    "avx2,fma",
    8,
    activation8,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_set1_ps,
    _mm256_fmadd_ps
);

/// Defines `$exp` (the exponential of [`crate::fastmath::exp`]), and `$act`, each
/// [`Activation`] on a register, for one instruction set: the scalar code's operations in its
/// order (no fused steps), so the same bits. `$gt0` selects, per lane, its second argument where
/// the first is above zero and its third elsewhere.
macro_rules! activations {
    ($feature:literal, $v:ty, $exp:ident, $act:ident, $gt0:ident, $set1:ident, $add:ident,
     $sub:ident, $mul:ident, $div:ident, $max:ident, $min:ident, $cvtt:ident, $add_epi32:ident,
     $set1_epi32:ident, $slli:ident, $cast:ident) => {
        #[target_feature(enable = $feature)]
        #[inline]
        fn $exp(x: $v) -> $v {
            const ROUND: f32 = 12_582_912.0;
            let c = |v: f32| $set1(v);
            let y = $mul(
                $min($max(x, c(-87.0)), c(88.0)),
                c(std::f32::consts::LOG2_E),
            );
            let n = $sub($add(y, c(ROUND)), c(ROUND));
            let f = $sub(y, n);
            // Horner from the inside out, as the scalar code nests it.
            let mut p = $add(c(0.001_333_355), $mul(f, c(0.000_154_035_3)));
            p = $add(c(0.009_618_129), $mul(f, p));
            p = $add(c(0.055_504_11), $mul(f, p));
            p = $add(c(0.240_226_5), $mul(f, p));
            p = $add(c(std::f32::consts::LN_2), $mul(f, p));
            p = $add(c(1.0), $mul(f, p));
            let bits = $slli::<23>($add_epi32($cvtt(n), $set1_epi32(127)));
            $mul(p, $cast(bits))
        }

        #[target_feature(enable = $feature)]
        #[inline]
        fn $act(act: Activation, x: $v) -> $v {
            let c = |v: f32| $set1(v);
            let sigmoid = |x: $v| $div(c(1.0), $add(c(1.0), $exp($mul(x, c(-1.0)))));
            match act {
                Activation::Elu => $gt0(x, x, $sub($exp($max(x, c(-30.0))), c(1.0))),
                Activation::Relu => $gt0(x, x, c(0.0)),
                Activation::Sigmoid => sigmoid(x),
                Activation::Tanh => $sub($mul(c(2.0), sigmoid($mul(c(2.0), x))), c(1.0)),
            }
        }
    };
}

activations!(
    "avx2,fma",
    __m256,
    exp8,
    activation8,
    gt0_select8,
    _mm256_set1_ps,
    _mm256_add_ps,
    _mm256_sub_ps,
    _mm256_mul_ps,
    _mm256_div_ps,
    _mm256_max_ps,
    _mm256_min_ps,
    _mm256_cvttps_epi32,
    _mm256_add_epi32,
    _mm256_set1_epi32,
    _mm256_slli_epi32,
    _mm256_castsi256_ps
);
activations!(
    "avx512f",
    __m512,
    exp16,
    activation16,
    gt0_select16,
    _mm512_set1_ps,
    _mm512_add_ps,
    _mm512_sub_ps,
    _mm512_mul_ps,
    _mm512_div_ps,
    _mm512_max_ps,
    _mm512_min_ps,
    _mm512_cvttps_epi32,
    _mm512_add_epi32,
    _mm512_set1_epi32,
    _mm512_slli_epi32,
    _mm512_castsi512_ps
);

/// Per lane, `then` where `x > 0`, else `otherwise`.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn gt0_select8(x: __m256, then: __m256, otherwise: __m256) -> __m256 {
    _mm256_blendv_ps(
        otherwise,
        then,
        _mm256_cmp_ps::<_CMP_GT_OQ>(x, _mm256_setzero_ps()),
    )
}

/// Per lane, `then` where `x > 0`, else `otherwise`.
#[target_feature(enable = "avx512f")]
#[inline]
fn gt0_select16(x: __m512, then: __m512, otherwise: __m512) -> __m512 {
    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(x, _mm512_setzero_ps());
    _mm512_mask_blend_ps(positive, otherwise, then)
}
