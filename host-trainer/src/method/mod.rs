//! Every detection method behind one interface: fitted on normal episodes only, then a
//! normality score for every step of any episode (higher = more normal, `metrics`' fixed sign).
//!
//! A method is one file here: its configuration type implements [`DetectionMethod`], and what
//! `fit` returns implements [`Scorer`]. The evaluation calls nothing else, so AVRIL and every
//! baseline are scored, windowed and thresholded by the same code.
//!
//! **Zero-shot by type.** `fit` takes [`NormalEpisodes`], which can only be built from episodes
//! without a fault: a faulty episode cannot reach a method's training or validation data.
//!
//! Scores are left unbounded (a distance, a decision value, a log-likelihood): squashing them
//! through a sigmoid would turn the most anomalous steps into ties and bias AUC_a towards 0.5.
//! A step whose score cannot be computed (a non-finite input) scores −∞: most anomalous.

pub mod avril;
pub mod error;
pub mod knn;
pub mod lstm_ae;
pub mod mahalanobis;
pub mod ocsvm;
pub mod state;

use std::ops::Deref;

use serde::{Deserialize, Serialize};

use crate::dataset::Episode;
pub use error::MethodError;
pub use state::{Standardiser, StateKind};

/// The detectors compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// AVRIL with the task's Beta prior (the paper's method).
    AvrilBeta,
    /// AVRIL with the N(0, 1) prior (the ablation).
    AvrilNormal,
    /// One-class SVM, degree-5 polynomial kernel, signed distance f(x)/‖W‖ (Eq. 8 as a
    /// normality score).
    OcSvm,
    /// LSTM autoencoder (Eq. 9).
    LstmAe,
    /// AVRIL with the task's Beta prior and the paper's loss exactly (no state-contrast term).
    AvrilBetaPaper,
    /// The same polynomial OC-SVM read as Eq. 8 prints it: |f(x)|/‖W‖ is the anomaly score.
    OcSvmAbs,
    /// One-class SVM, RBF kernel (scikit-learn's default kernel).
    OcSvmRbf,
    /// Distance to the k-th nearest normal training state (PyOD's `KNN`, method "largest").
    Knn,
    /// Mahalanobis distance under a Ledoit–Wolf shrinkage covariance (scikit-learn's
    /// `LedoitWolf().mahalanobis`).
    Mahalanobis,
}

impl Method {
    /// All methods, in table order.
    pub const ALL: [Method; 9] = [
        Method::AvrilBeta,
        Method::OcSvm,
        Method::LstmAe,
        Method::AvrilNormal,
        Method::AvrilBetaPaper,
        Method::OcSvmAbs,
        Method::OcSvmRbf,
        Method::Knn,
        Method::Mahalanobis,
    ];

    /// The baselines a practitioner tries first (everything that is not AVRIL).
    pub const BASELINES: [Method; 6] = [
        Method::OcSvm,
        Method::OcSvmAbs,
        Method::OcSvmRbf,
        Method::Knn,
        Method::Mahalanobis,
        Method::LstmAe,
    ];

    /// File and table key.
    pub fn key(self) -> &'static str {
        match self {
            Method::AvrilBeta => "avril_beta",
            Method::AvrilNormal => "avril_normal",
            Method::OcSvm => "ocsvm",
            Method::LstmAe => "lstm_ae",
            Method::AvrilBetaPaper => "avril_beta_paper",
            Method::OcSvmAbs => "ocsvm_abs",
            Method::OcSvmRbf => "ocsvm_rbf",
            Method::Knn => "knn",
            Method::Mahalanobis => "mahalanobis",
        }
    }

    /// Human label.
    pub fn label(self) -> &'static str {
        match self {
            Method::AvrilBeta => "AVRIL Beta",
            Method::AvrilNormal => "AVRIL N(0,1)",
            Method::OcSvm => "O.-c. SVM",
            Method::LstmAe => "LSTM-AE",
            Method::AvrilBetaPaper => "AVRIL paper",
            Method::OcSvmAbs => "OC-SVM |f|",
            Method::OcSvmRbf => "OC-SVM RBF",
            Method::Knn => "k-NN dist.",
            Method::Mahalanobis => "Mahalanobis",
        }
    }

    /// Whether this is one of the AVRIL variants.
    pub fn is_avril(self) -> bool {
        matches!(
            self,
            Method::AvrilBeta | Method::AvrilNormal | Method::AvrilBetaPaper
        )
    }

    /// The method of a key (`Method::key`).
    pub fn from_key(key: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.key() == key)
    }
}

/// Episodes of normal operation only: the one input a method is fitted on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NormalEpisodes(Vec<Episode>);

impl NormalEpisodes {
    /// Wraps `episodes`, refusing the set if any carries a fault (naming its index and seed).
    pub fn new(episodes: Vec<Episode>) -> Result<Self, MethodError> {
        match episodes.iter().position(|e| !e.is_normal()) {
            Some(index) => Err(MethodError::FaultyEpisode {
                index,
                seed: episodes[index].seed,
            }),
            None => Ok(Self(episodes)),
        }
    }

    /// The episodes.
    pub fn episodes(&self) -> &[Episode] {
        &self.0
    }
}

impl Deref for NormalEpisodes {
    type Target = [Episode];

    fn deref(&self) -> &[Episode] {
        &self.0
    }
}

/// A fitted method: scores every step of an episode.
pub trait Scorer: Send + Sync {
    /// Normality score of every step of `episode` (higher = more normal), one per step.
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError>;

    /// The scores of the first `steps` steps of `episode` (all of them if it is shorter):
    /// value for value the first `steps` of [`Scorer::score`]. The selection reads only the
    /// first few windows of its edited episodes, so per-step and causal methods compute those
    /// steps alone; the default scores the whole episode.
    fn score_prefix(&self, episode: &Episode, steps: usize) -> Result<Vec<f64>, MethodError> {
        let mut s = self.score(episode)?;
        s.truncate(steps);
        Ok(s)
    }

    /// One line on how the fit went (epochs, support vectors, shrinkage, …).
    fn note(&self) -> String;

    /// The AVRIL training outcome, for the export of a device blob (`None`: not AVRIL).
    fn avril(&self) -> Option<&crate::avril::TrainOutcome> {
        None
    }
}

/// A method with its configuration: fits a [`Scorer`] on normal episodes.
pub trait DetectionMethod: Send + Sync {
    /// Fits on `train`; `val` (disjoint from `train`) is for early stopping where the method
    /// has it. Neither can hold a faulty episode.
    fn fit(
        &self,
        train: &NormalEpisodes,
        val: &NormalEpisodes,
    ) -> Result<Box<dyn Scorer>, MethodError>;
}

/// `n` indices, or at most `max` of them drawn without replacement with `seed` (sorted);
/// `max = 0` keeps all.
pub fn subsample(n: usize, max: usize, seed: u64) -> Vec<usize> {
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    let mut idx: Vec<usize> = (0..n).collect();
    if max > 0 && n > max {
        idx.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        idx.truncate(max);
        idx.sort_unstable();
    }
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_episodes_refuse_a_faulty_one() {
        let task = crate::synthetic::SyntheticTask::default();
        let mut eps = task.normal(3, 0);
        assert!(NormalEpisodes::new(eps.clone()).is_ok());
        eps.push(task.faulty(1, 1..=1, 9).remove(0));
        let e = NormalEpisodes::new(eps).unwrap_err().to_string();
        assert!(e.contains("episode 3") && e.contains("fault"), "{e}");
    }

    #[test]
    fn prefix_scores_are_the_full_scores_first_steps() {
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(8, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(2, 40)).unwrap();
        let probe = task.faulty(1, 3..=3, 90).remove(0);
        let svm = ocsvm::OcSvmSection {
            max_points: 200,
            ..ocsvm::OcSvmSection::default()
        };
        let methods: Vec<Box<dyn DetectionMethod>> = vec![
            Box::new(knn::KnnConfig {
                state: StateKind::ObservationDelta2,
                ..knn::KnnConfig::default()
            }),
            Box::new(mahalanobis::MahalanobisConfig {
                state: StateKind::ObservationDelta,
            }),
            Box::new(ocsvm::OcSvmSection {
                reading: ocsvm::Reading::Absolute,
                ..svm.clone()
            }),
            Box::new(svm),
            Box::new(crate::lstm_ae::LstmAeConfig {
                hidden: 8,
                max_epochs: 2,
                ..crate::lstm_ae::LstmAeConfig::default()
            }),
            Box::new(crate::avril::AvrilConfig {
                max_epochs: 1,
                progress: false,
                ..crate::avril::AvrilConfig::default()
            }),
        ];
        for m in methods {
            let scorer = m.fit(&train, &val).unwrap();
            let full: Vec<u64> = scorer
                .score(&probe)
                .unwrap()
                .into_iter()
                .map(f64::to_bits)
                .collect();
            for steps in [0, 1, 2, 6, full.len(), full.len() + 3] {
                let prefix: Vec<u64> = scorer
                    .score_prefix(&probe, steps)
                    .unwrap()
                    .into_iter()
                    .map(f64::to_bits)
                    .collect();
                assert_eq!(prefix, full[..steps.min(full.len())], "{}", scorer.note());
            }
        }
    }

    #[test]
    fn keys_round_trip_and_are_unique() {
        for m in Method::ALL {
            assert_eq!(Method::from_key(m.key()), Some(m));
        }
        let mut keys: Vec<_> = Method::ALL.iter().map(|m| m.key()).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), Method::ALL.len());
    }

    #[test]
    fn subsample_is_seeded_sorted_and_bounded() {
        assert_eq!(subsample(5, 0, 1), vec![0, 1, 2, 3, 4]);
        assert_eq!(subsample(5, 9, 1), vec![0, 1, 2, 3, 4]);
        let a = subsample(100, 10, 3);
        assert_eq!(a.len(), 10);
        assert!(a.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(a, subsample(100, 10, 3));
        assert_ne!(a, subsample(100, 10, 4));
    }
}
