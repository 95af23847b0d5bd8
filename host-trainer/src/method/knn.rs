//! k-NN distance: a step's anomaly score is the Euclidean distance from its standardised state
//! to the k-th nearest standardised state of the normal training episodes (PyOD's `KNN` with
//! method "largest", its default; k = 5 is scikit-learn's and PyOD's default `n_neighbors`).
//!
//! Queries go through a kd-tree (`kdtree` crate): brute force would cost |train| × |queries|
//! distances, 5·10⁴ × 2.6·10⁵ at paper scale.

use kdtree::distance::squared_euclidean;
use kdtree::KdTree;
use serde::{Deserialize, Serialize};

use super::state::{score_steps, standardised_states, Standardiser, StateKind};
use super::{subsample, DetectionMethod, MethodError, NormalEpisodes, Scorer};
use crate::dataset::Episode;

/// k-NN distance hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KnnConfig {
    /// k: the neighbour whose distance is the score (5, the libraries' default).
    pub k: usize,
    /// Training states kept (a seeded subsample; 0 = all).
    pub max_points: usize,
    /// The detector's input.
    pub state: StateKind,
    /// Subsampling seed (set per round by the pipeline).
    #[serde(skip)]
    pub seed: u64,
}

impl Default for KnnConfig {
    fn default() -> Self {
        Self {
            k: 5,
            max_points: 0,
            state: StateKind::Observation,
            seed: 0,
        }
    }
}

/// Distances to the k-th nearest point of a reference set.
pub struct KthNeighbour {
    tree: KdTree<f64, usize, Vec<f64>>,
    k: usize,
}

impl KthNeighbour {
    /// Indexes `points` (rows of equal length, at least `k` of them).
    pub fn fit(points: Vec<Vec<f64>>, k: usize) -> Result<Self, MethodError> {
        let dim = points.first().map_or(0, Vec::len);
        if k == 0 || points.len() < k || dim == 0 {
            return Err(MethodError::KnnTooFew {
                k,
                points: points.len(),
            });
        }
        // A bucket of 32 keeps the tree shallow in ~40 dimensions without brute-forcing.
        let mut tree = KdTree::with_capacity(dim, 32);
        for (i, p) in points.into_iter().enumerate() {
            tree.add(p, i)
                .map_err(|error| MethodError::KnnPoint { index: i, error })?;
        }
        Ok(Self { tree, k })
    }

    /// Euclidean distance from `x` to its k-th nearest reference point.
    pub fn kth_distance(&self, x: &[f64]) -> Result<f64, MethodError> {
        self.nth_distance(x, self.k)
    }

    /// Euclidean distance from `x` to its n-th nearest reference point (1-based, n ≤ the
    /// number of points, else the farthest).
    pub fn nth_distance(&self, x: &[f64], n: usize) -> Result<f64, MethodError> {
        let near = self
            .tree
            .nearest(x, n, &squared_euclidean)
            .map_err(MethodError::KnnQuery)?;
        near.last()
            .map(|(d2, _)| d2.sqrt())
            .ok_or(MethodError::KnnNoNeighbour)
    }
}

/// A fitted k-NN distance detector.
pub struct KnnScorer {
    standardiser: Standardiser,
    index: KthNeighbour,
    cfg: KnnConfig,
    points: usize,
}

impl DetectionMethod for KnnConfig {
    fn fit(
        &self,
        train: &NormalEpisodes,
        _val: &NormalEpisodes,
    ) -> Result<Box<dyn Scorer>, MethodError> {
        let (standardiser, rows) = standardised_states(self.state, train);
        let keep = subsample(rows.len(), self.max_points, self.seed);
        let points: Vec<Vec<f64>> = keep.iter().map(|&i| rows[i].clone()).collect();
        let n = points.len();
        Ok(Box::new(KnnScorer {
            standardiser,
            index: KthNeighbour::fit(points, self.k)?,
            cfg: self.clone(),
            points: n,
        }))
    }
}

impl Scorer for KnnScorer {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        self.score_prefix(episode, usize::MAX)
    }

    fn score_prefix(&self, episode: &Episode, steps: usize) -> Result<Vec<f64>, MethodError> {
        Ok(score_steps(
            self.cfg.state,
            &self.standardiser,
            episode,
            steps,
            |x| self.index.kth_distance(x).ok(),
        ))
    }

    fn note(&self) -> String {
        format!(
            "k {}, {} reference states ({})",
            self.cfg.k,
            self.points,
            self.cfg.state.name()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kth_distance_by_hand_and_against_brute_force() {
        let pts = vec![
            vec![0.0, 0.0],
            vec![1.0, 0.0],
            vec![0.0, 2.0],
            vec![3.0, 4.0],
        ];
        let idx = KthNeighbour::fit(pts.clone(), 2).unwrap();
        // From (0, 0): distances 0, 1, 2, 5 → the 2nd is 1.
        assert_eq!(idx.kth_distance(&[0.0, 0.0]).unwrap(), 1.0);
        // Duplicates stay valid (a leaf of identical points is never split).
        let dup = vec![vec![1.0; 3]; 100];
        let d = KthNeighbour::fit(dup, 5).unwrap();
        assert_eq!(d.kth_distance(&[1.0, 1.0, 3.0]).unwrap(), 2.0);
        // A bigger random set against a brute-force loop.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let big: Vec<Vec<f64>> = (0..2000)
            .map(|_| (0..6).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let idx = KthNeighbour::fit(big.clone(), 5).unwrap();
        for _ in 0..20 {
            let q: Vec<f64> = (0..6).map(|_| rng.random_range(-1.5..1.5)).collect();
            let mut d: Vec<f64> = big
                .iter()
                .map(|p| {
                    p.iter()
                        .zip(&q)
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f64>()
                })
                .collect();
            d.sort_by(f64::total_cmp);
            assert!((idx.kth_distance(&q).unwrap() - d[4].sqrt()).abs() < 1e-12);
        }
        assert!(KthNeighbour::fit(pts, 5).is_err());
    }
}
