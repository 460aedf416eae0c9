//! The decision tree (`linfa-trees`' CART) and AdaBoost over such trees (`linfa-ensemble`).
//!
//! linfa-ensemble's AdaBoost is multi-class SAMME: each round fits a tree on a bootstrap resample
//! drawn with the current sample weights (linfa's trees take no per-sample weights in that
//! path), weighs it by `η (ln((1 − err)/err) + ln(K − 1))`, and stops early when a tree is
//! perfect or no better than chance (`err ≥ (K − 1)/K`). Its resampling draws from a rand-0.8
//! generator, seeded here (Xoshiro256++). Its own vote picks among tied classes in `HashMap`
//! order, so the vote is taken here from its trees and weights, a tie going to the lower class.
//!
//! **Ties, and determinism.** linfa-trees keeps class weights in `HashMap`s, whose iteration
//! order std randomises per map: a leaf whose two top classes weigh exactly the same predicts
//! whichever the map yields first (and pruning merges leaves by those predictions), so refits of
//! the same data disagreed (AdaBoost's bootstrap resamples, full of duplicate rows, tie often).
//! Every tree here is therefore fitted through [`TieFree`], which gives row `i` of its data set
//! the weight `1 + 0.01·uᵢ`, `uᵢ ∈ [0, 1)` a fixed hash of `i`: exact ties in class weight
//! become measure-zero, and a split's Gini changes by under 1 %. What remained was a tie between
//! two features that cut a node into the same two sets (possible in small nodes of correlated
//! beams): their Gini sums were added in map order and either could win by a rounding error,
//! which moved where a held-out row between the two thresholds went. The workspace therefore
//! builds a patched linfa-trees (`vendor/linfa-trees/PATCHED.md`) that sums in ascending order
//! and breaks modal ties by a fixed hash: equal splits then score the same bits and the first
//! feature wins, every run. The tests refit and compare exactly.

use linfa::dataset::DatasetBase;
use linfa::traits::{Fit, Predict};
use linfa_ensemble::{AdaBoost, AdaBoostParams as LinfaAdaBoost};
use linfa_trees::DecisionTreeParams;
use linfa_trees::{DecisionTree, SplitQuality};
use ndarray::{Array1, Array2};
use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::SeedableRng;
use serde::Deserialize;

use super::{BaselineError, Method, Samples, argmax, bad, require_two_classes, to_matrix};

/// Settings of the decision-tree baseline.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TreeParams {
    /// Deepest split level (10: at most 1 024 leaves, a few hundred rows a leaf on ~10 000 rows;
    /// an unbounded tree memorises the training set, which the paper's 61–64 % training accuracy
    /// says its tree did not).
    pub max_depth: usize,
    /// Fewest rows a leaf may hold (linfa's default, 1).
    pub min_leaf: usize,
}

impl Default for TreeParams {
    fn default() -> Self {
        TreeParams {
            max_depth: 10,
            min_leaf: 1,
        }
    }
}

impl TreeParams {
    pub(super) fn validate(&self) -> Result<(), BaselineError> {
        if self.max_depth == 0 {
            return Err(bad("tree.max_depth", "must be at least 1"));
        }
        if self.min_leaf == 0 {
            return Err(bad("tree.min_leaf", "must be at least 1"));
        }
        Ok(())
    }

    fn linfa(&self) -> TieFree {
        TieFree(
            DecisionTree::params()
                .split_quality(SplitQuality::Gini)
                .max_depth(Some(self.max_depth))
                .min_weight_leaf(self.min_leaf as f32)
                .min_weight_split(2.0 * self.min_leaf as f32),
        )
    }
}

/// Settings of the AdaBoost baseline.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AdaBoostParams {
    /// Boosting rounds, at most (scikit-learn's default, 50; SAMME may stop earlier).
    pub rounds: usize,
    /// Depth of each round's tree (3: eight leaves, enough to tell several of the 11 classes
    /// apart; a depth-1 stump names only two, which SAMME tolerates but learns slowly).
    pub max_depth: usize,
    /// Shrinkage η of each round's weight (1: plain SAMME).
    pub learning_rate: f64,
}

impl Default for AdaBoostParams {
    fn default() -> Self {
        AdaBoostParams {
            rounds: 50,
            max_depth: 3,
            learning_rate: 1.0,
        }
    }
}

impl AdaBoostParams {
    pub(super) fn validate(&self) -> Result<(), BaselineError> {
        if self.rounds == 0 {
            return Err(bad("adaboost.rounds", "must be at least 1"));
        }
        if self.max_depth == 0 {
            return Err(bad("adaboost.max_depth", "must be at least 1"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(bad("adaboost.learning_rate", "must be positive and finite"));
        }
        Ok(())
    }
}

/// linfa-trees' settings behind a [`Fit`] that weighs row `i` `1 + 0.01·uᵢ` (see the module docs).
#[derive(Clone, Debug)]
struct TieFree(DecisionTreeParams<f64, usize>);

/// `uᵢ ∈ [0, 1)`: splitmix64's finaliser of the row index, top 24 bits (exact in `f32`).
fn jitter(i: usize) -> f32 {
    let mut z = (i as u64).wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

impl Fit<Array2<f64>, Array1<usize>, linfa::Error> for TieFree {
    type Object = DecisionTree<f64, usize>;

    fn fit(
        &self,
        data: &DatasetBase<Array2<f64>, Array1<usize>>,
    ) -> Result<Self::Object, linfa::Error> {
        let weights = Array1::from_shape_fn(data.records().nrows(), |i| 1.0 + 0.01 * jitter(i));
        let weighted =
            DatasetBase::new(data.records().view(), data.targets().view()).with_weights(weights);
        self.0.fit(&weighted)
    }
}

/// A fitted tree.
pub(super) struct Tree(DecisionTree<f64, usize>);

/// A fitted ensemble and the class count its vote ranges over.
pub(super) struct Boosted {
    ensemble: AdaBoost<DecisionTree<f64, usize>, usize>,
    classes: usize,
}

fn dataset(s: &Samples) -> Result<DatasetBase<Array2<f64>, Array1<usize>>, BaselineError> {
    require_two_classes(s.y)?;
    Ok(DatasetBase::new(
        to_matrix(s.x, s.dim),
        Array1::from(s.y.to_vec()),
    ))
}

pub(super) fn fit_tree(p: &TreeParams, s: &Samples) -> Result<Tree, BaselineError> {
    let data = dataset(s)?;
    p.linfa()
        .fit(&data)
        .map(Tree)
        .map_err(|source| BaselineError::Linfa {
            method: Method::DecisionTree,
            source,
        })
}

pub(super) fn fit_adaboost(
    p: &AdaBoostParams,
    s: &Samples,
    seed: u64,
) -> Result<Boosted, BaselineError> {
    let data = dataset(s)?;
    let base = TreeParams {
        max_depth: p.max_depth,
        min_leaf: 1,
    };
    let rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    LinfaAdaBoost::new_fixed_rng(base.linfa(), rng)
        .n_estimators(p.rounds)
        .learning_rate(p.learning_rate)
        .fit(&data)
        .map(|ensemble| Boosted {
            ensemble,
            classes: s.classes,
        })
        .map_err(|source| BaselineError::Linfa {
            method: Method::AdaBoost,
            source,
        })
}

impl Tree {
    pub(super) fn predict(&self, x: &Array2<f64>) -> Vec<usize> {
        let y: Array1<usize> = self.0.predict(x);
        y.to_vec()
    }
}

impl Boosted {
    pub(super) fn predict(&self, x: &Array2<f64>) -> Vec<usize> {
        let mut votes = Array2::<f64>::zeros((x.nrows(), self.classes));
        for (tree, &weight) in self
            .ensemble
            .models
            .iter()
            .zip(&self.ensemble.model_weights)
        {
            let y: Array1<usize> = tree.predict(x);
            for (i, &c) in y.iter().enumerate() {
                votes[[i, c]] += weight;
            }
        }
        votes
            .rows()
            .into_iter()
            .map(|v| argmax(v.iter().copied()))
            .collect()
    }
}
