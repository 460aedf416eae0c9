//! Gaussian-process classification as one-vs-rest regression, from egobox-gp's kriging.
//!
//! egobox-gp regresses one output, so each class present gets a GP fitted to its 0/1 indicator
//! and a row goes to the class with the largest predicted mean (the GP's posterior mean is the
//! kernel-smoothed indicator, a score comparable across classes). Constant mean and
//! squared-exponential correlation `exp(−½ Σⱼ θⱼ² dⱼ²)` on standardised inputs: the paper names no
//! kernel, and this is egobox's kriging default.
//!
//! **Hyperparameters.** egobox tunes θ by maximising the likelihood with COBYLA, one Cholesky
//! factorisation of the N × N correlation per evaluation and at least ten evaluations per tuned
//! dimension: with 100 inputs, 11 classes and N = 1 000 that is thousands of factorisations. The
//! default is a fixed isotropic θ from the "scale" heuristic the SVM uses (θ² = 2/dim, so the
//! correlation is `exp(−‖d‖²/dim)`), which costs one factorisation per class. egobox's KPLS
//! option (`theta: {kpls: m}`: inputs projected on m partial-least-squares directions, m scales
//! tuned) is offered for comparison; it is tuned from one start (egobox's `n_start = 1` draws
//! its second start from the OS's entropy, and more starts run on rayon's threads).
//!
//! **Nugget.** egobox's default (100 machine epsilons) makes the mean interpolate the training
//! labels, and a driver's labels are noisy; a nugget of 10⁻² (a noise-to-signal variance ratio
//! on the normalised indicator) smooths them.
//!
//! **Memory and time.** egobox keeps all N(N−1)/2 pairwise difference vectors while fitting
//! (N = 1 000, dim = 100: 400 MB, twice that while squaring them) and forms the n × N × dim
//! differences to predict n rows, so predictions go in blocks of 16 rows.

use egobox_gp::correlation_models::SquaredExponentialCorr;
use egobox_gp::mean_models::ConstantMean;
use egobox_gp::{GaussianProcess, ThetaTuning};
use linfa::dataset::DatasetBase;
use linfa::traits::Fit;
use ndarray::{Array1, ArrayView2, array};
use serde::Deserialize;

use super::{
    BaselineError, Samples, Standardiser, argmax, bad, par_map, par_rows, require_two_classes,
    select, stratified_subsample,
};

/// Settings of the GP baseline.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GpParams {
    /// How θ, the inverse length scale, is set.
    pub theta: GpTheta,
    /// Added to the correlation matrix's diagonal: the labels' noise relative to their variance.
    pub nugget: f64,
    /// Most training rows (a seeded stratified subsample beyond it): exact GP is O(N³) in time
    /// and O(N² · dim) in egobox's memory.
    pub max_train: usize,
}

/// The squared-exponential correlation's inverse length scale θ.
#[derive(Clone, Copy, Debug, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum GpTheta {
    /// Isotropic, θ = √(2/dim): the SVM's `gamma = "scale"` on standardised inputs.
    Scale,
    /// Isotropic, this θ.
    Fixed(f64),
    /// egobox's KPLS: this many PLS directions, their θ tuned by maximum likelihood.
    Kpls(usize),
}

impl Default for GpParams {
    fn default() -> Self {
        GpParams {
            theta: GpTheta::Scale,
            nugget: 1e-2,
            max_train: 1000,
        }
    }
}

impl GpParams {
    pub(super) fn validate(&self) -> Result<(), BaselineError> {
        match self.theta {
            GpTheta::Fixed(t) if !(t.is_finite() && t > 0.0) => {
                return Err(bad("gp.theta", format!("must be positive, got {t}")));
            }
            GpTheta::Kpls(0) => return Err(bad("gp.theta", "KPLS needs at least 1 direction")),
            _ => {}
        }
        if !(self.nugget.is_finite() && self.nugget > 0.0) {
            return Err(bad("gp.nugget", "must be positive and finite"));
        }
        if self.max_train < 2 {
            return Err(bad("gp.max_train", "must be at least 2"));
        }
        Ok(())
    }
}

type Kriging = GaussianProcess<f64, ConstantMean, SquaredExponentialCorr>;

/// One GP per class present in the training rows.
pub(super) struct OneVsRest {
    scaler: Standardiser,
    processes: Vec<Option<Kriging>>,
    trained_on: usize,
}

pub(super) fn fit(p: &GpParams, s: &Samples, seed: u64) -> Result<OneVsRest, BaselineError> {
    if let GpTheta::Kpls(m) = p.theta
        && m > s.dim
    {
        return Err(bad(
            "gp.theta",
            format!("{m} KPLS directions for {} inputs", s.dim),
        ));
    }
    let rows = stratified_subsample(s.y, s.classes, p.max_train, seed);
    let (raw, y) = select(s, &rows);
    require_two_classes(&y)?;
    let scaler = Standardiser::fit(raw.view());
    let x = scaler.apply(raw.view());
    let params = Kriging::params(ConstantMean(), SquaredExponentialCorr()).nugget(p.nugget);
    let params = match p.theta {
        GpTheta::Scale => {
            params.theta_tuning(ThetaTuning::Fixed(array![(2.0 / s.dim as f64).sqrt()]))
        }
        GpTheta::Fixed(t) => params.theta_tuning(ThetaTuning::Fixed(array![t])),
        GpTheta::Kpls(m) => params.kpls_dim(Some(m)).n_start(0),
    };
    let fitted = par_map(s.classes, |class| {
        if !y.contains(&class) {
            return Ok(None);
        }
        let indicator = Array1::from_iter(y.iter().map(|&c| f64::from(u8::from(c == class))));
        params
            .clone()
            .fit(&DatasetBase::new(x.view(), indicator.view()))
            .map(Some)
            .map_err(|source| BaselineError::Gp { class, source })
    });
    Ok(OneVsRest {
        scaler,
        processes: fitted.into_iter().collect::<Result<_, _>>()?,
        trained_on: rows.len(),
    })
}

impl OneVsRest {
    pub(super) fn trained_on(&self) -> usize {
        self.trained_on
    }

    pub(super) fn predict(&self, x: ArrayView2<f64>) -> Result<Vec<usize>, BaselineError> {
        let q = self.scaler.apply(x);
        par_rows(q.view(), 16, |block| {
            let mut scores = vec![vec![f64::NEG_INFINITY; self.processes.len()]; block.nrows()];
            for (class, gp) in self.processes.iter().enumerate() {
                let Some(gp) = gp else { continue };
                let mean = gp
                    .predict(&block)
                    .map_err(|source| BaselineError::Gp { class, source })?;
                for (row, m) in scores.iter_mut().zip(mean) {
                    row[class] = m;
                }
            }
            Ok(scores.into_iter().map(argmax).collect())
        })
    }
}
