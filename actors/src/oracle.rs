//! Test inputs for the bit-for-bit oracles: the tests that keep the hand-written linear algebra
//! nalgebra replaced and check the nalgebra code computes its bits, on draws that reach the
//! edge cases (exact zeros of both signs, ones) as well as the general ones.

use std::borrow::Borrow;

use rand::RngExt;

/// Mostly uniform in `±scale`, with exact zeros of both signs and ones mixed in.
pub fn draw(rng: &mut impl rand::Rng, scale: f64) -> f64 {
    match rng.random_range(0..10) {
        0 => 0.0,
        1 => -0.0,
        2 => 1.0,
        _ => scale * (2.0 * rng.random::<f64>() - 1.0),
    }
}

/// The values' bits, to compare with `assert_eq!` (which would call `0.0 == -0.0` equal).
pub fn bits<B: Borrow<f64>>(values: impl IntoIterator<Item = B>) -> Vec<u64> {
    values.into_iter().map(|v| v.borrow().to_bits()).collect()
}
