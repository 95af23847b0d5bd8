//! The normal-only criterion: the held-out normal episodes with their edits ([`Holdout`]),
//! AUC_a of held-out against edited windows under one fitted candidate, each candidate's
//! result, and the best of a grid.
//!
//! With `[selection] operating_point_weight` w > 0 the criterion also asks what a deployed
//! monitor needs (rule 17 in docs/detection.md): the threshold is calibrated on the validation normal
//! episodes for a per-episode false-alarm rate (`operating_point_far`, the pipeline's own
//! [`ThresholdPolicy`]), and the share of edited held-out episodes that alarm within
//! `alarm.horizon` steps of t₀ is the edit's detection; the value is (1 − w)·mean edit AUC_a
//! + w·mean edit detection. At w = 0 nothing of it is computed and the value is the AUC_a mean.

use serde::{Deserialize, Serialize};
use sim_host::Task;

use super::edit::Edit;
use super::grid::Choice;
use crate::alarm::{detection_rate, detections};
use crate::avril::train_avril;
use crate::dataset::Episode;
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::{avril_config, detection_method, Method};
use crate::export::threshold::ThresholdPolicy;
use crate::method::avril::AvrilReading;
use crate::method::ocsvm::OcSvmSection;
use crate::method::{MethodError, NormalEpisodes, Scorer};
use crate::metrics::{auc_a, FaultyScores};
use crate::stats;

/// One candidate's criterion.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CandidateResult {
    /// What it sets.
    pub choice: Choice,
    /// Its label.
    pub label: String,
    /// Mean AUC_a over the edits (`None`: the fit or the scoring failed, with the reason).
    pub criterion: Option<f64>,
    /// AUC_a per edit.
    pub per_edit: Vec<(Edit, f64)>,
    /// Share of the edited episodes detected within the horizon at the calibrated threshold,
    /// per edit (empty unless `selection.operating_point_weight` > 0).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_edit_detection: Vec<(Edit, f64)>,
    /// Why it could not be assessed.
    pub error: Option<String>,
    /// The mean criterion of this fit and its seed refits, for the candidates the second step
    /// refitted (it chooses among them by this).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_mean: Option<f64>,
}

/// The held-out normal episodes with their edits, made once per task and read by every
/// candidate (an edit depends on the episodes only, not on the candidate).
pub struct Holdout {
    episodes: NormalEpisodes,
    /// Per edit of `selection.edits`, in that order: every held-out episode edited from every
    /// t₀ ∈ 1..=T (the next episode, cyclically, the donor), with its t₀.
    edited: Vec<Vec<(u32, Episode)>>,
    /// The validation normal episodes the operating-point term calibrates its threshold on
    /// (`None` when the term is off).
    calibration: Option<NormalEpisodes>,
}

impl Holdout {
    /// `episodes` and their edits under `cfg`'s edits and latest injection step; `val`, the
    /// validation normals, is kept for the operating-point term when it is on.
    pub fn new(cfg: &PipelineConfig, episodes: NormalEpisodes, val: &NormalEpisodes) -> Self {
        let t_max = cfg.protocol.latest_injection;
        let edited = cfg
            .selection
            .edits
            .iter()
            .map(|&edit| {
                let mut out = Vec::new();
                for (i, ep) in episodes.iter().enumerate() {
                    let donor = &episodes[(i + 1) % episodes.len()];
                    for t0 in 1..=t_max {
                        out.push((t0, edit.apply(ep, donor, t0 as usize)));
                    }
                }
                out
            })
            .collect();
        let calibration = (cfg.selection.operating_point_weight > 0.0).then(|| val.clone());
        Self {
            episodes,
            edited,
            calibration,
        }
    }
}

/// One candidate's measurements: AUC_a per edit and, when the operating-point term is on,
/// the detection per edit.
struct Measured {
    per_edit: Vec<(Edit, f64)>,
    per_edit_detection: Vec<(Edit, f64)>,
}

/// AUC_a of the held-out episodes against each of their edits under a fitted scorer, and
/// with the operating-point term on, each edit's detection at the calibrated threshold.
///
/// AUC_a reads the windows at t ∈ 1..=T only: steps up to T + window − 1 of a normal
/// episode, t₀ .. t₀ + window − 1 of one edited from t₀. So only those prefixes are scored
/// (`Scorer::score_prefix`, value for value the full scores' first steps); the detection
/// reads the windows ending up to t₀ + horizon − 1, and the calibration whole episodes.
fn criterion(
    cfg: &PipelineConfig,
    scorer: &dyn Scorer,
    holdout: &Holdout,
) -> Result<Measured, ExperimentError> {
    let t_max = cfg.protocol.latest_injection;
    let window = cfg.protocol.window;
    let horizon = cfg.alarm.horizon;
    let normal: Vec<Vec<f64>> = holdout
        .episodes
        .iter()
        .map(|e| scorer.score_prefix(e, t_max as usize + window))
        .collect::<Result<_, _>>()?;
    let threshold = match &holdout.calibration {
        None => None,
        Some(val) => {
            let scores: Vec<Vec<f64>> = val
                .iter()
                .map(|e| scorer.score(e))
                .collect::<Result<_, _>>()?;
            let far = cfg.selection.operating_point_far;
            Some(ThresholdPolicy::EpisodeMinimum.calibrate(&scores, window, far)?)
        }
    };
    let prefix = match threshold {
        None => window,
        Some(_) => window.max(horizon),
    };
    let mut per_edit = Vec::new();
    let mut per_edit_detection = Vec::new();
    for (&edit, episodes) in cfg.selection.edits.iter().zip(&holdout.edited) {
        let edited: Vec<FaultyScores> = episodes
            .iter()
            .map(|(t0, e)| {
                Ok(FaultyScores {
                    injection_step: *t0,
                    scores: scorer.score_prefix(e, *t0 as usize + prefix)?,
                })
            })
            .collect::<Result<_, MethodError>>()?;
        let a = auc_a(&normal, &edited, 1..=t_max, window)?;
        per_edit.push((edit, a.mean));
        if let Some(theta) = threshold {
            let found = detections(&edited, theta, window);
            per_edit_detection.push((edit, detection_rate(&found, horizon).unwrap_or(0.0)));
        }
    }
    Ok(Measured {
        per_edit,
        per_edit_detection,
    })
}

/// The record of one candidate from its criterion (or why it has none).
fn candidate_result(
    cfg: &PipelineConfig,
    choice: &Choice,
    run: Result<Measured, ExperimentError>,
) -> CandidateResult {
    let mean = |v: &[(Edit, f64)]| stats::mean(&v.iter().map(|p| p.1).collect::<Vec<_>>());
    match run {
        Ok(m) => CandidateResult {
            criterion: Some(match m.per_edit_detection.is_empty() {
                true => mean(&m.per_edit),
                false => {
                    let w = cfg.selection.operating_point_weight;
                    (1.0 - w) * mean(&m.per_edit) + w * mean(&m.per_edit_detection)
                }
            }),
            choice: choice.clone(),
            label: choice.label(),
            per_edit: m.per_edit,
            per_edit_detection: m.per_edit_detection,
            error: None,
            seed_mean: None,
        },
        Err(e) => failed(choice, e.to_string()),
    }
}

/// The record of a candidate that could not be assessed. It keeps the message: a run folder
/// holds text, not error values.
fn failed(choice: &Choice, error: String) -> CandidateResult {
    CandidateResult {
        choice: choice.clone(),
        label: choice.label(),
        criterion: None,
        per_edit: Vec::new(),
        per_edit_detection: Vec::new(),
        error: Some(error),
        seed_mean: None,
    }
}

/// The selection seed: the pipeline's, not a round's (every round uses the choice).
fn selection_seed(c: &PipelineConfig) -> u64 {
    c.protocol.seed ^ 0x5345_4c45_4354
}

/// The seed a candidate is fitted with: the selection seed, or for its r-th seed refit the
/// selection seed mixed with r (so refits differ from the fit and from each other).
pub(super) fn fit_seed(c: &PipelineConfig, choice: &Choice) -> u64 {
    let s = selection_seed(c);
    match choice.seed_refit {
        None => s,
        Some(r) => s ^ u64::from(r).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    }
}

/// The criterion of one candidate: fit on `fit` (early stop on `val`), AUC_a of the held-out
/// episodes against their edits. A seed ensemble of n is fitted at the candidate's seed and at
/// its first n − 1 refits' seeds, and scored by the mean of the n scores.
pub fn assess_candidate(
    cfg: &PipelineConfig,
    task: Task,
    method: Method,
    choice: &Choice,
    fit: &NormalEpisodes,
    val: &NormalEpisodes,
    holdout: &Holdout,
) -> CandidateResult {
    let c = choice.apply(cfg, task, method);
    let members: Vec<Choice> = match choice.seed_ensemble {
        None => vec![choice.clone()],
        Some(n) => (0..n)
            .map(|r| Choice {
                seed_ensemble: None,
                seed_refit: (r > 0).then_some(r),
                ..choice.clone()
            })
            .collect(),
    };
    let fitted: Result<Vec<Box<dyn Scorer>>, ExperimentError> = (members.iter())
        .map(|m| {
            detection_method(&c, task, method, fit_seed(&c, m))
                .fit(fit, val)
                .map_err(ExperimentError::from)
        })
        .collect();
    let run = fitted.and_then(|mut scorers| match scorers.len() {
        1 => criterion(cfg, &*scorers.remove(0), holdout),
        _ => criterion(cfg, &MeanScorer(scorers), holdout),
    });
    candidate_result(cfg, choice, run)
}

/// The step-by-step mean of several fitted scorers' scores (a seed ensemble).
struct MeanScorer(Vec<Box<dyn Scorer>>);

impl Scorer for MeanScorer {
    fn score(&self, episode: &Episode) -> Result<Vec<f64>, MethodError> {
        self.score_prefix(episode, usize::MAX)
    }

    fn score_prefix(&self, episode: &Episode, steps: usize) -> Result<Vec<f64>, MethodError> {
        let mut sum: Option<Vec<f64>> = None;
        for s in &self.0 {
            let v = s.score_prefix(episode, steps)?;
            sum = Some(match sum {
                None => v,
                Some(acc) => acc.iter().zip(&v).map(|(a, b)| a + b).collect(),
            });
        }
        let n = self.0.len() as f64;
        Ok(sum.unwrap_or_default().into_iter().map(|x| x / n).collect())
    }

    fn note(&self) -> String {
        format!("mean of {} fits", self.0.len())
    }
}

/// The criteria of a signed poly OC-SVM candidate and of the |f| reading's candidate with the
/// same SVM section: one SVM fit read both ways (the fit does not depend on the reading, and
/// the SMO is most of these candidates' cost). Gives exactly what [`assess_candidate`] gives
/// each (`detection_method` builds the same section).
pub(super) fn assess_readings(
    cfg: &PipelineConfig,
    task: Task,
    choice: &Choice,
    fit: &NormalEpisodes,
    holdout: &Holdout,
) -> [CandidateResult; 2] {
    let c = choice.apply(cfg, task, Method::OcSvm);
    let section = OcSvmSection {
        seed: fit_seed(&c, choice),
        ..c.ocsvm.clone()
    };
    match section.fit_readings(fit) {
        Ok([signed, absolute]) => {
            [signed, absolute].map(|s| candidate_result(cfg, choice, criterion(cfg, &s, holdout)))
        }
        Err(e) => [failed(choice, e.to_string()), failed(choice, e.to_string())],
    }
}

/// The criteria of AVRIL candidates that differ in their reading of the posterior only: one
/// training read every way (training does not read it). Gives exactly what
/// [`assess_candidate`] gives each.
pub(super) fn assess_avril_readings(
    cfg: &PipelineConfig,
    task: Task,
    method: Method,
    choices: &[&Choice],
    fit: &NormalEpisodes,
    val: &NormalEpisodes,
    holdout: &Holdout,
) -> Vec<CandidateResult> {
    let Some(first) = choices.first() else {
        return Vec::new();
    };
    let c = first.apply(cfg, task, method);
    let trained = train_avril(
        &avril_config(&c, task, method, fit_seed(&c, first)),
        fit,
        val,
    );
    choices
        .iter()
        .map(|choice| match &trained {
            Ok(out) => {
                let reading = choice.apply(cfg, task, method).avril.train.reading;
                let scorer = AvrilReading {
                    model: &out.model,
                    reading,
                };
                candidate_result(cfg, choice, criterion(cfg, &scorer, holdout))
            }
            Err(e) => failed(choice, e.to_string()),
        })
        .collect()
}

/// The index of the best candidate (highest criterion, the earliest on ties; 0 when none
/// could be assessed).
pub fn best(results: &[CandidateResult]) -> usize {
    let mut best: Option<(usize, f64)> = None;
    for (i, r) in results.iter().enumerate() {
        if let Some(v) = r.criterion {
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((i, v));
            }
        }
    }
    best.map_or(0, |b| b.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_takes_the_highest_and_the_first_on_ties() {
        let r = |v: Option<f64>| CandidateResult {
            choice: Choice::default(),
            label: String::new(),
            criterion: v,
            per_edit: Vec::new(),
            per_edit_detection: Vec::new(),
            error: None,
            seed_mean: None,
        };
        assert_eq!(best(&[r(Some(0.6)), r(Some(0.8)), r(Some(0.8))]), 1);
        assert_eq!(best(&[r(None), r(Some(0.5))]), 1);
        assert_eq!(best(&[r(None)]), 0);
    }

    #[test]
    fn seed_refits_fit_at_seeds_of_their_own() {
        let cfg = PipelineConfig::quick();
        let at = |r| {
            fit_seed(
                &cfg,
                &Choice {
                    seed_refit: r,
                    ..Choice::default()
                },
            )
        };
        assert_eq!(at(None), selection_seed(&cfg));
        let seeds = [at(None), at(Some(1)), at(Some(2)), at(Some(3))];
        for (i, a) in seeds.iter().enumerate() {
            assert!(!seeds[..i].contains(a), "{seeds:?}");
        }
    }
}
