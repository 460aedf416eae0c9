//! RBF support-vector machines, one per class against the rest, from `linfa-svm`'s SMO solver.
//!
//! Why one-vs-rest by hand: `linfa::composing::MultiClassModel` combines probabilistic
//! (Platt-scaled) machines, and Platt scaling is a second fit per class; the argmax of the raw
//! decision values `Σ αᵢ k(xᵢ, x) − ρ` needs none. The machines are independent, so they are
//! fitted on parallel threads; each computes its own dense N × N kernel (linfa's SVM takes
//! records, not a kernel), which is what the training cap bounds.

use linfa::dataset::DatasetBase;
use linfa::traits::Fit;
use linfa_svm::Svm;
use ndarray::{Array1, ArrayView2};
use serde::Deserialize;

use super::{
    BaselineError, Samples, Standardiser, argmax, bad, par_map, par_rows, require_two_classes,
    select, stratified_subsample,
};

/// Settings of the SVM baseline.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SvmParams {
    /// Box constraint C, the cost of a margin violation (libsvm's and scikit-learn's default, 1).
    pub c: f64,
    /// RBF kernel width.
    pub width: SvmWidth,
    /// SMO stopping tolerance on the KKT gap (libsvm's default, 10⁻³).
    pub tolerance: f64,
    /// Most training rows (a seeded stratified subsample beyond it): SMO's time and the dense
    /// kernel's memory grow as N² per class; 3 000 rows is a 72 MB kernel and seconds per class.
    pub max_train: usize,
}

/// The RBF kernel `exp(−γ‖x − x'‖²)` on standardised features.
#[derive(Clone, Copy, Debug, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SvmWidth {
    /// scikit-learn's `gamma = "scale"`: γ = 1 / (dim · feature variance) = 1 / dim here.
    Scale,
    /// This γ.
    Gamma(f64),
}

impl Default for SvmParams {
    fn default() -> Self {
        SvmParams {
            c: 1.0,
            width: SvmWidth::Scale,
            tolerance: 1e-3,
            max_train: 3000,
        }
    }
}

impl SvmParams {
    pub(super) fn validate(&self) -> Result<(), BaselineError> {
        if !(self.c.is_finite() && self.c > 0.0) {
            return Err(bad(
                "svm.c",
                format!("must be positive and finite, got {}", self.c),
            ));
        }
        if let SvmWidth::Gamma(g) = self.width
            && !(g.is_finite() && g > 0.0)
        {
            return Err(bad("svm.width", format!("gamma must be positive, got {g}")));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(bad("svm.tolerance", "must be positive and finite"));
        }
        if self.max_train < 2 {
            return Err(bad("svm.max_train", "must be at least 2"));
        }
        Ok(())
    }
}

/// One binary machine per class present in the training rows.
pub(super) struct OneVsRest {
    scaler: Standardiser,
    machines: Vec<Option<Svm<f64, bool>>>,
    trained_on: usize,
}

pub(super) fn fit(p: &SvmParams, s: &Samples, seed: u64) -> Result<OneVsRest, BaselineError> {
    let rows = stratified_subsample(s.y, s.classes, p.max_train, seed);
    let (raw, y) = select(s, &rows);
    require_two_classes(&y)?;
    let scaler = Standardiser::fit(raw.view());
    let x = scaler.apply(raw.view());
    let gamma = match p.width {
        SvmWidth::Scale => 1.0 / s.dim as f64,
        SvmWidth::Gamma(g) => g,
    };
    let fitted = par_map(s.classes, |class| {
        if !y.contains(&class) {
            return Ok(None);
        }
        let targets = Array1::from_iter(y.iter().map(|&c| c == class));
        let data = DatasetBase::new(x.view(), targets.view());
        Svm::<f64, bool>::params()
            .pos_neg_weights(p.c, p.c)
            // linfa's Gaussian kernel is exp(−‖d‖²/eps).
            .gaussian_kernel(1.0 / gamma)
            .eps(p.tolerance)
            .fit(&data)
            .map(Some)
            .map_err(|source| BaselineError::Svm { class, source })
    });
    Ok(OneVsRest {
        scaler,
        machines: fitted.into_iter().collect::<Result<_, _>>()?,
        trained_on: rows.len(),
    })
}

impl OneVsRest {
    pub(super) fn trained_on(&self) -> usize {
        self.trained_on
    }

    pub(super) fn predict(&self, x: ArrayView2<f64>) -> Vec<usize> {
        let q = self.scaler.apply(x);
        let out: Result<_, std::convert::Infallible> = par_rows(q.view(), 64, |block| {
            Ok(block
                .rows()
                .into_iter()
                .map(|row| {
                    argmax(self.machines.iter().map(|m| match m {
                        Some(m) => m.weighted_sum(&row) - m.rho,
                        None => f64::NEG_INFINITY,
                    }))
                })
                .collect())
        });
        match out {
            Ok(v) => v,
            Err(never) => match never {},
        }
    }
}
