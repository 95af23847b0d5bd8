//! Mahalanobis distance under a Ledoit–Wolf shrinkage covariance: a step's anomaly score is
//! d²(x) = (x − μ)ᵀ Σ̂⁻¹ (x − μ) of its standardised state, with Σ̂ = (1 − s)·S + s·(tr S / p)·I
//! and the shrinkage s estimated from the data (Ledoit & Wolf 2004), exactly as scikit-learn's
//! `LedoitWolf().fit(X).mahalanobis(x)`: no hyper-parameter to choose.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::state::{score_steps, standardised_states, Standardiser, StateKind};
use super::{DetectionMethod, MethodError, NormalEpisodes, Scorer};
use crate::dataset::Episode;

/// Mahalanobis baseline configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MahalanobisConfig {
    /// The detector's input.
    pub state: StateKind,
}

/// A Gaussian with a Ledoit–Wolf covariance: location, precision and the shrinkage used.
#[derive(Debug, Clone)]
pub struct LedoitWolf {
    /// μ: the mean of the training rows.
    pub location: DVector<f64>,
    /// Σ̂⁻¹.
    pub precision: DMatrix<f64>,
    /// s ∈ [0, 1].
    pub shrinkage: f64,
}

impl LedoitWolf {
    /// Fits on rows of equal length (at least two).
    pub fn fit(rows: &[Vec<f64>]) -> Result<Self, MethodError> {
        let n = rows.len();
        let p = rows.first().map_or(0, Vec::len);
        if n < 2 || p == 0 || rows.iter().any(|r| r.len() != p) {
            return Err(MethodError::LedoitWolfRows(n));
        }
        if rows.iter().flatten().any(|v| !v.is_finite()) {
            return Err(MethodError::LedoitWolfNonFinite);
        }
        let x = DMatrix::from_fn(n, p, |i, j| rows[i][j]);
        let location = DVector::from_fn(p, |j, _| x.column(j).mean());
        let xc = DMatrix::from_fn(n, p, |i, j| x[(i, j)] - location[j]);
        let nf = n as f64;
        let emp = xc.transpose() * &xc / nf;
        // scikit-learn's `ledoit_wolf_shrinkage`, term for term.
        let x2 = xc.map(|v| v * v);
        let trace_terms: Vec<f64> = (0..p).map(|j| x2.column(j).sum() / nf).collect();
        let mu = trace_terms.iter().sum::<f64>() / p as f64;
        let beta_ = (x2.transpose() * &x2).sum();
        let delta_ = (xc.transpose() * &xc).map(|v| v * v).sum() / (nf * nf);
        let beta = (beta_ / nf - delta_) / (p as f64 * nf);
        let delta =
            (delta_ - 2.0 * mu * trace_terms.iter().sum::<f64>() + p as f64 * mu * mu) / p as f64;
        let beta = beta.min(delta);
        let shrinkage = if beta == 0.0 { 0.0 } else { beta / delta };
        let mut cov = emp * (1.0 - shrinkage);
        for j in 0..p {
            cov[(j, j)] += shrinkage * mu;
        }
        let precision = cov
            .cholesky()
            .ok_or(MethodError::LedoitWolfNotPd)?
            .inverse();
        Ok(Self {
            location,
            precision,
            shrinkage,
        })
    }

    /// Squared Mahalanobis distance of `x`.
    pub fn squared_distance(&self, x: &[f64]) -> f64 {
        let d = DVector::from_fn(self.location.len(), |j, _| {
            x.get(j).copied().unwrap_or(f64::NAN) - self.location[j]
        });
        (d.transpose() * &self.precision * &d)[(0, 0)]
    }
}

/// A fitted Mahalanobis detector.
pub struct MahalanobisScorer {
    standardiser: Standardiser,
    gaussian: LedoitWolf,
    state: StateKind,
}

impl DetectionMethod for MahalanobisConfig {
    fn fit(
        &self,
        train: &NormalEpisodes,
        _val: &NormalEpisodes,
    ) -> Result<Box<dyn Scorer>, MethodError> {
        let (standardiser, rows) = standardised_states(self.state, train);
        Ok(Box::new(MahalanobisScorer {
            standardiser,
            gaussian: LedoitWolf::fit(&rows)?,
            state: self.state,
        }))
    }
}

impl Scorer for MahalanobisScorer {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        self.score_prefix(episode, usize::MAX)
    }

    fn score_prefix(&self, episode: &Episode, steps: usize) -> Result<Vec<f64>, MethodError> {
        Ok(score_steps(
            self.state,
            &self.standardiser,
            episode,
            steps,
            |x| Some(self.gaussian.squared_distance(x)),
        ))
    }

    fn note(&self) -> String {
        format!(
            "Ledoit–Wolf shrinkage {:.4} ({})",
            self.gaussian.shrinkage,
            self.state.name()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isotropic_data_is_shrunk_towards_the_identity() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let rows: Vec<Vec<f64>> = (0..200)
            .map(|_| (0..5).map(|_| StandardNormal.sample(&mut rng)).collect())
            .collect();
        let lw = LedoitWolf::fit(&rows).unwrap();
        assert!(
            lw.shrinkage > 0.5 && lw.shrinkage <= 1.0,
            "{}",
            lw.shrinkage
        );
        // Near the identity: d² of a unit vector ≈ 1, and the origin is nearest.
        let d = lw.squared_distance(&[1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((0.6..1.6).contains(&d), "{d}");
        assert!(lw.squared_distance(lw.location.as_slice()) < 1e-12);
        assert!(LedoitWolf::fit(&rows[..1]).is_err());
        assert!(LedoitWolf::fit(&[vec![1.0, f64::NAN], vec![0.0, 0.0]]).is_err());
    }
}
