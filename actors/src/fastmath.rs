//! A fast `exp` for the networks' activations (ELU, sigmoid, tanh), shared by the systems'
//! inference code.

/// `eˣ` to ~2·10⁻⁷ relative error, for `x` clamped to [−87, 88]: `2^(x·log₂e)` split into an
/// integer power, built in the exponent bits, and a degree-6 polynomial for the fraction.
/// Branch-free, and without a float-to-int cast (which is saturating and stays scalar), so that
/// loops over it vectorise. The SIMD kernels (`continuum/mlp_simd.rs`) repeat these operations
/// in this order and get the same bits.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5·2²³: adding and subtracting it rounds to an integer
    let y = x.clamp(-87.0, 88.0) * std::f32::consts::LOG2_E;
    let rounded = y + ROUND;
    let n = rounded - ROUND;
    let f = y - n;
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5
                + f * (0.055_504_11
                    + f * (0.009_618_129 + f * (0.001_333_355 + f * 0.000_154_035_3)))));
    // The integer n sits in the low mantissa bits of `rounded`.
    let n_int = rounded.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
    p * f32::from_bits((n_int.wrapping_add(127) << 23) as u32)
}

#[cfg(test)]
mod tests {
    #[test]
    fn exp_is_accurate_over_its_range() {
        for i in -870..=880 {
            let x = i as f32 * 0.1;
            let (got, want) = (super::exp(x), x.exp());
            // f32 rounding of x·log₂e alone costs |x|·6·10⁻⁸ relative.
            let tolerance = 1e-6 + 1e-7 * x.abs();
            assert!(
                ((got - want) / want).abs() < tolerance,
                "{x}: {got} vs {want}"
            );
        }
    }
}
