//! Model selection without faults: every choice a method has — AVRIL's prior (a, b), contrast
//! weight κ and input state; k; ν and γ; the LSTM width; every per-step method's input state —
//! is made by one criterion that reads normal episodes only.
//!
//! **The criterion.** Each candidate is fitted on normal training episodes (early-stopped on
//! the validation episodes) and scored on held-out normal episodes and on *synthetic
//! anomalies* made from those same held-out episodes by editing their observations from a step
//! t₀ ∈ 1..=T on ([`Edit`], at graded severities, `[selection] edits`): a mix with another
//! episode's observation at the same step (weight 1: a jump onto its trajectory; 0.5, 0.2: a
//! point between two normal states), a time warp (the rest played at 2 × or 1.25 × speed). The
//! faint ones keep the criterion from saturating where every candidate catches the strong ones.
//! None is a simulated fault kind (no torque is touched, no sensor fault of the fault library
//! is imitated), and none is the Gaussian perturbation AVRIL's contrast term trains against.
//! The criterion value is AUC_a (Eq. 7, the evaluation's own metric and windows) of held-out
//! normal windows against edited windows, averaged over the edits. The highest value wins;
//! ties go to the earlier candidate, and each grid lists the configured value first.
//!
//! **Normal data only, by type.** [`select_task`] receives [`NormalEpisodes`] and nothing else
//! of a task: it cannot see a faulty episode. The pipeline runs it once per task, before any
//! round, on round 0's split (so slices of one protocol select alike), and records every
//! candidate's value in the run folder. The held-out episodes are the last
//! `holdout_episodes` of round 0's training episodes; the rounds' held-out normal sets may
//! overlap them (normal data only; the same for every method).

//!
//! The stage's parts: [`grid`] (the candidates), [`edit`] (the synthetic anomalies),
//! [`criterion`] (the held-out episodes and the value of one candidate), [`schedule`] (the
//! work list over every task's candidates), [`checkpoint`] (its finished units on disk, for
//! resuming); this file holds the configuration section, the records and their CSV.

mod checkpoint;
mod criterion;
mod edit;
mod grid;
mod schedule;

use serde::{Deserialize, Serialize};
use sim_host::Task;

pub use checkpoint::Checkpoint;
pub use criterion::{assess_candidate, best, CandidateResult, Holdout};
pub use edit::Edit;
pub use grid::{candidates, Choice};
pub use schedule::{select_task, select_tasks, TaskEpisodes};

use super::config::PipelineConfig;
use super::evaluate::Method;
use crate::avril::RewardReading;
use crate::csv_text::{self, Quoted, Shortest};
use crate::error::ConfigError;
use crate::method::StateKind;
use crate::stats;

/// The selection stage's configuration: on/off, the held-out size and the grids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionSection {
    /// Select (`false`: every method runs with its configured values).
    pub enabled: bool,
    /// Normal training episodes held out to compute the criterion.
    pub holdout_episodes: usize,
    /// Input states tried by AVRIL and every per-step baseline.
    pub states: Vec<StateKind>,
    /// Beta priors (a, b) tried by AVRIL Beta, after the task's configured prior.
    pub avril_beta_priors: Vec<(f64, f64)>,
    /// Contrast weights κ tried by AVRIL Beta and AVRIL N(0, 1).
    pub avril_contrast_weights: Vec<f64>,
    /// Smallest σ of a multi-scale contrast (σ log-uniform on [this, `contrast_noise`]) tried
    /// by AVRIL Beta and AVRIL N(0, 1), after the configured scale(s).
    pub avril_contrast_noise_min: Vec<f64>,
    /// Shares of motion-shuffled contrast rows (`contrast_motion_shuffle`) tried by AVRIL Beta
    /// and AVRIL N(0, 1) on the Markov state, after the configured share.
    pub avril_contrast_motion_shuffle: Vec<f64>,
    /// Readings of the reward posterior tried by AVRIL Beta and AVRIL N(0, 1), after the
    /// configured one (one fit serves them all).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub avril_readings: Vec<RewardReading>,
    /// Hidden layer widths tried by AVRIL Beta and AVRIL N(0, 1) in a second step, at the
    /// first step's choice (the grid above is searched at the configured width): the width
    /// step. Each must fit the device (`detector-core`'s layer capacity). Empty by default
    /// (rule 7 in docs/detection.md: 32 × 32 lost to 64 × 64 on both tasks).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub avril_hidden: Vec<Vec<usize>>,
    /// Shares of perturbed components per contrast row (`contrast_dim_share`) tried by AVRIL
    /// Beta and AVRIL N(0, 1) in the same second step, each alone at the first step's choice.
    /// Empty by default (rule 8 in docs/detection.md).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub avril_contrast_dim_share: Vec<f64>,
    /// Smallest contrast scales σ_min tried by AVRIL Beta and AVRIL N(0, 1) in the same second
    /// step, each alone at the first step's choice (finer than the grid's
    /// `avril_contrast_noise_min`). Empty by default (rule 9 in docs/detection.md).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub avril_contrast_noise_min_refine: Vec<f64>,
    /// Weight-average decays (`[avril.train] weight_average`) tried by AVRIL Beta and AVRIL
    /// N(0, 1) in the same second step, each alone at the first step's choice (rule 11).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub avril_weight_average: Vec<f64>,
    /// k values of the locally scaled contrast (`[avril.train] contrast_local_k`) tried by
    /// AVRIL Beta and AVRIL N(0, 1) in the same second step, each alone at the first step's
    /// choice (rule 14).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub avril_contrast_local_k: Vec<usize>,
    /// How many of each AVRIL method's best grid candidates the second step refits at other
    /// seeds, with any second-step candidate among that many best of all (the seed-averaged
    /// choice; 0 switches it off). Rule 10 in docs/detection.md: 2 (3 took the quick pipeline over 5
    /// minutes).
    #[serde(skip_serializing_if = "is_seed_refit_top")]
    pub avril_seed_refit_top: usize,
    /// How many more seeds each of them is fitted at; the choice is the best mean over its
    /// 1 + this many fits (0 switches it off). Rule 10: 2.
    #[serde(skip_serializing_if = "is_seed_refits")]
    pub avril_seed_refits: usize,
    /// Also measure each refitted candidate's seed ensemble: the criterion of the mean score of
    /// its 1 + `avril_seed_refits` fits (refitted again, the same models), as a row of its own
    /// that is never chosen. Off by default (it costs those fits once more).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub avril_seed_ensemble: bool,
    /// k tried by the k-NN distance.
    pub knn_k: Vec<usize>,
    /// ν tried by every One-class SVM.
    pub ocsvm_nu: Vec<f64>,
    /// Multiples of γ "scale" tried by the RBF One-class SVM.
    pub ocsvm_rbf_gamma_factor: Vec<f64>,
    /// LSTM hidden widths tried by the LSTM-AE.
    pub lstm_hidden: Vec<usize>,
    /// The synthetic edits (and their severities) the criterion averages over.
    pub edits: Vec<Edit>,
    /// Weight w of the operating-point term: the criterion is (1 − w)·mean edit AUC_a +
    /// w·mean edit detection within `alarm.horizon` steps at the threshold calibrated on the
    /// validation normals for `operating_point_far` per episode. 0 (the default) is the edit
    /// AUC_a alone, and nothing of the term is computed (rule 17 in docs/detection.md).
    #[serde(skip_serializing_if = "is_zero")]
    pub operating_point_weight: f64,
    /// The per-episode false-alarm rate that term's threshold is calibrated for.
    #[serde(skip_serializing_if = "is_operating_point_far")]
    pub operating_point_far: f64,
}

/// The seed-averaged choice's defaults (rule 10). They are left out of a written configuration
/// at these values, so the resume key of a run of the defaults is the one written before the
/// step existed, and the units of the paper profile's selection stay valid.
const SEED_REFIT_TOP: usize = 2;
const SEED_REFITS: usize = 2;

fn is_seed_refit_top(n: &usize) -> bool {
    *n == SEED_REFIT_TOP
}

fn is_seed_refits(n: &usize) -> bool {
    *n == SEED_REFITS
}

/// The operating-point term's default rate (the 1 %), left out of a written
/// configuration like the term's weight at 0, so resume keys written before it stay valid.
const OPERATING_POINT_FAR: f64 = 0.01;

fn is_zero(w: &f64) -> bool {
    *w == 0.0
}

fn is_operating_point_far(far: &f64) -> bool {
    *far == OPERATING_POINT_FAR
}

impl Default for SelectionSection {
    fn default() -> Self {
        Self {
            enabled: true,
            holdout_episodes: 100,
            states: vec![
                StateKind::Observation,
                StateKind::ObservationDelta,
                StateKind::ObservationDelta2,
            ],
            avril_beta_priors: vec![(5.0, 1.5), (15.0, 1.5), (1.0, 1.0)],
            avril_contrast_weights: vec![1.0, 10.0, 30.0],
            avril_contrast_noise_min: vec![0.1, 0.03],
            avril_contrast_motion_shuffle: Vec::new(),
            avril_readings: Vec::new(),
            avril_hidden: Vec::new(),
            avril_contrast_dim_share: Vec::new(),
            avril_contrast_noise_min_refine: Vec::new(),
            avril_weight_average: Vec::new(),
            avril_contrast_local_k: Vec::new(),
            avril_seed_refit_top: SEED_REFIT_TOP,
            avril_seed_refits: SEED_REFITS,
            avril_seed_ensemble: false,
            knn_k: vec![1, 5, 20],
            ocsvm_nu: vec![0.01, 0.1, 0.5],
            ocsvm_rbf_gamma_factor: vec![0.1, 1.0, 10.0],
            lstm_hidden: vec![32, 64],
            edits: Edit::DEFAULT.to_vec(),
            operating_point_weight: 0.0,
            operating_point_far: OPERATING_POINT_FAR,
        }
    }
}

impl SelectionSection {
    /// Checks the grids are usable.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !self.enabled {
            return Ok(());
        }
        if self.holdout_episodes < 2 {
            return Err(ConfigError::domain(
                "selection.holdout_episodes must be at least 2",
            ));
        }
        if self
            .avril_beta_priors
            .iter()
            .any(|&(a, b)| !(a > 0.0 && b > 0.0))
        {
            return Err(ConfigError::domain(
                "selection.avril_beta_priors: a and b must be > 0",
            ));
        }
        if self.edits.is_empty() {
            return Err(ConfigError::domain(
                "selection.edits must name at least one edit",
            ));
        }
        for (i, e) in self.edits.iter().enumerate() {
            e.validate()?;
            if self.edits[..i].contains(e) {
                return Err(ConfigError::domain(format!(
                    "selection.edits lists {} twice",
                    e.name()
                )));
            }
        }
        if !(0.0..=1.0).contains(&self.operating_point_weight) {
            return Err(ConfigError::domain(
                "selection.operating_point_weight must be in [0, 1]",
            ));
        }
        if !(self.operating_point_far > 0.0 && self.operating_point_far < 1.0) {
            return Err(ConfigError::domain(
                "selection.operating_point_far must be in (0, 1)",
            ));
        }
        let max = detector_core::capacity::MAX_LAYER_WIDTH;
        if self
            .avril_hidden
            .iter()
            .any(|h| h.is_empty() || h.iter().any(|&w| w == 0 || w > max))
        {
            return Err(ConfigError::domain(format!(
                "selection.avril_hidden: every entry needs at least one layer, each 1..={max} wide"
            )));
        }
        if self.knn_k.contains(&0) || self.lstm_hidden.contains(&0) {
            return Err(ConfigError::domain(
                "selection.knn_k and lstm_hidden must be ≥ 1",
            ));
        }
        for (key, shares) in [
            (
                "avril_contrast_motion_shuffle",
                &self.avril_contrast_motion_shuffle,
            ),
            ("avril_contrast_dim_share", &self.avril_contrast_dim_share),
        ] {
            if shares.iter().any(|&f| !(f > 0.0 && f <= 1.0)) {
                return Err(ConfigError::domain(format!(
                    "selection.{key} must be in (0, 1]"
                )));
            }
        }
        if self.avril_contrast_local_k.contains(&0) {
            return Err(ConfigError::domain(
                "selection.avril_contrast_local_k must be ≥ 1 (0 is the unscaled contrast)",
            ));
        }
        if (self.avril_weight_average.iter()).any(|&d| !(d > 0.0 && d < 1.0)) {
            return Err(ConfigError::domain(
                "selection.avril_weight_average must be in (0, 1)",
            ));
        }
        if self.ocsvm_nu.iter().any(|&n| !(n > 0.0 && n <= 1.0)) {
            return Err(ConfigError::domain("selection.ocsvm_nu must be in (0, 1]"));
        }
        if self
            .ocsvm_rbf_gamma_factor
            .iter()
            .chain(&self.avril_contrast_weights)
            .chain(&self.avril_contrast_noise_min)
            .chain(&self.avril_contrast_noise_min_refine)
            .any(|&g| !(g.is_finite() && g > 0.0))
        {
            return Err(ConfigError::domain(
                "selection: γ factors, contrast weights and noise scales must be finite and > 0",
            ));
        }
        Ok(())
    }
}

/// The selection of one task × method: every candidate and the chosen one.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SelectionRecord {
    /// Task.
    pub task: String,
    /// Method.
    pub method: Method,
    /// Candidates in grid order.
    pub candidates: Vec<CandidateResult>,
    /// Index of the chosen candidate.
    pub chosen: usize,
}

impl SelectionRecord {
    /// The chosen candidate.
    pub fn choice(&self) -> Choice {
        self.candidates
            .get(self.chosen)
            .map(|c| c.choice.clone())
            .unwrap_or_default()
    }
}

/// The configuration each (task, method) runs with: `cfg` with the record's choice applied.
pub fn configured(
    cfg: &PipelineConfig,
    task: Task,
    method: Method,
    records: &[SelectionRecord],
) -> PipelineConfig {
    records
        .iter()
        .find(|r| r.task == task.name() && r.method == method)
        .map_or_else(|| cfg.clone(), |r| r.choice().apply(cfg, task, method))
}

/// Every record as CSV: `task,method,candidate,criterion,seed_mean,<edit>…,chosen,error`, one
/// column per edit of `edits`; when any candidate measured the operating-point term, its
/// parts follow the edits: `edit_auc`, `edit_detection` (the means) and `detection_<edit>…`.
pub fn selection_csv(records: &[SelectionRecord], edits: &[Edit]) -> String {
    let with_detection = (records.iter()).any(|r| {
        r.candidates
            .iter()
            .any(|c| !c.per_edit_detection.is_empty())
    });
    let detection_header = (edits.iter())
        .map(|e| format!("detection_{}", e.name()))
        .chain(["edit_auc".into(), "edit_detection".into()]);
    let header = ["task", "method", "candidate", "criterion", "seed_mean"]
        .map(String::from)
        .into_iter()
        .chain(edits.iter().map(|e| e.name()))
        .chain(detection_header.filter(|_| with_detection))
        .chain(["chosen", "error"].map(String::from));
    let part = |v: &[(Edit, f64)], e: Edit| v.iter().find(|p| p.0 == e).map(|p| Shortest(p.1));
    let mean = |v: &[(Edit, f64)]| {
        (!v.is_empty()).then(|| Shortest(stats::mean(&v.iter().map(|p| p.1).collect::<Vec<_>>())))
    };
    let rows = records.iter().flat_map(|r| {
        r.candidates
            .iter()
            .enumerate()
            .map(move |(i, c)| SelectionCsvRow {
                task: &r.task,
                method: r.method.key(),
                candidate: Quoted(&c.label),
                criterion: c.criterion.map(Shortest),
                seed_mean: c.seed_mean.map(Shortest),
                per_edit: edits.iter().map(|&e| part(&c.per_edit, e)).collect(),
                detection: match with_detection {
                    false => Vec::new(),
                    true => (edits.iter().map(|&e| part(&c.per_edit_detection, e)))
                        .chain([mean(&c.per_edit), mean(&c.per_edit_detection)])
                        .collect(),
                },
                chosen: i == r.chosen,
                error: Quoted(c.error.as_deref().unwrap_or("").replace('"', "'")),
            })
    });
    csv_text::to_string_unquoted(header, rows)
}

/// A row of `selection.csv`: the candidate's label and the error always quoted.
#[derive(Serialize)]
struct SelectionCsvRow<'a> {
    task: &'a str,
    method: &'static str,
    candidate: Quoted<&'a str>,
    criterion: Option<Shortest>,
    /// The mean over its seed refits (empty for a candidate not refitted).
    seed_mean: Option<Shortest>,
    /// One column per edit.
    per_edit: Vec<Option<Shortest>>,
    /// The operating-point term's columns (none when it is off).
    detection: Vec<Option<Shortest>>,
    chosen: bool,
    error: Quoted<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_out_of_range_or_listed_twice_are_refused() {
        assert!(Edit::Mix { weight: 0.0 }.validate().is_err());
        assert!(Edit::Mix { weight: 1.5 }.validate().is_err());
        assert!(Edit::TimeWarp { speed: 1.0 }.validate().is_err());
        assert!(Edit::TimeWarp { speed: f64::NAN }.validate().is_err());
        let mut s = SelectionSection::default();
        s.edits.push(Edit::Mix { weight: 0.5 });
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("mix_0.5 twice"));
        s.edits.clear();
        assert!(s.validate().is_err());
    }
}
