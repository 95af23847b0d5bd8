//! Why a detection method could not be fitted or could not score an episode (the error of the
//! [`DetectionMethod`](super::DetectionMethod) and [`Scorer`](super::Scorer) interface).

use crate::avril::TrainError;
use crate::lstm_ae::LstmAeError;
use crate::ocsvm::OcSvmError;

/// A method's fit or scoring failed.
#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    /// A faulty episode among the ones a method is fitted on.
    #[error(
        "episode {index} (seed {seed}) carries a fault: methods are fitted on normal episodes only"
    )]
    FaultyEpisode {
        /// Position in the set.
        index: usize,
        /// Its seed.
        seed: u64,
    },
    /// AVRIL training failed.
    #[error(transparent)]
    Avril(#[from] TrainError),
    /// The LSTM autoencoder failed to train.
    #[error(transparent)]
    LstmAe(#[from] LstmAeError),
    /// The SVM solver failed.
    #[error(transparent)]
    OcSvm(#[from] OcSvmError),
    /// A tensor computation failed while scoring.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// k-NN with too few points (or k = 0, or empty points).
    #[error(
        "k-NN needs k ≥ 1 and at least k points of positive dimension (k {k}, {points} points)"
    )]
    KnnTooFew {
        /// Neighbours asked for.
        k: usize,
        /// Reference points given.
        points: usize,
    },
    /// The kd-tree refused a training point.
    #[error("k-NN training point {index}: {error:?}")]
    KnnPoint {
        /// Its index.
        index: usize,
        /// kdtree's error.
        error: kdtree::ErrorKind,
    },
    /// The kd-tree refused a query.
    #[error("k-NN query: {0:?}")]
    KnnQuery(kdtree::ErrorKind),
    /// A query found no neighbour.
    #[error("k-NN query found no neighbour")]
    KnnNoNeighbour,
    /// Ledoit–Wolf with fewer than two rows, or rows of unequal or zero length.
    #[error("Ledoit–Wolf needs ≥ 2 rows of one positive length ({0} rows)")]
    LedoitWolfRows(usize),
    /// A non-finite training value.
    #[error("Ledoit–Wolf: a training value is not finite")]
    LedoitWolfNonFinite,
    /// The shrunk covariance has no Cholesky factor.
    #[error("Ledoit–Wolf covariance is not positive definite (constant data?)")]
    LedoitWolfNotPd,
}
