//! Pierson–Moskowitz wave noise, the paper's injected measurement noise (eq. 3).
//!
//! The sea elevation is a sum of `W` waves `ζ(t) = Σ A_j sin(ω_j t − k_j x + ε_j)` with
//! amplitudes from the fully developed sea spectrum
//! `S(ω) = α g² ω⁻⁵ exp(−β (ω₀/ω)⁴)`, `ω₀ = g / U` (U: wind speed at 19.5 m), α = 8.1·10⁻³,
//! β = 0.74, deep-water wave numbers `k_j = ω_j² / g`, and phases `ε_j` uniform in [0, 2π).
//! Frequencies are the midpoints of `W` equal bands over [0.5 ω₀, 5 ω₀], which hold all but
//! ~0.1 % of the spectrum's energy; `A_j = √(2 S(ω_j) Δω)`, so the variance of ζ over time is
//! `Σ A_j² / 2 ≈ ∫ S(ω) dω = α g² / (4 β ω₀⁴)`.
//!
//! The camera adds `n = w ζ` per axis (`w` ∈ {0, 0.035, 0.05}), each axis with its own phases.

use rand::RngExt;

/// Gravity, m/s².
pub const G: f64 = 9.81;
/// Phillips' constant.
pub const ALPHA: f64 = 8.1e-3;
/// Pierson–Moskowitz shape constant.
pub const BETA: f64 = 0.74;

/// The spectral density at `omega` for wind speed `wind` (m/s).
pub fn spectrum(omega: f64, wind: f64) -> f64 {
    if omega <= 0.0 {
        return 0.0;
    }
    let w0 = G / wind;
    ALPHA * G * G * omega.powi(-5) * (-BETA * (w0 / omega).powi(4)).exp()
}

/// `∫₀^∞ S(ω) dω`, the elevation variance of the sea state.
pub fn spectrum_integral(wind: f64) -> f64 {
    let w0 = G / wind;
    ALPHA * G * G / (4.0 * BETA * w0.powi(4))
}

/// One realisation of the wave sum.
#[derive(Clone, Debug)]
pub struct WaveNoise {
    /// `(A_j, ω_j, k_j, ε_j)`.
    waves: Vec<(f64, f64, f64, f64)>,
}

impl WaveNoise {
    /// `count` waves for wind speed `wind`, phases drawn from `rng`.
    pub fn new(wind: f64, count: usize, rng: &mut impl rand::Rng) -> Self {
        let w0 = G / wind;
        let (lo, hi) = (0.5 * w0, 5.0 * w0);
        let dw = (hi - lo) / count as f64;
        let waves = (0..count)
            .map(|j| {
                let omega = lo + (j as f64 + 0.5) * dw;
                let amplitude = (2.0 * spectrum(omega, wind) * dw).sqrt();
                let phase = rng.random::<f64>() * std::f64::consts::TAU;
                (amplitude, omega, omega * omega / G, phase)
            })
            .collect();
        Self { waves }
    }

    /// ζ at time `t` (s) and location `x` (m).
    pub fn elevation(&self, t: f64, x: f64) -> f64 {
        self.waves
            .iter()
            .map(|(a, w, k, e)| a * (w * t - k * x + e).sin())
            .sum()
    }

    /// `Σ A_j² / 2`: the variance of ζ over time for this discretisation.
    pub fn variance(&self) -> f64 {
        self.waves.iter().map(|(a, ..)| a * a / 2.0).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sample_variance_matches_the_spectrum_integral() {
        let wind = 8.0;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let expected = spectrum_integral(wind);
        let mut means = Vec::new();
        for _ in 0..8 {
            let noise = WaveNoise::new(wind, 48, &mut rng);
            assert!(
                (noise.variance() / expected - 1.0).abs() < 0.02,
                "discretised energy"
            );
            // Time average of ζ² over 2000 s sampled at 10 Hz.
            let n = 20_000;
            let (mut sum, mut sq) = (0.0, 0.0);
            for i in 0..n {
                let z = noise.elevation(i as f64 * 0.1, 0.0);
                sum += z;
                sq += z * z;
            }
            let mean = sum / n as f64;
            means.push(sq / n as f64 - mean * mean);
        }
        let sample = means.iter().sum::<f64>() / means.len() as f64;
        assert!(
            (sample / expected - 1.0).abs() < 0.1,
            "sample variance {sample} vs ∫S = {expected}"
        );
    }

    #[test]
    fn spectrum_peaks_where_theory_says() {
        let wind = 8.0;
        let w0 = G / wind;
        let peak = w0 * (4.0 * BETA / 5.0_f64).powf(0.25);
        let s = |w| spectrum(w, wind);
        assert!(s(peak) > s(peak * 0.95) && s(peak) > s(peak * 1.05));
    }
}
