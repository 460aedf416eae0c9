//! The paper's five classical baselines (its tables' KNN, SVM, decision tree, AdaBoost and
//! Gaussian-process rows): classifiers from a decimated LIDAR scan to the driver's steering
//! class, built on maintained crates (the linfa family, all 0.8.1, and egobox-gp 0.37) rather
//! than written here. This module adapts them to one interface ([`fit`] → [`Classifier`]),
//! validates what reaches them, and makes the choices the paper leaves open.
//!
//! **Inputs.** Rows of about 100 ranges in metres (0–10), 2 000–15 000 training rows, 11
//! classes (class 5 is straight ahead; neighbouring classes are neighbouring steering levels).
//! Every value is checked finite and every label below `classes` before a crate sees it (the
//! crates assert or panic on such input rather than return an error). The distance and kernel
//! methods (KNN, SVM, GP) standardise each feature by the mean and spread of the rows they train
//! on, stored in the classifier and applied again at prediction; a constant feature (a beam that
//! never sees a wall) keeps spread 1. The trees need no scaling: their splits are invariant to it.
//!
//! **Choices**, one per method (file), each with its reason:
//! - [KNN](knn): `linfa-nn`'s `LinearSearch`, not its k-d tree: at ~100 dimensions a k-d tree's
//!   pruning fails (the distance to a splitting plane is tiny next to the distance to the nearest
//!   neighbour) and it visits nearly every leaf with more overhead than a scan; a scan is also
//!   exact and needs no build. `k = 5`, majority vote, a tie going to the class of the nearest
//!   tied neighbour.
//! - [SVM](svm): `linfa-svm`'s SMO is binary, so one-vs-rest, argmax of the decision values
//!   (done here rather than with `linfa::composing::MultiClassModel`, which needs Platt-scaled
//!   probabilities and so a second fit per class). RBF kernel, `C = 1`, width by scikit-learn's
//!   `"scale"` heuristic (γ = 1 / (dim · variance) = 1 / dim on standardised features), solver
//!   tolerance 10⁻³ (libsvm's; linfa's 10⁻⁷ default costs many more iterations for the same
//!   predictions). SMO and its dense kernel are O(N²) per class, so at most 3 000 rows, a seeded
//!   stratified subsample.
//! - [Decision tree](tree): `linfa-trees`' CART, Gini impurity, depth at most 10, each row weighed
//!   `1 + 0.01·uᵢ` (a fixed hash) so that exact ties in class counts, which linfa-trees breaks in
//!   random `HashMap` order, cannot occur.
//! - [AdaBoost](tree): `linfa-ensemble`'s, which implements multi-class SAMME (a round's weight is
//!   `ln((1 − err)/err) + ln(K − 1)`), fitting each round's tree on a weighted bootstrap resample;
//!   50 rounds of depth-3 trees, learning rate 1. The weighted vote is taken here (the crate's
//!   breaks ties in hash-map order).
//! - [Gaussian process](gp): egobox-gp is a regressor, so one GP per class on a 0/1 indicator,
//!   argmax of the predicted means. Constant mean, squared-exponential correlation. With 100
//!   inputs, per-dimension length scales fitted by maximum likelihood cost a Cholesky factorisation
//!   per COBYLA step per dimension per class; the default is instead one isotropic inverse length
//!   scale from the same "scale" heuristic as the SVM (θ² = 2 / dim, so that
//!   `exp(−θ²‖d‖²/2) = exp(−‖d‖²/dim)`), with a nugget of 10⁻² for the label noise (egobox's
//!   default nugget interpolates the training labels). egobox's KPLS option (a few PLS directions
//!   with fitted scales, single start) is available as `theta: {kpls: N}`. Exact GP is O(N³) in time
//!   and egobox keeps all N²/2 pairwise difference vectors (N² · dim · 4 bytes), so at most 1 000
//!   rows, stratified.
//!
//! **Cost** (release build, this project's 2-core machine, a synthetic 100-feature, 11-class set
//! of 10 000 rows; fit, then predicting 10 000 rows): KNN 0.02 s + 10.8 s; SVM (3 000 rows)
//! 7.5 s + 4.6 s; tree 1.3 s + 0.01 s; AdaBoost 6.6 s + 0.02 s; GP (1 000 rows) 13 s + 12 s. A GP
//! on 1 500 rows took 33 s + 28 s, over the minute a method may spend per data set; KPLS with 3
//! directions took 119 s to fit and scored lower than the fixed isotropic θ.
//!
//! **Determinism.** Every subsample and every random draw inside a crate comes from `seed`
//! (ChaCha8 here, Xoshiro256++ for linfa-ensemble's rand-0.8 generator). Work is spread over
//! threads only where each piece is independent (one binary machine or one GP per class, one
//! block of rows to predict), and results are gathered in order, so the thread count never
//! changes a prediction. linfa-trees resolved exact ties between equal-impurity splits in
//! `HashMap` order; the workspace builds a patched copy that does not (see [`tree`]).

mod gp;
mod knn;
mod svm;
mod tree;

#[cfg(test)]
mod tests;

use ndarray::{Array1, Array2, ArrayView2, Axis};
use serde::Deserialize;

pub use gp::{GpParams, GpTheta};
pub use knn::KnnParams;
pub use svm::{SvmParams, SvmWidth};
pub use tree::{AdaBoostParams, TreeParams};

/// One of the paper's five classical baselines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// k nearest neighbours, majority vote.
    Knn,
    /// RBF support-vector machines, one against the rest.
    Svm,
    /// A CART decision tree.
    DecisionTree,
    /// SAMME AdaBoost over shallow trees.
    AdaBoost,
    /// Gaussian-process regression on class indicators, one against the rest.
    GaussianProcess,
}

impl Method {
    /// All five, in the paper's table order.
    pub const ALL: [Method; 5] = [
        Method::Knn,
        Method::Svm,
        Method::DecisionTree,
        Method::AdaBoost,
        Method::GaussianProcess,
    ];

    /// The name the paper's tables give it.
    pub fn label(self) -> &'static str {
        match self {
            Method::Knn => "KNN",
            Method::Svm => "SVM",
            Method::DecisionTree => "Decision Tree",
            Method::AdaBoost => "AdaBoost",
            Method::GaussianProcess => "Gaussian Process",
        }
    }
}

/// The five methods' settings; every field has the default the module docs justify.
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineParams {
    /// k nearest neighbours.
    pub knn: KnnParams,
    /// Support-vector machines.
    pub svm: SvmParams,
    /// The decision tree.
    pub tree: TreeParams,
    /// AdaBoost.
    pub adaboost: AdaBoostParams,
    /// The Gaussian process.
    pub gp: GpParams,
}

impl BaselineParams {
    /// Checks every method's settings (not only the one a fit uses, so a bad file fails early).
    pub fn validate(&self) -> Result<(), BaselineError> {
        self.knn.validate()?;
        self.svm.validate()?;
        self.tree.validate()?;
        self.adaboost.validate()?;
        self.gp.validate()
    }
}

/// A labelled set: `x` row-major, `n × dim`, `y[i]` the class of row `i`.
#[derive(Clone, Copy, Debug)]
pub struct Samples<'a> {
    /// Features, row-major.
    pub x: &'a [f32],
    /// Features per row.
    pub dim: usize,
    /// The class of each row.
    pub y: &'a [usize],
    /// How many classes there are (labels are `0..classes`).
    pub classes: usize,
}

impl Samples<'_> {
    /// Rows in the set.
    pub fn len(&self) -> usize {
        self.y.len()
    }

    /// Whether the set has no rows.
    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }
}

/// Why a baseline could not be fitted or asked.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// A setting out of its range.
    #[error("invalid parameter `{field}`: {reason}")]
    Param {
        /// The setting, as spelled in the parameter file (`svm.c`).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// No training rows.
    #[error("the training set is empty")]
    Empty,
    /// Rows of zero features.
    #[error("rows must have at least one feature")]
    ZeroDim,
    /// Fewer than two classes declared.
    #[error("a classifier needs at least 2 classes, got {0}")]
    TooFewClasses(usize),
    /// The feature slice is not a whole number of rows.
    #[error("{len} values are not a whole number of {dim}-feature rows")]
    Ragged {
        /// Values given.
        len: usize,
        /// Features per row.
        dim: usize,
    },
    /// Labels and rows disagree in number.
    #[error("{rows} rows but {labels} labels")]
    LabelCount {
        /// Rows in `x`.
        rows: usize,
        /// Entries in `y`.
        labels: usize,
    },
    /// Rows of another width than the classifier was trained on.
    #[error("the classifier was trained on {expected}-feature rows, got {got}")]
    WrongDim {
        /// Features per training row.
        expected: usize,
        /// Features per row given.
        got: usize,
    },
    /// A NaN or infinite feature.
    #[error("non-finite value {value} at row {row}, feature {feature}")]
    NonFinite {
        /// Its row.
        row: usize,
        /// Its column.
        feature: usize,
        /// The value.
        value: f32,
    },
    /// A label not below the class count.
    #[error("label {label} at row {row} is not below the class count {classes}")]
    Label {
        /// Its row.
        row: usize,
        /// The label.
        label: usize,
        /// The class count.
        classes: usize,
    },
    /// Every training row (after any cap) has the same class.
    #[error("every training row has class {0}; a classifier needs two classes present")]
    OneClass(usize),
    /// linfa-nn refused to build its index.
    #[error("building the KNN index failed")]
    NnBuild(#[source] linfa_nn::BuildError),
    /// linfa-nn refused a query.
    #[error("a KNN query failed")]
    NnQuery(#[source] linfa_nn::NnError),
    /// linfa-svm failed on one class's machine.
    #[error("fitting the SVM of class {class} against the rest failed")]
    Svm {
        /// The positive class.
        class: usize,
        /// linfa-svm's error.
        #[source]
        source: linfa_svm::SvmError,
    },
    /// linfa-trees or linfa-ensemble failed.
    #[error("fitting the {method:?} failed")]
    Linfa {
        /// Which of the two.
        method: Method,
        /// linfa's error.
        #[source]
        source: linfa::Error,
    },
    /// egobox-gp failed on one class's process.
    #[error("the Gaussian process of class {class} against the rest failed")]
    Gp {
        /// The positive class.
        class: usize,
        /// egobox's error.
        #[source]
        source: egobox_gp::GpError,
    },
}

/// Fits `method` to `train`; `seed` fixes every subsample and random draw.
pub fn fit(
    method: Method,
    params: &BaselineParams,
    train: &Samples,
    seed: u64,
) -> Result<Classifier, BaselineError> {
    params.validate()?;
    check_samples(train)?;
    let model = match method {
        Method::Knn => Model::Knn(knn::fit(&params.knn, train)?),
        Method::Svm => Model::Svm(svm::fit(&params.svm, train, seed)?),
        Method::DecisionTree => Model::Tree(tree::fit_tree(&params.tree, train)?),
        Method::AdaBoost => Model::AdaBoost(tree::fit_adaboost(&params.adaboost, train, seed)?),
        Method::GaussianProcess => Model::Gp(gp::fit(&params.gp, train, seed)?),
    };
    let trained_on = match &model {
        Model::Knn(m) => m.trained_on(),
        Model::Svm(m) => m.trained_on(),
        Model::Tree(_) | Model::AdaBoost(_) => train.len(),
        Model::Gp(m) => m.trained_on(),
    };
    Ok(Classifier {
        method,
        dim: train.dim,
        trained_on,
        model,
    })
}

/// A fitted baseline.
pub struct Classifier {
    method: Method,
    dim: usize,
    trained_on: usize,
    model: Model,
}

enum Model {
    Knn(knn::Knn),
    Svm(svm::OneVsRest),
    Tree(tree::Tree),
    AdaBoost(tree::Boosted),
    Gp(gp::OneVsRest),
}

impl std::fmt::Debug for Classifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Classifier")
            .field("method", &self.method)
            .field("dim", &self.dim)
            .field("trained_on", &self.trained_on)
            .finish_non_exhaustive()
    }
}

impl Classifier {
    /// The method fitted.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Training rows actually used, after any cap.
    pub fn trained_on(&self) -> usize {
        self.trained_on
    }

    /// Features per row it expects.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// A class for each row of `x` (row-major, `dim` features a row).
    pub fn predict(&self, x: &[f32], dim: usize) -> Result<Vec<usize>, BaselineError> {
        if dim != self.dim {
            return Err(BaselineError::WrongDim {
                expected: self.dim,
                got: dim,
            });
        }
        let rows = check_rows(x, dim)?;
        if rows.nrows() == 0 {
            return Ok(Vec::new());
        }
        match &self.model {
            Model::Knn(m) => m.predict(rows.view()),
            Model::Svm(m) => Ok(m.predict(rows.view())),
            Model::Tree(m) => Ok(m.predict(&rows)),
            Model::AdaBoost(m) => Ok(m.predict(&rows)),
            Model::Gp(m) => m.predict(rows.view()),
        }
    }
}

/// Checks shape, finiteness and labels, the errors the crates would panic on.
fn check_samples(s: &Samples) -> Result<(), BaselineError> {
    if s.classes < 2 {
        return Err(BaselineError::TooFewClasses(s.classes));
    }
    if s.dim == 0 {
        return Err(BaselineError::ZeroDim);
    }
    if !s.x.len().is_multiple_of(s.dim) {
        return Err(BaselineError::Ragged {
            len: s.x.len(),
            dim: s.dim,
        });
    }
    let rows = s.x.len() / s.dim;
    if rows != s.y.len() {
        return Err(BaselineError::LabelCount {
            rows,
            labels: s.y.len(),
        });
    }
    if rows == 0 {
        return Err(BaselineError::Empty);
    }
    check_finite(s.x, s.dim)?;
    if let Some((row, &label)) = s.y.iter().enumerate().find(|(_, l)| **l >= s.classes) {
        return Err(BaselineError::Label {
            row,
            label,
            classes: s.classes,
        });
    }
    Ok(())
}

fn check_finite(x: &[f32], dim: usize) -> Result<(), BaselineError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(BaselineError::NonFinite {
            row: i / dim,
            feature: i % dim,
            value: x[i],
        }),
        None => Ok(()),
    }
}

/// Prediction input as an `f64` matrix, after the shape and finiteness checks.
fn check_rows(x: &[f32], dim: usize) -> Result<Array2<f64>, BaselineError> {
    if dim == 0 {
        return Err(BaselineError::ZeroDim);
    }
    if !x.len().is_multiple_of(dim) {
        return Err(BaselineError::Ragged { len: x.len(), dim });
    }
    check_finite(x, dim)?;
    Ok(to_matrix(x, dim))
}

fn to_matrix(x: &[f32], dim: usize) -> Array2<f64> {
    let rows = x.len() / dim;
    Array2::from_shape_fn((rows, dim), |(i, j)| f64::from(x[i * dim + j]))
}

/// The chosen training rows as a matrix and their labels.
fn select(s: &Samples, rows: &[usize]) -> (Array2<f64>, Vec<usize>) {
    let x = Array2::from_shape_fn((rows.len(), s.dim), |(i, j)| {
        f64::from(s.x[rows[i] * s.dim + j])
    });
    (x, rows.iter().map(|&r| s.y[r]).collect())
}

/// At most `cap` row indices, ascending: all rows if they fit, else a seeded subsample that keeps
/// each class's share (largest remainders, ties to the lower class) and at least one row of
/// every class present, so a rare steering level is not dropped.
fn stratified_subsample(y: &[usize], classes: usize, cap: usize, seed: u64) -> Vec<usize> {
    use rand::seq::SliceRandom;
    let n = y.len();
    if n <= cap {
        return (0..n).collect();
    }
    let mut by_class: Vec<Vec<usize>> = vec![Vec::new(); classes];
    for (i, &c) in y.iter().enumerate() {
        by_class[c].push(i);
    }
    let present = by_class.iter().filter(|r| !r.is_empty()).count();
    let cap = cap.max(present);
    let mut quota: Vec<usize> = by_class
        .iter()
        .map(|r| (r.len() * cap / n).max(usize::from(!r.is_empty())))
        .collect();
    let mut order: Vec<usize> = (0..classes).collect();
    // The remainder of each share, in units of 1/n; larger first.
    order.sort_by_key(|&c| std::cmp::Reverse(by_class[c].len() * cap % n));
    let mut taken: usize = quota.iter().sum();
    for &c in order.iter().cycle().take(classes * cap) {
        if taken >= cap {
            break;
        }
        if quota[c] < by_class[c].len() {
            quota[c] += 1;
            taken += 1;
        }
    }
    let mut rng = super::seeded(seed);
    let mut chosen = Vec::with_capacity(taken);
    for (rows, &q) in by_class.iter_mut().zip(&quota) {
        let (picked, _) = rows.partial_shuffle(&mut rng, q);
        chosen.extend_from_slice(picked);
    }
    chosen.sort_unstable();
    chosen
}

/// Per-feature mean and spread of the training rows, applied to every row the model sees.
#[derive(Clone, Debug)]
struct Standardiser {
    mean: Array1<f64>,
    scale: Array1<f64>,
}

impl Standardiser {
    fn fit(x: ArrayView2<f64>) -> Self {
        let mean = x
            .mean_axis(Axis(0))
            .unwrap_or_else(|| Array1::zeros(x.ncols()));
        let scale = x
            .std_axis(Axis(0), 0.0)
            .mapv(|s| if s > 1e-12 { s } else { 1.0 });
        Standardiser { mean, scale }
    }

    fn apply(&self, x: ArrayView2<f64>) -> Array2<f64> {
        (&x - &self.mean) / &self.scale
    }
}

/// Worker threads for independent pieces of work: the machine's parallelism, at most four (a
/// GP piece holds hundreds of MB).
fn workers() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(4))
}

/// `f(0..n)` on up to [`workers`] threads, results in index order whatever the thread count.
fn par_map<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = workers().min(n);
    if threads <= 1 {
        return (0..n).map(f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<(usize, T)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if i >= n {
                            break done;
                        }
                        done.push((i, f(i)));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(done) => done,
                Err(panic) => std::panic::resume_unwind(panic),
            })
            .collect()
    });
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, t)| t).collect()
}

/// Rows of `x` predicted in blocks of `block` on [`par_map`]'s threads, concatenated in order.
fn par_rows<E: Send>(
    x: ArrayView2<f64>,
    block: usize,
    f: impl Fn(ArrayView2<f64>) -> Result<Vec<usize>, E> + Sync,
) -> Result<Vec<usize>, E> {
    let blocks = x.nrows().div_ceil(block);
    let parts = par_map(blocks, |b| {
        let end = ((b + 1) * block).min(x.nrows());
        f(x.slice(ndarray::s![b * block..end, ..]))
    });
    let mut out = Vec::with_capacity(x.nrows());
    for p in parts {
        out.extend(p?);
    }
    Ok(out)
}

/// The class with the highest score; the lower class on a tie.
fn argmax(scores: impl IntoIterator<Item = f64>) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for (c, s) in scores.into_iter().enumerate() {
        if s > best.1 {
            best = (c, s);
        }
    }
    best.0
}

/// `Err(OneClass)` unless two classes are present among `y`.
fn require_two_classes(y: &[usize]) -> Result<(), BaselineError> {
    match y.iter().find(|&&c| c != y[0]) {
        Some(_) => Ok(()),
        None => Err(BaselineError::OneClass(y[0])),
    }
}

/// A `Param` error for `field`.
fn bad(field: &'static str, reason: impl Into<String>) -> BaselineError {
    BaselineError::Param {
        field,
        reason: reason.into(),
    }
}
