//! AVRIL behind the method interface: the reward posterior mean R_AVRIL(o) (or another
//! [`RewardReading`] of the posterior) is the normality score (Eq. 6 windows it), and the
//! training outcome stays available for the device export.

use super::{DetectionMethod, MethodError, NormalEpisodes, Scorer};
use crate::avril::{train_avril, AvrilConfig, AvrilModel, RewardReading, TrainOutcome};
use crate::dataset::Episode;

/// A trained AVRIL reward encoder and the reading its scores take.
pub struct AvrilScorer(TrainOutcome, RewardReading);

impl DetectionMethod for AvrilConfig {
    fn fit(
        &self,
        train: &NormalEpisodes,
        val: &NormalEpisodes,
    ) -> Result<Box<dyn Scorer>, MethodError> {
        let out = train_avril(self, train, val)?;
        Ok(Box::new(AvrilScorer(out, self.reading)))
    }
}

/// A trained model read another way, borrowed (one fit, several readings: the selection's
/// reading grid).
pub struct AvrilReading<'a> {
    /// The trained model.
    pub model: &'a AvrilModel,
    /// Its reading.
    pub reading: RewardReading,
}

impl Scorer for AvrilReading<'_> {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        Ok(self.model.score_trace(episode, self.reading)?)
    }

    fn note(&self) -> String {
        format!("reading {}", self.reading.name())
    }
}

impl Scorer for AvrilScorer {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        Ok(self.0.model.score_trace(episode, self.1)?)
    }

    fn note(&self) -> String {
        format!(
            "best epoch {} of {}{}",
            self.0.best_epoch,
            self.0.history.val.len(),
            if self.0.stopped_early {
                ", early stop"
            } else {
                ""
            }
        )
    }

    fn avril(&self) -> Option<&TrainOutcome> {
        Some(&self.0)
    }
}
