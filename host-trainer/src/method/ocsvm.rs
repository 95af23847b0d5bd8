//! The One-class SVM baselines on episodes: standardised states (the training data's mean and
//! std), a one-class SVM ([`crate::ocsvm`]) on single states, at most `max_points` of them
//! drawn without replacement with the seed (the SMO is O(l²)).
//!
//! Two readings of Eq. 8: the signed distance f(x)/‖W‖ as the normality score (positive inside
//! the normal region), or |f(x)|/‖W‖ as printed in the paper, taken as the anomaly score.

use serde::{Deserialize, Serialize};

use super::state::{standardised_states, Standardiser, StateKind};
use super::{subsample, DetectionMethod, MethodError, NormalEpisodes, Scorer};
use crate::dataset::Episode;
use crate::ocsvm::{OcSvmConfig, OneClassSvm};

/// How the decision value becomes a normality score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reading {
    /// f(x)/‖W‖: higher inside the normal region.
    #[default]
    Signed,
    /// −|f(x)|/‖W‖: Eq. 8 as printed (|f| the anomaly score).
    Absolute,
}

/// A One-class SVM baseline: the SVM, how many points it sees, how its output is read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcSvmSection {
    /// SVM hyper-parameters.
    pub svm: OcSvmConfig,
    /// States subsampled from the training episodes (the SMO is O(l²)).
    pub max_points: usize,
    /// The detector's input.
    pub state: StateKind,
    /// Reading of Eq. 8 (set per method by the pipeline).
    #[serde(skip)]
    pub reading: Reading,
    /// Subsampling seed (set per round by the pipeline).
    #[serde(skip)]
    pub seed: u64,
}

impl Default for OcSvmSection {
    fn default() -> Self {
        Self {
            // ν = 0.1 and c₀ = 1 are chosen a priori (not tuned on faults): a tenth of normal
            // training points allowed outside, and an inhomogeneous kernel (see `ocsvm`).
            svm: OcSvmConfig {
                nu: 0.1,
                coef0: 1.0,
                ..OcSvmConfig::default()
            },
            max_points: 4000,
            state: StateKind::Observation,
            reading: Reading::Signed,
            seed: 0,
        }
    }
}

/// A fitted One-class SVM detector.
#[derive(Debug, Clone, PartialEq)]
pub struct OcSvmDetector {
    /// Standardisation of the training states.
    pub standardiser: Standardiser,
    /// The fitted SVM (on standardised states).
    pub svm: OneClassSvm,
    /// Its input.
    pub state: StateKind,
    /// Its reading.
    pub reading: Reading,
}

impl OcSvmDetector {
    /// Fits on the states of every step of the normal `episodes` (or a seeded subsample).
    pub fn fit(cfg: &OcSvmSection, episodes: &NormalEpisodes) -> Result<Self, MethodError> {
        let (standardiser, rows) = standardised_states(cfg.state, episodes);
        let keep = subsample(rows.len(), cfg.max_points, cfg.seed);
        let x: Vec<Vec<f64>> = keep.iter().map(|&i| rows[i].clone()).collect();
        Ok(Self {
            svm: OneClassSvm::fit(&cfg.svm, &x)?,
            standardiser,
            state: cfg.state,
            reading: cfg.reading,
        })
    }

    /// The normality score of every step of an episode.
    pub fn episode_scores(&self, episode: &Episode) -> Vec<f64> {
        self.prefix_scores(episode, usize::MAX)
    }

    /// The normality score of each of the first `steps` steps of an episode.
    pub fn prefix_scores(&self, episode: &Episode, steps: usize) -> Vec<f64> {
        self.state
            .states_upto(episode, steps)
            .iter()
            .map(|s| {
                let d = self.svm.signed_distance(&self.standardiser.apply(s));
                let v = match self.reading {
                    Reading::Signed => d,
                    Reading::Absolute => -d.abs(),
                };
                if v.is_nan() {
                    f64::NEG_INFINITY
                } else {
                    v
                }
            })
            .collect()
    }
}

impl OcSvmSection {
    /// One SVM fit read both ways: the detector under the signed reading, then under |f|
    /// (the fit does not read `reading`, so each is what `fit` gives with that reading).
    pub fn fit_readings(&self, train: &NormalEpisodes) -> Result<[OcSvmDetector; 2], MethodError> {
        let signed = OcSvmDetector::fit(self, train)?;
        let absolute = OcSvmDetector {
            reading: Reading::Absolute,
            ..signed.clone()
        };
        Ok([
            OcSvmDetector {
                reading: Reading::Signed,
                ..signed
            },
            absolute,
        ])
    }
}

impl DetectionMethod for OcSvmSection {
    fn fit(
        &self,
        train: &NormalEpisodes,
        _val: &NormalEpisodes,
    ) -> Result<Box<dyn Scorer>, MethodError> {
        Ok(Box::new(OcSvmDetector::fit(self, train)?))
    }
}

impl Scorer for OcSvmDetector {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        Ok(self.episode_scores(episode))
    }

    fn score_prefix(&self, episode: &Episode, steps: usize) -> Result<Vec<f64>, MethodError> {
        Ok(self.prefix_scores(episode, steps))
    }

    fn note(&self) -> String {
        format!(
            "{} support vectors, {} SMO iterations{}",
            self.svm.support.len(),
            self.svm.iterations,
            if self.svm.converged {
                ""
            } else {
                " (not converged)"
            }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{auc_a, faulty_scores, LATEST_INJECTION, WINDOW};

    #[test]
    fn detector_on_synthetic_episodes_is_above_chance() {
        let task = crate::synthetic::SyntheticTask::default();
        let cfg = OcSvmSection {
            max_points: 300,
            seed: 1,
            ..OcSvmSection::default()
        };
        let train = NormalEpisodes::new(task.normal(20, 0)).unwrap();
        let det = OcSvmDetector::fit(
            &OcSvmSection {
                svm: OcSvmConfig {
                    nu: 0.5,
                    ..cfg.svm.clone()
                },
                ..cfg.clone()
            },
            &train,
        )
        .unwrap();
        assert_eq!(det.svm.alpha.iter().sum::<f64>().round(), 150.0);
        let normal: Vec<Vec<f64>> = task
            .normal(20, 100)
            .iter()
            .map(|e| det.episode_scores(e))
            .collect();
        let faulty = task.faulty(4, 1..=LATEST_INJECTION, 500);
        let traces = faulty.iter().map(|e| det.episode_scores(e)).collect();
        let r = auc_a(
            &normal,
            &faulty_scores(&faulty, traces),
            1..=LATEST_INJECTION,
            WINDOW,
        )
        .unwrap();
        assert!(r.mean > 0.5, "{r:?}");
    }

    #[test]
    fn the_two_readings_order_an_outlier_differently_from_the_inside() {
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(10, 0)).unwrap();
        let signed = OcSvmDetector::fit(
            &OcSvmSection {
                max_points: 300,
                ..OcSvmSection::default()
            },
            &train,
        )
        .unwrap();
        let abs = OcSvmDetector {
            reading: Reading::Absolute,
            ..signed.clone()
        };
        let ep = &train[0];
        let (s, a) = (signed.episode_scores(ep), abs.episode_scores(ep));
        for (x, y) in s.iter().zip(&a) {
            assert_eq!(*y, -x.abs());
        }
    }
}
