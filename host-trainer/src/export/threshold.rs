//! How the normal validation scores of a detector become the one alarm threshold θ a device
//! blob carries (the alarm fires when the window mean r_a drops below θ). Normal episodes only.
//!
//! The per-step thresholds of the pipeline's alarm study (one θ per window end step,
//! `experiment::evaluate::per_step_thresholds`) are an analysis, not something a device holds.

use serde::{Deserialize, Serialize};

use crate::alarm::calibrate_threshold;
use crate::metrics::{window_scores, MetricError};

/// The rule from normal scores to θ at a target false-alarm rate (one, used by the pipeline's
/// blobs, `export` and `quant-report`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdPolicy {
    /// At most the rate of normal episodes have any window below θ: the device's alarm
    /// latches, so this is the false-alarm rate an operator sees (`export`, the pipeline's
    /// blobs and its per-episode operating points).
    EpisodeMinimum,
}

impl ThresholdPolicy {
    /// θ from the per-step scores of normal episodes, windows of `window` steps, target rate
    /// `far`. An episode without a full window contributes nothing.
    pub fn calibrate(
        self,
        normal: &[Vec<f64>],
        window: usize,
        far: f64,
    ) -> Result<f64, MetricError> {
        let values: Vec<f64> = match self {
            ThresholdPolicy::EpisodeMinimum => normal
                .iter()
                .filter_map(|s| window_scores(s, window).into_iter().reduce(f64::min))
                .collect(),
        };
        calibrate_threshold(&values, far)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_minimum_by_hand() {
        // 20 episodes: 19 flat at 1.0, one with a single low step (its windows touching it dip).
        let mut normal = vec![vec![1.0; 10]; 19];
        let mut dip = vec![1.0; 10];
        dip[5] = -2.0;
        normal.push(dip);
        // Episode minima: 19 × 1.0 and one 0.0 → at 5 % (k = 1) θ = 1.0: only the dip alarms.
        let e = ThresholdPolicy::EpisodeMinimum
            .calibrate(&normal, 3, 0.05)
            .unwrap();
        assert_eq!(e, 1.0);
        // At 1 % of 20 episodes (k = 0) θ is the lowest minimum: no episode alarms.
        let low = ThresholdPolicy::EpisodeMinimum
            .calibrate(&normal, 3, 0.01)
            .unwrap();
        assert_eq!(low, 0.0);
        // Too short for a window: nothing to calibrate on.
        assert!(ThresholdPolicy::EpisodeMinimum
            .calibrate(&[vec![1.0]], 3, 0.05)
            .is_err());
    }
}
