//! k nearest neighbours over `linfa-nn`'s exact linear scan.
//!
//! Why a scan and not `linfa-nn`'s k-d tree or ball tree: at ~100 standardised dimensions a
//! space-partitioning tree cannot prune (a query's distance to a splitting plane is small next to
//! its distance to the nearest neighbour), so it visits nearly all points with extra overhead.
//! The scan also borrows its points rather than owning them, so the classifier keeps the
//! standardised training rows and builds the (free) index per prediction call; the blocks of
//! query rows are spread over threads sharing one index.

use linfa_nn::distance::L2Dist;
use linfa_nn::{LinearSearch, NearestNeighbour};
use ndarray::{Array2, ArrayView2};
use serde::Deserialize;

use super::{BaselineError, Samples, Standardiser, bad, par_rows, to_matrix};

/// Settings of the KNN baseline.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct KnnParams {
    /// Neighbours that vote (scikit-learn's default, 5). All training rows are kept.
    pub k: usize,
}

impl Default for KnnParams {
    fn default() -> Self {
        KnnParams { k: 5 }
    }
}

impl KnnParams {
    pub(super) fn validate(&self) -> Result<(), BaselineError> {
        if self.k == 0 {
            return Err(bad("knn.k", "must be at least 1"));
        }
        Ok(())
    }
}

/// The standardised training rows, their labels and `k`.
pub(super) struct Knn {
    scaler: Standardiser,
    x: Array2<f64>,
    y: Vec<usize>,
    classes: usize,
    k: usize,
}

pub(super) fn fit(p: &KnnParams, s: &Samples) -> Result<Knn, BaselineError> {
    let raw = to_matrix(s.x, s.dim);
    let scaler = Standardiser::fit(raw.view());
    Ok(Knn {
        x: scaler.apply(raw.view()),
        scaler,
        y: s.y.to_vec(),
        classes: s.classes,
        k: p.k,
    })
}

impl Knn {
    pub(super) fn trained_on(&self) -> usize {
        self.y.len()
    }

    pub(super) fn predict(&self, x: ArrayView2<f64>) -> Result<Vec<usize>, BaselineError> {
        let q = self.scaler.apply(x);
        let index = LinearSearch::new()
            .from_batch(&self.x, L2Dist)
            .map_err(BaselineError::NnBuild)?;
        par_rows(q.view(), 256, |block| {
            let mut out = Vec::with_capacity(block.nrows());
            let mut votes = vec![0usize; self.classes];
            for row in block.rows() {
                let near = index
                    .k_nearest(row, self.k)
                    .map_err(BaselineError::NnQuery)?;
                votes.iter_mut().for_each(|v| *v = 0);
                for (_, i) in &near {
                    votes[self.y[*i]] += 1;
                }
                let most = votes.iter().copied().max().unwrap_or(0);
                // Neighbours come nearest first: the first whose class has the most votes wins.
                let class = near
                    .iter()
                    .map(|(_, i)| self.y[*i])
                    .find(|&c| votes[c] == most)
                    .unwrap_or(0);
                out.push(class);
            }
            Ok(out)
        })
    }
}
