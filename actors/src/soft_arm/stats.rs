//! The spread statistics the paper's tables report: percentiles with linear interpolation
//! (numpy's default, which the paper's Python tooling would have used), the interquartile range
//! `[25th 75th]` as the tables print it.

/// The 25th, 50th and 75th percentiles of a set of values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spread {
    /// 25th percentile.
    pub p25: f64,
    /// Median.
    pub p50: f64,
    /// 75th percentile.
    pub p75: f64,
}

impl Spread {
    /// The spread of `values` (non-finite values are left out; all NaN if none is finite).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        Self {
            p25: percentile(&v, 25.0),
            p50: percentile(&v, 50.0),
            p75: percentile(&v, 75.0),
        }
    }

    /// `[p25 p75]` with one decimal, as the paper's tables print an IQR.
    pub fn iqr(&self) -> String {
        format!("[{:.1} {:.1}]", self.p25, self.p75)
    }
}

/// The `q`-th percentile (0–100) of `sorted` values by linear interpolation between the two
/// nearest ranks; NaN for no values.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let rank = (q / 100.0).clamp(0.0, 1.0) * (n - 1) as f64;
            let (lo, frac) = (rank.floor() as usize, rank.fract());
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + frac * (sorted[hi] - sorted[lo])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_as_numpy_does() {
        // numpy.percentile([1, 2, 3, 4], [25, 50, 75]) = [1.75, 2.5, 3.25].
        let s = Spread::of([4.0, 1.0, 3.0, 2.0, f64::NAN]);
        assert_eq!((s.p25, s.p50, s.p75), (1.75, 2.5, 3.25));
        assert_eq!(s.iqr(), "[1.8 3.2]");
        assert!(Spread::of([]).p50.is_nan());
        assert_eq!(percentile(&[7.0], 90.0), 7.0);
    }
}
