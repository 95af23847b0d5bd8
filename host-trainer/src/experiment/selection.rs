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

use serde::{Deserialize, Serialize};
use sim_host::Task;

use super::config::PipelineConfig;
use super::evaluate::{detection_method, Method};
use crate::avril::Prior;
use crate::dataset::Episode;
use crate::method::ocsvm::OcSvmSection;
use crate::method::{NormalEpisodes, Scorer, StateKind};
use crate::metrics::{auc_a, FaultyScores};
use crate::ocsvm::Gamma;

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
            knn_k: vec![1, 5, 20],
            ocsvm_nu: vec![0.01, 0.1, 0.5],
            ocsvm_rbf_gamma_factor: vec![0.1, 1.0, 10.0],
            lstm_hidden: vec![32, 64],
            edits: Edit::DEFAULT.to_vec(),
        }
    }
}

impl SelectionSection {
    /// Checks the grids are usable.
    pub fn validate(&self) -> Result<(), String> {
        if !self.enabled {
            return Ok(());
        }
        if self.holdout_episodes < 2 {
            return Err("selection.holdout_episodes must be at least 2".into());
        }
        if self
            .avril_beta_priors
            .iter()
            .any(|&(a, b)| !(a > 0.0 && b > 0.0))
        {
            return Err("selection.avril_beta_priors: a and b must be > 0".into());
        }
        if self.edits.is_empty() {
            return Err("selection.edits must name at least one edit".into());
        }
        for (i, e) in self.edits.iter().enumerate() {
            e.validate()?;
            if self.edits[..i].contains(e) {
                return Err(format!("selection.edits lists {} twice", e.name()));
            }
        }
        if self.knn_k.contains(&0) || self.lstm_hidden.contains(&0) {
            return Err("selection.knn_k and lstm_hidden must be ≥ 1".into());
        }
        if self
            .avril_contrast_motion_shuffle
            .iter()
            .any(|&f| !(f > 0.0 && f <= 1.0))
        {
            return Err("selection.avril_contrast_motion_shuffle must be in (0, 1]".into());
        }
        if self.ocsvm_nu.iter().any(|&n| !(n > 0.0 && n <= 1.0)) {
            return Err("selection.ocsvm_nu must be in (0, 1]".into());
        }
        if self
            .ocsvm_rbf_gamma_factor
            .iter()
            .chain(&self.avril_contrast_weights)
            .chain(&self.avril_contrast_noise_min)
            .any(|&g| !(g.is_finite() && g > 0.0))
        {
            return Err(
                "selection: γ factors, contrast weights and noise scales must be finite and > 0"
                    .into(),
            );
        }
        Ok(())
    }
}

/// One candidate: the values it sets (`None`: the configured value stays).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// Input state.
    pub state: Option<StateKind>,
    /// AVRIL prior.
    pub prior: Option<Prior>,
    /// AVRIL contrast weight κ.
    pub contrast_weight: Option<f64>,
    /// AVRIL's smallest contrast scale (`Some(None)`: one scale, σ).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_noise_min: Option<Option<f64>>,
    /// AVRIL's share of motion-shuffled contrast rows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_motion_shuffle: Option<f64>,
    /// k-NN k.
    pub k: Option<usize>,
    /// OC-SVM ν.
    pub nu: Option<f64>,
    /// RBF γ as a multiple of "scale".
    pub gamma_factor: Option<f64>,
    /// LSTM hidden width.
    pub lstm_hidden: Option<usize>,
}

impl Choice {
    /// `cfg` with this choice applied to `method` on `task`.
    pub fn apply(&self, cfg: &PipelineConfig, task: Task, method: Method) -> PipelineConfig {
        let mut c = cfg.clone();
        match method {
            Method::AvrilBeta | Method::AvrilNormal | Method::AvrilBetaPaper => {
                if let Some(s) = self.state {
                    c.avril.train.state = s;
                }
                if let Some(k) = self.contrast_weight {
                    c.avril.train.contrast_weight = k;
                }
                if let Some(m) = self.contrast_noise_min {
                    c.avril.train.contrast_noise_min = m;
                }
                if let Some(f) = self.contrast_motion_shuffle {
                    c.avril.train.contrast_motion_shuffle = f;
                }
                if let Some(p) = self.prior {
                    match (method, task) {
                        (Method::AvrilNormal, _) => c.avril.ablation_prior = p,
                        (_, Task::Door) => c.avril.door_prior = p,
                        (_, Task::Lift) => c.avril.lift_prior = p,
                    }
                }
            }
            Method::OcSvm | Method::OcSvmAbs | Method::OcSvmRbf => {
                let sec = if method == Method::OcSvmRbf {
                    &mut c.ocsvm_rbf
                } else {
                    &mut c.ocsvm
                };
                if let Some(s) = self.state {
                    sec.state = s;
                }
                if let Some(n) = self.nu {
                    sec.svm.nu = n;
                }
                if let Some(g) = self.gamma_factor {
                    sec.svm.gamma = if g == 1.0 {
                        Gamma::Scale
                    } else {
                        Gamma::ScaleTimes(g)
                    };
                }
            }
            Method::Knn => {
                if let Some(s) = self.state {
                    c.knn.state = s;
                }
                if let Some(k) = self.k {
                    c.knn.k = k;
                }
            }
            Method::Mahalanobis => {
                if let Some(s) = self.state {
                    c.mahalanobis.state = s;
                }
            }
            Method::LstmAe => {
                if let Some(h) = self.lstm_hidden {
                    c.lstm_ae.hidden = h;
                }
            }
        }
        c
    }

    /// A short label, e.g. `state=observation_delta k=5`.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(s) = self.state {
            parts.push(format!("state={}", s.name()));
        }
        match self.prior {
            Some(Prior::Beta { a, b }) => parts.push(format!("prior=Beta({a}, {b})")),
            Some(Prior::Normal { mean, sd }) => parts.push(format!("prior=N({mean}, {sd}²)")),
            None => {}
        }
        if let Some(k) = self.contrast_weight {
            parts.push(format!("κ={k}"));
        }
        if let Some(Some(m)) = self.contrast_noise_min {
            parts.push(format!("σ∈[{m}, max]"));
        }
        if let Some(f) = self.contrast_motion_shuffle {
            parts.push(format!("motion-shuffle={f}"));
        }
        if let Some(k) = self.k {
            parts.push(format!("k={k}"));
        }
        if let Some(n) = self.nu {
            parts.push(format!("ν={n}"));
        }
        if let Some(g) = self.gamma_factor {
            parts.push(format!("γ={g}×scale"));
        }
        if let Some(h) = self.lstm_hidden {
            parts.push(format!("hidden={h}"));
        }
        if parts.is_empty() {
            "configured".into()
        } else {
            parts.join(" ")
        }
    }
}

/// `first` then the values of `grid` that differ from it.
fn first_then<T: PartialEq + Copy>(first: T, grid: &[T]) -> Vec<T> {
    let mut v = vec![first];
    for &g in grid {
        if !v.contains(&g) {
            v.push(g);
        }
    }
    v
}

/// Every candidate of `method` on `task`, the configured values first. AVRIL with the paper's
/// loss is the paper's method as printed: it has one candidate.
pub fn candidates(cfg: &PipelineConfig, task: Task, method: Method) -> Vec<Choice> {
    let g = &cfg.selection;
    let mut out = Vec::new();
    let states = |configured: StateKind| first_then(configured, &g.states);
    match method {
        Method::AvrilBetaPaper => out.push(Choice::default()),
        Method::AvrilBeta | Method::AvrilNormal => {
            let a = &cfg.avril;
            let priors: Vec<Prior> = if method == Method::AvrilNormal {
                vec![a.ablation_prior]
            } else {
                let own = if task == Task::Door {
                    a.door_prior
                } else {
                    a.lift_prior
                };
                let grid: Vec<Prior> = g
                    .avril_beta_priors
                    .iter()
                    .map(|&(a, b)| Prior::Beta { a, b })
                    .collect();
                first_then(own, &grid)
            };
            // The configured scale(s) first; grid values at or above σ are not multi-scale.
            let grid: Vec<Option<f64>> = g
                .avril_contrast_noise_min
                .iter()
                .filter(|&&m| m < a.train.contrast_noise)
                .map(|&m| Some(m))
                .collect();
            let scales = first_then(a.train.contrast_noise_min, &grid);
            for s in states(a.train.state) {
                // Only the Markov state has a motion to shuffle.
                let shuffles = if s == StateKind::ObservationDelta {
                    first_then(
                        a.train.contrast_motion_shuffle,
                        &g.avril_contrast_motion_shuffle,
                    )
                } else {
                    vec![0.0]
                };
                for &p in &priors {
                    for k in first_then(a.train.contrast_weight, &g.avril_contrast_weights) {
                        for m in &scales {
                            for &f in &shuffles {
                                out.push(Choice {
                                    state: Some(s),
                                    prior: (method == Method::AvrilBeta).then_some(p),
                                    contrast_weight: Some(k),
                                    contrast_noise_min: (*m != a.train.contrast_noise_min)
                                        .then_some(*m),
                                    contrast_motion_shuffle: (f != a.train.contrast_motion_shuffle)
                                        .then_some(f),
                                    ..Choice::default()
                                });
                            }
                        }
                    }
                }
            }
        }
        Method::OcSvm | Method::OcSvmAbs | Method::OcSvmRbf => {
            let sec = if method == Method::OcSvmRbf {
                &cfg.ocsvm_rbf
            } else {
                &cfg.ocsvm
            };
            let gammas: Vec<Option<f64>> = if method == Method::OcSvmRbf {
                let configured = match sec.svm.gamma {
                    Gamma::ScaleTimes(f) => f,
                    _ => 1.0,
                };
                first_then(configured, &g.ocsvm_rbf_gamma_factor)
                    .into_iter()
                    .map(Some)
                    .collect()
            } else {
                vec![None]
            };
            for s in states(sec.state) {
                for n in first_then(sec.svm.nu, &g.ocsvm_nu) {
                    for &gf in &gammas {
                        out.push(Choice {
                            state: Some(s),
                            nu: Some(n),
                            gamma_factor: gf,
                            ..Choice::default()
                        });
                    }
                }
            }
        }
        Method::Knn => {
            for s in states(cfg.knn.state) {
                for k in first_then(cfg.knn.k, &g.knn_k) {
                    out.push(Choice {
                        state: Some(s),
                        k: Some(k),
                        ..Choice::default()
                    });
                }
            }
        }
        Method::Mahalanobis => {
            for s in states(cfg.mahalanobis.state) {
                out.push(Choice {
                    state: Some(s),
                    ..Choice::default()
                });
            }
        }
        Method::LstmAe => {
            for h in first_then(cfg.lstm_ae.hidden, &g.lstm_hidden) {
                out.push(Choice {
                    lstm_hidden: Some(h),
                    ..Choice::default()
                });
            }
        }
    }
    out
}

/// A synthetic anomaly made from a normal episode from step t₀ on (no torque, no sensor fault
/// of the fault library), at a configured severity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "edit", rename_all = "snake_case", deny_unknown_fields)]
pub enum Edit {
    /// o_t := (1 − w)·o_t + w·(the donor episode's o_t): w = 1 jumps onto another normal
    /// trajectory; w < 1 lands between two normal states, off the arm's manifold.
    Mix {
        /// Weight w ∈ (0, 1] of the donor.
        weight: f64,
    },
    /// o_t := o at t₀ + s·(t − t₀) (linear interpolation, the last one held): the maneuver at
    /// s times its speed.
    TimeWarp {
        /// Speed factor s > 1.
        speed: f64,
    },
}

impl Edit {
    /// The edits of the criterion, from strong to faint, so that it does not saturate: a jump
    /// onto another trajectory, a blend half-way and a fifth of the way, the maneuver at double
    /// and at 1.25 × speed.
    pub const DEFAULT: [Edit; 5] = [
        Edit::Mix { weight: 1.0 },
        Edit::Mix { weight: 0.5 },
        Edit::Mix { weight: 0.2 },
        Edit::TimeWarp { speed: 2.0 },
        Edit::TimeWarp { speed: 1.25 },
    ];

    /// Name in records (`mix_0.5`, `time_warp_2`).
    pub fn name(self) -> String {
        match self {
            Edit::Mix { weight } => format!("mix_{weight}"),
            Edit::TimeWarp { speed } => format!("time_warp_{speed}"),
        }
    }

    /// Checks the severity is usable.
    pub fn validate(self) -> Result<(), String> {
        match self {
            Edit::Mix { weight } if !(weight > 0.0 && weight <= 1.0) => Err(format!(
                "selection.edits: a mix weight must be in (0, 1], got {weight}"
            )),
            Edit::TimeWarp { speed } if !(speed.is_finite() && speed > 1.0) => Err(format!(
                "selection.edits: a time-warp speed must be finite and > 1, got {speed}"
            )),
            _ => Ok(()),
        }
    }

    /// `ep` edited from step `t0` on, with `donor` another normal episode.
    pub fn apply(self, ep: &Episode, donor: &Episode, t0: usize) -> Episode {
        let mut out = ep.clone();
        let n = ep.exo.len();
        let donor_at = |t: usize| donor.exo.get(t).or(donor.exo.last()).copied();
        for t in t0..n {
            let edited = match self {
                Edit::Mix { weight } => donor_at(t).map(|d| {
                    let w = weight as f32;
                    let mut o = ep.exo[t];
                    o.iter_mut()
                        .zip(d)
                        .for_each(|(a, b)| *a = (1.0 - w) * *a + w * b);
                    o
                }),
                Edit::TimeWarp { speed } => {
                    let at = t0 as f64 + speed * (t - t0) as f64;
                    let i = at.floor() as usize;
                    let f = (at - at.floor()) as f32;
                    match (ep.exo.get(i), ep.exo.get(i + 1)) {
                        (Some(&a), _) if f == 0.0 => Some(a),
                        (Some(&a), Some(b)) => {
                            let mut o = a;
                            o.iter_mut().zip(b).for_each(|(x, y)| *x += f * (*y - *x));
                            Some(o)
                        }
                        _ => ep.exo.last().copied(),
                    }
                }
            };
            if let Some(o) = edited {
                out.exo[t] = o;
            }
        }
        out
    }
}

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
    /// Why it could not be assessed.
    pub error: Option<String>,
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

/// The held-out normal episodes with their edits, made once per task and read by every
/// candidate (an edit depends on the episodes only, not on the candidate).
pub struct Holdout {
    episodes: NormalEpisodes,
    /// Per edit of `selection.edits`, in that order: every held-out episode edited from every
    /// t₀ ∈ 1..=T (the next episode, cyclically, the donor), with its t₀.
    edited: Vec<Vec<(u32, Episode)>>,
}

impl Holdout {
    /// `episodes` and their edits under `cfg`'s edits and latest injection step.
    pub fn new(cfg: &PipelineConfig, episodes: NormalEpisodes) -> Self {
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
        Self { episodes, edited }
    }
}

/// AUC_a of the held-out episodes against each of their edits under a fitted scorer.
///
/// AUC_a reads the windows at t ∈ 1..=T only: steps up to T + window − 1 of a normal
/// episode, t₀ .. t₀ + window − 1 of one edited from t₀. So only those prefixes are scored
/// (`Scorer::score_prefix`, value for value the full scores' first steps).
fn criterion(
    cfg: &PipelineConfig,
    scorer: &dyn Scorer,
    holdout: &Holdout,
) -> Result<Vec<(Edit, f64)>, String> {
    let t_max = cfg.protocol.latest_injection;
    let window = cfg.protocol.window;
    let normal: Vec<Vec<f64>> = holdout
        .episodes
        .iter()
        .map(|e| scorer.score_prefix(e, t_max as usize + window))
        .collect::<Result<_, _>>()?;
    let mut per_edit = Vec::new();
    for (&edit, episodes) in cfg.selection.edits.iter().zip(&holdout.edited) {
        let edited: Vec<FaultyScores> = episodes
            .iter()
            .map(|(t0, e)| {
                Ok(FaultyScores {
                    injection_step: *t0,
                    scores: scorer.score_prefix(e, *t0 as usize + window)?,
                })
            })
            .collect::<Result<_, String>>()?;
        let a = auc_a(&normal, &edited, 1..=t_max, window).map_err(|e| e.to_string())?;
        per_edit.push((edit, a.mean));
    }
    Ok(per_edit)
}

/// The record of one candidate from its criterion (or why it has none).
fn candidate_result(choice: &Choice, run: Result<Vec<(Edit, f64)>, String>) -> CandidateResult {
    let label = choice.label();
    match run {
        Ok(per_edit) => CandidateResult {
            criterion: Some(per_edit.iter().map(|p| p.1).sum::<f64>() / per_edit.len() as f64),
            choice: choice.clone(),
            label,
            per_edit,
            error: None,
        },
        Err(e) => CandidateResult {
            choice: choice.clone(),
            label,
            criterion: None,
            per_edit: Vec::new(),
            error: Some(e),
        },
    }
}

/// The selection seed: the pipeline's, not a round's (every round uses the choice).
fn selection_seed(c: &PipelineConfig) -> u64 {
    c.protocol.seed ^ 0x5345_4c45_4354
}

/// The criterion of one candidate: fit on `fit` (early stop on `val`), AUC_a of the held-out
/// episodes against their edits.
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
    let run = detection_method(&c, task, method, selection_seed(&c))
        .fit(fit, val)
        .and_then(|scorer| criterion(cfg, &*scorer, holdout));
    candidate_result(choice, run)
}

/// The criteria of a signed poly OC-SVM candidate and of the |f| reading's candidate with the
/// same SVM section: one SVM fit read both ways (the fit does not depend on the reading, and
/// the SMO is most of these candidates' cost). Gives exactly what [`assess_candidate`] gives
/// each (`detection_method` builds the same section).
fn assess_readings(
    cfg: &PipelineConfig,
    task: Task,
    choice: &Choice,
    fit: &NormalEpisodes,
    holdout: &Holdout,
) -> [CandidateResult; 2] {
    let c = choice.apply(cfg, task, Method::OcSvm);
    let section = OcSvmSection {
        seed: selection_seed(&c),
        ..c.ocsvm.clone()
    };
    match section.fit_readings(fit) {
        Ok([signed, absolute]) => {
            [signed, absolute].map(|s| candidate_result(choice, criterion(cfg, &s, holdout)))
        }
        Err(e) => [
            candidate_result(choice, Err(e.clone())),
            candidate_result(choice, Err(e)),
        ],
    }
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

/// One task's selection inputs: its normal training episodes (the last `holdout_episodes`
/// held out) and its validation episodes.
pub struct TaskEpisodes<'a> {
    /// The task.
    pub task: Task,
    /// Normal training episodes.
    pub train: &'a NormalEpisodes,
    /// Normal validation episodes (early stopping).
    pub val: &'a NormalEpisodes,
}

/// One unit of the selection's work list: a candidate, or a signed OC-SVM candidate with the
/// |f| candidate that reads the same SVM (indices into the task's candidate list).
enum Unit {
    One(usize),
    Readings { signed: usize, absolute: usize },
}

/// Selects every method of `methods` on one task from its normal episodes: fitted on `train`
/// minus its last `holdout_episodes`, early-stopped on `val`, judged on those held out.
pub fn select_task(
    cfg: &PipelineConfig,
    task: Task,
    methods: &[Method],
    train: &NormalEpisodes,
    val: &NormalEpisodes,
) -> Result<Vec<SelectionRecord>, String> {
    let mut out = select_tasks(cfg, methods, &[TaskEpisodes { task, train, val }])?;
    Ok(out.pop().map(|(r, _)| r).unwrap_or_default())
}

/// [`select_task`] for several tasks at once, with each task's records (in `tasks`' order)
/// and the worker seconds its candidates took. One work list over all tasks keeps both
/// workers busy to the end (no idle tail between tasks); the results do not depend on the
/// order (every candidate is seeded alone).
pub fn select_tasks(
    cfg: &PipelineConfig,
    methods: &[Method],
    tasks: &[TaskEpisodes],
) -> Result<Vec<(Vec<SelectionRecord>, f64)>, String> {
    let h = cfg.selection.holdout_episodes;
    let mut prepared = Vec::new();
    for t in tasks {
        if t.train.len() < h + 2 {
            return Err(format!(
                "selection needs more than {h} + 2 training episodes, the split has {}",
                t.train.len()
            ));
        }
        let (fit, hold) = t.train.split_at(t.train.len() - h);
        let fit = NormalEpisodes::new(fit.to_vec())?;
        let hold = Holdout::new(cfg, NormalEpisodes::new(hold.to_vec())?);
        let jobs: Vec<(Method, Choice)> = methods
            .iter()
            .flat_map(|&m| candidates(cfg, t.task, m).into_iter().map(move |c| (m, c)))
            .collect();
        prepared.push((fit, hold, jobs));
    }
    // The work list: tasks in order, each task's candidates in grid order, an |f| candidate
    // folded into the signed one with the same SVM section.
    let mut units: Vec<(usize, Unit)> = Vec::new();
    for (ti, (_, _, jobs)) in prepared.iter().enumerate() {
        let task = tasks[ti].task;
        let shared = |i: usize| -> Option<usize> {
            let (m, c) = &jobs[i];
            (*m == Method::OcSvm).then_some(())?;
            jobs.iter().position(|(jm, jc)| {
                *jm == Method::OcSvmAbs
                    && jc == c
                    && jc.apply(cfg, task, Method::OcSvmAbs).ocsvm
                        == c.apply(cfg, task, Method::OcSvm).ocsvm
            })
        };
        let pairs: Vec<(usize, usize)> = (0..jobs.len())
            .filter_map(|i| shared(i).map(|j| (i, j)))
            .collect();
        for i in 0..jobs.len() {
            if let Some(&(signed, absolute)) = pairs.iter().find(|p| p.0 == i) {
                units.push((ti, Unit::Readings { signed, absolute }));
            } else if !pairs.iter().any(|p| p.1 == i) {
                units.push((ti, Unit::One(i)));
            }
        }
    }
    let done: Vec<(Vec<(usize, CandidateResult)>, f64)> =
        crate::collect::map_in_order(cfg.protocol.threads, &units, |(ti, unit)| {
            let t0 = std::time::Instant::now();
            let (fit, hold, jobs) = &prepared[*ti];
            let (task, val) = (tasks[*ti].task, tasks[*ti].val);
            let results = match *unit {
                Unit::One(i) => {
                    let (m, c) = &jobs[i];
                    vec![(i, assess_candidate(cfg, task, *m, c, fit, val, hold))]
                }
                Unit::Readings { signed, absolute } => {
                    let [s, a] = assess_readings(cfg, task, &jobs[signed].1, fit, hold);
                    vec![(signed, s), (absolute, a)]
                }
            };
            (results, t0.elapsed().as_secs_f64())
        })?;
    let mut out = Vec::new();
    for (ti, (_, _, jobs)) in prepared.iter().enumerate() {
        let mut results: Vec<Option<CandidateResult>> = vec![None; jobs.len()];
        let mut seconds = 0.0;
        for ((uti, _), (rs, s)) in units.iter().zip(&done) {
            if *uti == ti {
                seconds += s;
                for (i, r) in rs {
                    results[*i] = Some(r.clone());
                }
            }
        }
        let mut records = Vec::new();
        for &m in methods {
            let candidates: Vec<CandidateResult> = jobs
                .iter()
                .zip(&results)
                .filter(|((jm, _), _)| *jm == m)
                .map(|(_, r)| r.clone().ok_or("a selection candidate was not assessed"))
                .collect::<Result<_, _>>()?;
            records.push(SelectionRecord {
                task: tasks[ti].task.name().into(),
                method: m,
                chosen: best(&candidates),
                candidates,
            });
        }
        out.push((records, seconds));
    }
    Ok(out)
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

/// Every record as CSV: `task,method,candidate,criterion,<edit>…,chosen`, one column per edit
/// of `edits`.
pub fn selection_csv(records: &[SelectionRecord], edits: &[Edit]) -> String {
    use std::fmt::Write;
    let mut s = String::from("task,method,candidate,criterion");
    for e in edits {
        let _ = write!(s, ",{}", e.name());
    }
    s.push_str(",chosen,error\n");
    for r in records {
        for (i, c) in r.candidates.iter().enumerate() {
            let _ = write!(
                s,
                "{},{},\"{}\",{}",
                r.task,
                r.method.key(),
                c.label,
                c.criterion.map_or(String::new(), |v| format!("{v:?}"))
            );
            for &e in edits {
                let v = c.per_edit.iter().find(|p| p.0 == e).map(|p| p.1);
                let _ = write!(s, ",{}", v.map_or(String::new(), |v| format!("{v:?}")));
            }
            let _ = writeln!(
                s,
                ",{},\"{}\"",
                i == r.chosen,
                c.error.as_deref().unwrap_or("").replace('"', "'")
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::super::evaluate::avril_config;
    use super::*;

    #[test]
    fn edits_change_only_steps_from_t0() {
        let task = crate::synthetic::SyntheticTask::default();
        let eps = task.normal(2, 0);
        let (a, b) = (&eps[0], &eps[1]);
        for edit in Edit::DEFAULT {
            edit.validate().unwrap();
            let e = edit.apply(a, b, 3);
            assert_eq!(&e.exo[..3], &a.exo[..3], "{edit:?}");
            assert_ne!(&e.exo[3..], &a.exo[3..], "{edit:?}");
            assert!(e.is_normal() && e.actions == a.actions);
        }
        let s = Edit::Mix { weight: 1.0 }.apply(a, b, 3);
        assert_eq!(&s.exo[3..], &b.exo[3..]);
        let w = Edit::TimeWarp { speed: 2.0 }.apply(a, b, 3);
        assert_eq!((w.exo[4], w.exo[5]), (a.exo[5], a.exo[7]));
        let n = a.exo.len();
        assert_eq!(
            w.exo[n - 1],
            a.exo[n - 1],
            "past the end the last one is held"
        );
        let m = Edit::Mix { weight: 0.5 }.apply(a, b, 3);
        assert_eq!(m.exo[3][0], 0.5 * (a.exo[3][0] + b.exo[3][0]));
        let f = Edit::Mix { weight: 0.2 }.apply(a, b, 3);
        assert_eq!(f.exo[3][0], 0.8 * a.exo[3][0] + 0.2 * b.exo[3][0]);
        // 1.25 × speed: step 3 + 4 lands on a.exo[8]; step 3 + 2 half-way between 5 and 6.
        let g = Edit::TimeWarp { speed: 1.25 }.apply(a, b, 3);
        assert_eq!(g.exo[7], a.exo[8]);
        let mid = a.exo[5][0] + 0.5 * (a.exo[6][0] - a.exo[5][0]);
        assert_eq!(g.exo[5][0], mid);
        assert_eq!(
            Edit::DEFAULT.map(Edit::name)[2..4],
            ["mix_0.2", "time_warp_2"]
        );
    }

    #[test]
    fn edits_out_of_range_or_listed_twice_are_refused() {
        assert!(Edit::Mix { weight: 0.0 }.validate().is_err());
        assert!(Edit::Mix { weight: 1.5 }.validate().is_err());
        assert!(Edit::TimeWarp { speed: 1.0 }.validate().is_err());
        assert!(Edit::TimeWarp { speed: f64::NAN }.validate().is_err());
        let mut s = SelectionSection::default();
        s.edits.push(Edit::Mix { weight: 0.5 });
        assert!(s.validate().unwrap_err().contains("mix_0.5 twice"));
        s.edits.clear();
        assert!(s.validate().is_err());
    }

    #[test]
    fn grids_list_the_configured_value_first_and_choices_apply() {
        let cfg = PipelineConfig::quick();
        for m in Method::ALL {
            let c = candidates(&cfg, Task::Door, m);
            assert!(!c.is_empty(), "{m:?}");
            // The first candidate is the configuration as given.
            let first = c[0].apply(&cfg, Task::Door, m);
            assert_eq!(
                detection_label(&first, m),
                detection_label(&cfg, m),
                "{m:?}: {}",
                c[0].label()
            );
        }
        assert_eq!(
            candidates(&cfg, Task::Door, Method::AvrilBetaPaper).len(),
            1
        );
        assert_eq!(candidates(&cfg, Task::Door, Method::Knn).len(), 3 * 3);
        let k1 = Choice {
            k: Some(1),
            state: Some(StateKind::ObservationDelta),
            ..Choice::default()
        };
        let c = k1.apply(&cfg, Task::Door, Method::Knn);
        assert_eq!((c.knn.k, c.knn.state), (1, StateKind::ObservationDelta));
        assert_eq!(k1.label(), "state=observation_delta k=1");
        let p = Choice {
            prior: Some(Prior::Beta { a: 1.0, b: 1.0 }),
            ..Choice::default()
        };
        assert_eq!(
            p.apply(&cfg, Task::Lift, Method::AvrilBeta)
                .avril
                .lift_prior,
            Prior::Beta { a: 1.0, b: 1.0 }
        );
    }

    #[test]
    fn motion_shuffle_candidates_are_markov_state_only_and_every_one_validates() {
        let mut cfg = PipelineConfig::quick();
        let before = candidates(&cfg, Task::Door, Method::AvrilBeta);
        cfg.selection.avril_contrast_motion_shuffle = vec![0.5];
        let after = candidates(&cfg, Task::Door, Method::AvrilBeta);
        let markov = before
            .iter()
            .filter(|c| c.state == Some(StateKind::ObservationDelta))
            .count();
        assert_eq!(after.len(), before.len() + markov);
        for c in &after {
            let applied = c.apply(&cfg, Task::Door, Method::AvrilBeta);
            applied.avril.train.validate().unwrap();
            if c.contrast_motion_shuffle.is_some() {
                assert_eq!(c.state, Some(StateKind::ObservationDelta));
                assert_eq!(applied.avril.train.contrast_motion_shuffle, 0.5);
                assert!(c.label().ends_with("motion-shuffle=0.5"), "{}", c.label());
            }
        }
    }

    /// The settings a method reads, as text (to compare configurations per method).
    fn detection_label(cfg: &PipelineConfig, m: Method) -> String {
        match m {
            Method::AvrilBeta | Method::AvrilNormal | Method::AvrilBetaPaper => {
                format!("{:?}", avril_config(cfg, Task::Door, m, 0))
            }
            Method::OcSvm | Method::OcSvmAbs => format!("{:?}", cfg.ocsvm),
            Method::OcSvmRbf => format!("{:?}", cfg.ocsvm_rbf),
            Method::Knn => format!("{:?}", cfg.knn),
            Method::Mahalanobis => format!("{:?}", cfg.mahalanobis),
            Method::LstmAe => format!("{:?}", cfg.lstm_ae),
        }
    }

    #[test]
    fn best_takes_the_highest_and_the_first_on_ties() {
        let r = |v: Option<f64>| CandidateResult {
            choice: Choice::default(),
            label: String::new(),
            criterion: v,
            per_edit: Vec::new(),
            error: None,
        };
        assert_eq!(best(&[r(Some(0.6)), r(Some(0.8)), r(Some(0.8))]), 1);
        assert_eq!(best(&[r(None), r(Some(0.5))]), 1);
        assert_eq!(best(&[r(None)]), 0);
    }

    #[test]
    fn selection_on_synthetic_normal_episodes_records_every_candidate() {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.protocol.threads = 1;
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(12, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        let rec = select_task(
            &cfg,
            Task::Door,
            &[Method::Knn, Method::Mahalanobis],
            &train,
            &val,
        )
        .unwrap();
        assert_eq!(rec.len(), 2);
        for r in &rec {
            assert_eq!(
                r.candidates.len(),
                candidates(&cfg, Task::Door, r.method).len()
            );
            assert!(r.candidates.iter().all(|c| c.criterion.is_some()), "{r:?}");
            let v = r.candidates[r.chosen].criterion.unwrap();
            assert!(r.candidates.iter().all(|c| c.criterion.unwrap() <= v));
        }
        let csv = selection_csv(&rec, &cfg.selection.edits);
        assert_eq!(csv.lines().count(), 1 + 9 + 3);
        assert_eq!(csv.matches(",true,").count(), 2);
    }

    #[test]
    fn shared_svm_fits_and_one_work_list_give_each_candidates_own_result() {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.selection.states = vec![StateKind::Observation, StateKind::ObservationDelta];
        cfg.selection.ocsvm_nu = vec![0.1, 0.5];
        cfg.ocsvm.max_points = 150;
        cfg.protocol.threads = 2;
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(10, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        let methods = [Method::OcSvm, Method::Mahalanobis, Method::OcSvmAbs];
        let tasks = [Task::Door, Task::Lift].map(|task| TaskEpisodes {
            task,
            train: &train,
            val: &val,
        });
        let both = select_tasks(&cfg, &methods, &tasks).unwrap();
        let (fit, hold) = train.split_at(train.len() - 4);
        let fit = NormalEpisodes::new(fit.to_vec()).unwrap();
        let hold = Holdout::new(&cfg, NormalEpisodes::new(hold.to_vec()).unwrap());
        for ((records, _), t) in both.iter().zip(&tasks) {
            assert_eq!(records.len(), methods.len());
            for r in records {
                let grid = candidates(&cfg, t.task, r.method);
                assert_eq!(r.candidates.len(), grid.len());
                for (got, choice) in r.candidates.iter().zip(&grid) {
                    // Each candidate alone, fitted for itself.
                    let alone = assess_candidate(&cfg, t.task, r.method, choice, &fit, &val, &hold);
                    assert_eq!(got.label, alone.label);
                    assert_eq!(
                        got.criterion.map(f64::to_bits),
                        alone.criterion.map(f64::to_bits)
                    );
                    assert_eq!(got.per_edit, alone.per_edit);
                    assert!(got.criterion.is_some(), "{got:?}");
                }
            }
        }
    }
}
