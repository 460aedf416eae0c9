//! The AVX-512 and AVX2 kernels of [`Dense`](super::Dense) for layers of 16, 32 or 64 outputs.
//!
//! A block of `R` rows is computed at once: for each input, the layer's `V` weight vectors
//! (16 outputs each, 8 for AVX2) are loaded once and multiply–added into the `R × V`
//! accumulators, which stay in registers (20 of AVX-512's 32 for 64 outputs × 4 rows). Compared with one row at a time,
//! that is a quarter of the weight loads, and `R × V` independent chains hide the latency of
//! the multiply–add. Written with intrinsics because the compiler's auto-vectoriser, given the
//! same loop over arrays, spilled the accumulators.
//!
//! Every output is the same chain of fused multiply–adds as in the portable code (the bias,
//! then each input in order), and the ELU is the same operations in the same order, so the
//! result is the same bits as on a machine without AVX-512.

#![allow(unsafe_code)]

use std::arch::x86_64::*;

/// `out[r] = act(x[r] · W + bias_r)` for rows `r0..r0 + R` of a layer with `16·V` outputs
/// and `input` inputs; `wt` is `[input][16·V]`; the bias of row r is `row_bias[r]` if given.
///
/// # Safety
///
/// The CPU must have AVX-512F. The slices are checked (the function panics if one is short).
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn block<const V: usize, const R: usize>(
    wt: &[f32],
    input: usize,
    bias: &[f32],
    row_bias: Option<&[f32]>,
    x: &[f32],
    stride_in: usize,
    r0: usize,
    out: &mut [f32],
    act: bool,
) {
    let n = 16 * V;
    assert!(wt.len() >= input * n && bias.len() >= n);
    assert!(R == 0 || x.len() >= (r0 + R - 1) * stride_in + input);
    assert!(out.len() >= (r0 + R) * n);
    if let Some(b) = row_bias {
        assert!(b.len() >= (r0 + R) * n);
    }
    // SAFETY: every pointer below stays inside the slices checked above, and the CPU has
    // AVX-512F (the caller's promise).
    unsafe {
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        for (q, a) in acc.iter_mut().enumerate() {
            let b = match row_bias {
                Some(b) => b.as_ptr().add((r0 + q) * n),
                None => bias.as_ptr(),
            };
            for (v, lane) in a.iter_mut().enumerate() {
                *lane = _mm512_loadu_ps(b.add(16 * v));
            }
        }
        let w = wt.as_ptr();
        let xp = x.as_ptr();
        for i in 0..input {
            let mut wv = [_mm512_setzero_ps(); V];
            for (v, lane) in wv.iter_mut().enumerate() {
                *lane = _mm512_loadu_ps(w.add(i * n + 16 * v));
            }
            for (q, a) in acc.iter_mut().enumerate() {
                let xq = _mm512_set1_ps(*xp.add((r0 + q) * stride_in + i));
                for (lane, wl) in a.iter_mut().zip(&wv) {
                    *lane = _mm512_fmadd_ps(xq, *wl, *lane);
                }
            }
        }
        let o = out.as_mut_ptr();
        for (q, a) in acc.iter().enumerate() {
            for (v, lane) in a.iter().enumerate() {
                let s = if act { elu(*lane) } else { *lane };
                _mm512_storeu_ps(o.add((r0 + q) * n + 16 * v), s);
            }
        }
    }
}

/// As [`block`], on AVX2's 8-lane registers (`8·V` outputs).
///
/// # Safety
///
/// The CPU must have AVX2 and FMA. The slices are checked (the function panics if one is short).
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn block_avx2<const V: usize, const R: usize>(
    wt: &[f32],
    input: usize,
    bias: &[f32],
    row_bias: Option<&[f32]>,
    x: &[f32],
    stride_in: usize,
    r0: usize,
    out: &mut [f32],
    act: bool,
) {
    let n = 8 * V;
    assert!(wt.len() >= input * n && bias.len() >= n);
    assert!(R == 0 || x.len() >= (r0 + R - 1) * stride_in + input);
    assert!(out.len() >= (r0 + R) * n);
    if let Some(b) = row_bias {
        assert!(b.len() >= (r0 + R) * n);
    }
    // SAFETY: as in `block`; the CPU has AVX2 and FMA (the caller's promise).
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); V]; R];
        for (q, a) in acc.iter_mut().enumerate() {
            let b = match row_bias {
                Some(b) => b.as_ptr().add((r0 + q) * n),
                None => bias.as_ptr(),
            };
            for (v, lane) in a.iter_mut().enumerate() {
                *lane = _mm256_loadu_ps(b.add(8 * v));
            }
        }
        let w = wt.as_ptr();
        let xp = x.as_ptr();
        for i in 0..input {
            let mut wv = [_mm256_setzero_ps(); V];
            for (v, lane) in wv.iter_mut().enumerate() {
                *lane = _mm256_loadu_ps(w.add(i * n + 8 * v));
            }
            for (q, a) in acc.iter_mut().enumerate() {
                let xq = _mm256_set1_ps(*xp.add((r0 + q) * stride_in + i));
                for (lane, wl) in a.iter_mut().zip(&wv) {
                    *lane = _mm256_fmadd_ps(xq, *wl, *lane);
                }
            }
        }
        let o = out.as_mut_ptr();
        for (q, a) in acc.iter().enumerate() {
            for (v, lane) in a.iter().enumerate() {
                let s = if act { elu8(*lane) } else { *lane };
                _mm256_storeu_ps(o.add((r0 + q) * n + 8 * v), s);
            }
        }
    }
}

/// [`super::elu`] on 8 lanes, the same operations in the same order.
#[target_feature(enable = "avx2,fma")]
fn elu8(x: __m256) -> __m256 {
    const ROUND: f32 = 12_582_912.0;
    let c = |v: f32| _mm256_set1_ps(v);
    let xc = _mm256_max_ps(x, c(-30.0));
    let y = _mm256_mul_ps(xc, c(std::f32::consts::LOG2_E));
    let n = _mm256_sub_ps(_mm256_add_ps(y, c(ROUND)), c(ROUND));
    let f = _mm256_sub_ps(y, n);
    let mut p = _mm256_add_ps(c(0.001_333_355), _mm256_mul_ps(f, c(0.000_154_035_3)));
    p = _mm256_add_ps(c(0.009_618_129), _mm256_mul_ps(f, p));
    p = _mm256_add_ps(c(0.055_504_11), _mm256_mul_ps(f, p));
    p = _mm256_add_ps(c(0.240_226_5), _mm256_mul_ps(f, p));
    p = _mm256_add_ps(c(std::f32::consts::LN_2), _mm256_mul_ps(f, p));
    p = _mm256_add_ps(c(1.0), _mm256_mul_ps(f, p));
    let bits = _mm256_slli_epi32::<23>(_mm256_add_epi32(
        _mm256_cvttps_epi32(n),
        _mm256_set1_epi32(127),
    ));
    let e = _mm256_sub_ps(_mm256_mul_ps(p, _mm256_castsi256_ps(bits)), c(1.0));
    let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(x, _mm256_setzero_ps());
    _mm256_blendv_ps(e, x, positive)
}

/// [`super::elu`] on 16 lanes: the same operations in the same order (no fused steps), so the
/// same bits.
#[target_feature(enable = "avx512f")]
fn elu(x: __m512) -> __m512 {
    const ROUND: f32 = 12_582_912.0;
    let c = |v: f32| _mm512_set1_ps(v);
    let xc = _mm512_max_ps(x, c(-30.0));
    let y = _mm512_mul_ps(xc, c(std::f32::consts::LOG2_E));
    let n = _mm512_sub_ps(_mm512_add_ps(y, c(ROUND)), c(ROUND));
    let f = _mm512_sub_ps(y, n);
    // Horner from the inside out, as the scalar code nests it.
    let mut p = _mm512_add_ps(c(0.001_333_355), _mm512_mul_ps(f, c(0.000_154_035_3)));
    p = _mm512_add_ps(c(0.009_618_129), _mm512_mul_ps(f, p));
    p = _mm512_add_ps(c(0.055_504_11), _mm512_mul_ps(f, p));
    p = _mm512_add_ps(c(0.240_226_5), _mm512_mul_ps(f, p));
    p = _mm512_add_ps(c(std::f32::consts::LN_2), _mm512_mul_ps(f, p));
    p = _mm512_add_ps(c(1.0), _mm512_mul_ps(f, p));
    let bits = _mm512_slli_epi32::<23>(_mm512_add_epi32(
        _mm512_cvttps_epi32(n),
        _mm512_set1_epi32(127),
    ));
    let e = _mm512_sub_ps(_mm512_mul_ps(p, _mm512_castsi512_ps(bits)), c(1.0));
    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(x, _mm512_setzero_ps());
    _mm512_mask_blend_ps(positive, e, x)
}
