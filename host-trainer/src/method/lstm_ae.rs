//! The LSTM autoencoder behind the method interface: the negated reconstruction error of each
//! step is its normality score (Eq. 9 without the sigmoid, which saturates into ties).

use super::{DetectionMethod, MethodError, NormalEpisodes, Scorer};
use crate::dataset::Episode;
use crate::lstm_ae::{LstmAe, LstmAeConfig};

/// A trained LSTM autoencoder.
pub struct LstmAeScorer(LstmAe);

impl DetectionMethod for LstmAeConfig {
    fn fit(
        &self,
        train: &NormalEpisodes,
        val: &NormalEpisodes,
    ) -> Result<Box<dyn Scorer>, MethodError> {
        let ae = LstmAe::train(self, train, val)?;
        Ok(Box::new(LstmAeScorer(ae)))
    }
}

impl Scorer for LstmAeScorer {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        self.score_prefix(episode, usize::MAX)
    }

    fn score_prefix(&self, episode: &Episode, steps: usize) -> Result<Vec<f64>, MethodError> {
        let e = self.0.prefix_errors(episode, steps)?;
        Ok(e.into_iter()
            .map(|v| if v.is_nan() { f64::NEG_INFINITY } else { -v })
            .collect())
    }

    fn note(&self) -> String {
        format!("{} epochs", self.0.val_loss.len())
    }
}
