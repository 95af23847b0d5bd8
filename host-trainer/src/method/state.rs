//! What a per-step detector reads at step t: the observation o_t alone, a Markov state that
//! adds its motion, (o_t, o_t − o_{t−1}), or one that adds its acceleration too,
//! (o_t, Δo_t, Δo_t − Δo_{t−1}).
//!
//! One observation is not a state: a joint that has stopped and one that moves through the
//! same pose look alike. The difference to the previous observation carries the velocity the
//! IRL model assumes a state has. At an episode's first step there is no previous observation;
//! its difference is zero (o_{−1} := o_0), which is what the device does while it warms up.
//! A torque acts on accelerations first; the second difference is zero until two previous
//! observations exist (steps 0 and 1), so warm-up never reads as a jolt; the device builds
//! the same state (detector-core's `InputKind::ObservationDelta2`).

use serde::{Deserialize, Serialize};

use crate::dataset::{Episode, OBS_DIM};
use crate::stats::ColumnMoments;

/// The input of a per-step detector.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Hash, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum StateKind {
    /// o_t (the paper's input).
    #[default]
    Observation,
    /// (o_t, o_t − o_{t−1}), the difference zero at step 0.
    ObservationDelta,
    /// (o_t, Δo_t, Δo_t − Δo_{t−1}): the second difference zero at steps 0 and 1.
    ObservationDelta2,
}

impl StateKind {
    /// Values per state.
    pub fn dim(self) -> usize {
        match self {
            StateKind::Observation => OBS_DIM,
            StateKind::ObservationDelta => 2 * OBS_DIM,
            StateKind::ObservationDelta2 => 3 * OBS_DIM,
        }
    }

    /// The device blob's name for this input.
    pub fn input_kind(self) -> detector_core::InputKind {
        match self {
            StateKind::Observation => detector_core::InputKind::Observation,
            StateKind::ObservationDelta => detector_core::InputKind::ObservationDelta,
            StateKind::ObservationDelta2 => detector_core::InputKind::ObservationDelta2,
        }
    }

    /// Config and file name.
    pub fn name(self) -> &'static str {
        match self {
            StateKind::Observation => "observation",
            StateKind::ObservationDelta => "observation_delta",
            StateKind::ObservationDelta2 => "observation_delta2",
        }
    }

    /// The state of step t of `obs` (t < obs.len()), written into `out` (`dim()` values).
    pub fn state_at(self, obs: &[[f32; OBS_DIM]], t: usize, out: &mut Vec<f32>) {
        out.clear();
        let Some(o) = obs.get(t) else {
            return;
        };
        out.extend_from_slice(o);
        if self == StateKind::Observation {
            return;
        }
        let prev = t.checked_sub(1).and_then(|p| obs.get(p)).unwrap_or(o);
        out.extend(o.iter().zip(prev).map(|(a, b)| a - b));
        if self == StateKind::ObservationDelta2 {
            match t.checked_sub(2).and_then(|p| obs.get(p)) {
                Some(prev2) => out.extend(
                    o.iter()
                        .zip(prev)
                        .zip(prev2)
                        .map(|((a, b), c)| (a - b) - (b - c)),
                ),
                None => out.extend([0.0; OBS_DIM]),
            }
        }
    }

    /// The state of every step of an episode.
    pub fn states(self, episode: &Episode) -> Vec<Vec<f32>> {
        self.states_upto(episode, usize::MAX)
    }

    /// The state of each of the first `steps` steps of an episode (a state reads only its
    /// step and the two before, so these are the first `steps` of [`StateKind::states`]).
    pub fn states_upto(self, episode: &Episode, steps: usize) -> Vec<Vec<f32>> {
        (0..episode.exo.len().min(steps))
            .map(|t| {
                let mut s = Vec::with_capacity(self.dim());
                self.state_at(&episode.exo, t, &mut s);
                s
            })
            .collect()
    }
}

/// Per-value standardisation z = (x − mean) / std fitted on training states, as
/// scikit-learn's `StandardScaler` (population std; a constant value keeps std 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardiser {
    /// Means.
    pub mean: Vec<f64>,
    /// Standard deviations (1 where a value is constant).
    pub std: Vec<f64>,
}

impl Standardiser {
    /// Fits on rows of equal length (none: an empty standardiser).
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a [f32]>) -> Self {
        let moments = ColumnMoments::from_rows(rows);
        let std = moments
            .population_variances()
            .into_iter()
            .map(|var| if var > 1e-24 { var.sqrt() } else { 1.0 })
            .collect();
        Self {
            mean: moments.means(),
            std,
        }
    }

    /// The standardised row.
    pub fn apply(&self, row: &[f32]) -> Vec<f64> {
        row.iter()
            .zip(self.mean.iter().zip(&self.std))
            .map(|(&v, (m, s))| (f64::from(v) - m) / s)
            .collect()
    }
}

/// The normality score of each of the first `steps` steps of `episode` (`usize::MAX`: every
/// step): `anomaly` of its standardised state, negated; −∞ (most anomalous) where the state is
/// not finite or `anomaly` gives no finite value.
pub fn score_steps(
    kind: StateKind,
    standardiser: &Standardiser,
    episode: &Episode,
    steps: usize,
    anomaly: impl Fn(&[f64]) -> Option<f64>,
) -> Vec<f64> {
    kind.states_upto(episode, steps)
        .iter()
        .map(|s| {
            let x = standardiser.apply(s);
            x.iter()
                .all(|v| v.is_finite())
                .then(|| anomaly(&x))
                .flatten()
                .filter(|a| a.is_finite())
                .map_or(f64::NEG_INFINITY, |a| -a)
        })
        .collect()
}

/// The standardised states of every step of `episodes`, with the standardiser fitted on them.
pub fn standardised_states(kind: StateKind, episodes: &[Episode]) -> (Standardiser, Vec<Vec<f64>>) {
    let raw: Vec<Vec<f32>> = episodes.iter().flat_map(|e| kind.states(e)).collect();
    let st = Standardiser::fit(raw.iter().map(Vec::as_slice));
    let rows = raw.iter().map(|r| st.apply(r)).collect();
    (st, rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delta_state_is_zero_at_step_0_then_the_difference() {
        let mut o = [[0f32; OBS_DIM]; 3];
        o[0][0] = 1.0;
        o[1][0] = 1.5;
        o[2][0] = 0.5;
        let mut s = Vec::new();
        StateKind::ObservationDelta.state_at(&o, 0, &mut s);
        assert_eq!(s.len(), 2 * OBS_DIM);
        assert_eq!((s[0], s[OBS_DIM]), (1.0, 0.0));
        StateKind::ObservationDelta.state_at(&o, 2, &mut s);
        assert_eq!((s[0], s[OBS_DIM]), (0.5, -1.0));
        StateKind::Observation.state_at(&o, 1, &mut s);
        assert_eq!(s.as_slice(), &o[1][..]);
        StateKind::Observation.state_at(&o, 7, &mut s);
        assert!(s.is_empty());
    }

    #[test]
    fn second_difference_waits_for_two_previous_observations() {
        let mut o = [[0f32; OBS_DIM]; 4];
        for (t, v) in [1.0, 1.5, 3.0, 3.0].into_iter().enumerate() {
            o[t][2] = v;
        }
        let mut s = Vec::new();
        let k = StateKind::ObservationDelta2;
        let at = |t: usize, s: &mut Vec<f32>| {
            k.state_at(&o, t, s);
            assert_eq!(s.len(), 3 * OBS_DIM);
            (s[2], s[OBS_DIM + 2], s[2 * OBS_DIM + 2])
        };
        assert_eq!(at(0, &mut s), (1.0, 0.0, 0.0));
        assert_eq!(at(1, &mut s), (1.5, 0.5, 0.0));
        assert_eq!(at(2, &mut s), (3.0, 1.5, 1.0));
        assert_eq!(at(3, &mut s), (3.0, 0.0, -1.5));
        // The first two parts are the Markov state's.
        let mut d = Vec::new();
        StateKind::ObservationDelta.state_at(&o, 3, &mut d);
        k.state_at(&o, 3, &mut s);
        assert_eq!(&s[..2 * OBS_DIM], d.as_slice());
        assert_eq!(k.input_kind(), detector_core::InputKind::ObservationDelta2);
        // The device builds the same state from the same observations.
        let device =
            detector_core::owned::episode_states(detector_core::InputKind::ObservationDelta2, &o);
        let host: Vec<f32> = (0..o.len())
            .flat_map(|t| {
                k.state_at(&o, t, &mut s);
                s.clone()
            })
            .collect();
        assert_eq!(host, device);
    }

    #[test]
    fn standardiser_matches_population_moments() {
        let rows = [vec![1.0f32, 5.0], vec![3.0, 5.0]];
        let st = Standardiser::fit(rows.iter().map(Vec::as_slice));
        assert_eq!(st.mean, vec![2.0, 5.0]);
        assert_eq!(st.std, vec![1.0, 1.0]);
        assert_eq!(st.apply(&[3.0, 6.0]), vec![1.0, 1.0]);
    }

    #[test]
    fn standardiser_fit_is_pinned_bit_for_bit() {
        // The values the one-pass f64 fit has always given (a longer row is cut to the first's
        // width); column 2's variance, about 3.1e-15, is over the 1e-24 guard and kept.
        let rows = [
            vec![0.1f32, -2.5, 1.0, 3.0],
            vec![0.7, 1.25, 1.000_000_1, 3.0],
            vec![0.3, 4.0, 1.0, 3.0, 99.0],
        ];
        let st = Standardiser::fit(rows.iter().map(Vec::as_slice));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&st.mean),
            [
                0x3fd7_7777_7800_0000,
                0x3fed_5555_5555_5555,
                0x3ff0_0000_0aaa_aaab,
                0x4008_0000_0000_0000
            ]
        );
        assert_eq!(
            bits(&st.std),
            [
                0x3fcf_edc6_6a24_c367,
                0x4005_4fff_552a_9d51,
                0x3e6d_eeea_1168_3f49,
                0x3ff0_0000_0000_0000
            ]
        );
    }
}
