//! One evaluation round of the paper's protocol, and the alarm study beyond it.
//!
//! Round r (seed s = protocol.seed + r): the normal episodes are shuffled with s; the first
//! `train_episodes` are for training (of which `val_episodes`, drawn with s, validate AVRIL and
//! the LSTM-AE and calibrate the alarm thresholds; OC-SVM trains on all of them, as the
//! paper), the next `eval_episodes` are the held-out normal set. Every faulty episode is
//! evaluated; none is seen in training or calibration. The methods train once per task and
//! round on normal data and are scored on both fault kinds (the training data do not depend on
//! the fault kind, so this equals training per task × fault).
//!
//! Scores are normality scores (higher = more normal; `metrics`' fixed sign): R_AVRIL for both
//! AVRIL priors, sigmoid of the signed distance for OC-SVM, 1 − sigmoid(MSE) for the LSTM-AE.
//!
//! **Alarm study.** Online, the window ending at step e is r_a(o_{e−w+1}) (the device's
//! trailing window) and the alarm fires when it is below the threshold. One threshold for all
//! steps detects almost nothing within 3 steps of injection and lets the LSTM-AE's warm-up
//! (step 0 is predicted from the zero state) dominate, so thresholds are calibrated **per step
//! index** e: θ_e is the `false_alarm_rate` quantile of the validation normal windows ending at
//! e (`alarm::calibrate_threshold`). A fault injected at t₀ is detected within k steps if the
//! first alarm at some e ≥ t₀ has e − t₀ < k; an alarm at e < t₀ is an early (false) alarm. The
//! realised false-alarm rate is measured on the held-out normal episodes.

use std::time::Instant;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, Task};

use super::config::PipelineConfig;
use super::error::ExperimentError;
use crate::alarm::Detection;
use crate::avril::AvrilConfig;
use crate::dataset::Episode;
use crate::lstm_ae::LstmAeConfig;
use crate::method::knn::KnnConfig;
use crate::method::ocsvm::{OcSvmSection, Reading};
use crate::method::{DetectionMethod, MethodError, NormalEpisodes};
use crate::metrics::{auc_a, AucAtStep, FaultyScores};

mod alarm_study;
mod artifacts;

use alarm_study::{alarms, episode_operating_points};
pub use alarm_study::{
    detect, per_step_thresholds, phase_thresholds, AlarmEntry, EpisodeAlarmEntry, PhaseThresholds,
    ThresholdShape, EPISODE_FAR,
};
use artifacts::avril_artifacts;
pub use artifacts::{AvrilArtifacts, RewardTrace};

pub use crate::method::Method;

/// A task's episodes in the detector's view.
#[derive(Debug, Clone)]
pub struct TaskData {
    /// Task.
    pub task: Task,
    /// Normal (successful) episodes.
    pub normal: Vec<Episode>,
    /// Faulty episodes per kind.
    pub faulty: Vec<(FaultKind, Vec<Episode>)>,
    /// A normal and a faulty episode from the same seed, for the Fig. 3 trace.
    pub trace_pair: Option<(Episode, Episode)>,
}

/// A round's split of the normal episodes (indices into `TaskData::normal`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Training (AVRIL, LSTM-AE).
    pub train: Vec<usize>,
    /// Validation: early stopping and alarm calibration.
    pub val: Vec<usize>,
    /// Held-out normal evaluation episodes.
    pub eval: Vec<usize>,
}

/// The round's seed.
pub fn round_seed(cfg: &PipelineConfig, round: usize) -> u64 {
    cfg.protocol.seed.wrapping_add(round as u64)
}

/// Shuffles `n_normal` episodes with the round's seed: train+val first, then eval.
pub fn split(
    cfg: &PipelineConfig,
    n_normal: usize,
    round: usize,
) -> Result<Split, ExperimentError> {
    let p = &cfg.protocol;
    if p.train_episodes + p.eval_episodes > n_normal {
        return Err(ExperimentError::TooFewNormal {
            normal: n_normal,
            train: p.train_episodes,
            eval: p.eval_episodes,
        });
    }
    let seed = round_seed(cfg, round);
    let mut order: Vec<usize> = (0..n_normal).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x53_504c_4954));
    let first: Vec<usize> = order[..p.train_episodes].to_vec();
    let eval = order[p.train_episodes..p.train_episodes + p.eval_episodes].to_vec();
    // The validation subset is drawn from the first half by split_train_val's rule.
    let mut inner: Vec<usize> = (0..first.len()).collect();
    inner.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let val = inner[..p.val_episodes].iter().map(|&i| first[i]).collect();
    let train = inner[p.val_episodes..].iter().map(|&i| first[i]).collect();
    Ok(Split { train, val, eval })
}

/// Per-step scores of one method on one task in one round.
#[derive(Debug, Clone, Default)]
pub struct MethodScores {
    /// Validation normal episodes (calibration).
    pub val: Vec<Vec<f64>>,
    /// Held-out normal episodes.
    pub eval: Vec<Vec<f64>>,
    /// Faulty episodes, one list per kind in `TaskData::faulty` order.
    pub faulty: Vec<Vec<Vec<f64>>>,
    /// Training wall time (s).
    pub train_seconds: f64,
    /// Scoring wall time (s).
    pub score_seconds: f64,
    /// Training notes (epochs, early stop, support vectors).
    pub note: String,
}

pub(crate) fn pick(eps: &[Episode], idx: &[usize]) -> Vec<Episode> {
    idx.iter().map(|&i| eps[i].clone()).collect()
}

/// Per-step scores of (validation, held-out normal, faulty per kind) episodes.
type AllScores = (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>);

fn score_all(
    data: &TaskData,
    sp: &Split,
    f: &dyn Fn(&Episode) -> Result<Vec<f64>, MethodError>,
) -> Result<AllScores, MethodError> {
    let val = sp
        .val
        .iter()
        .map(|&i| f(&data.normal[i]))
        .collect::<Result<_, _>>()?;
    let eval = sp
        .eval
        .iter()
        .map(|&i| f(&data.normal[i]))
        .collect::<Result<_, _>>()?;
    let faulty = data
        .faulty
        .iter()
        .map(|(_, eps)| eps.iter().map(f).collect::<Result<Vec<_>, _>>())
        .collect::<Result<_, _>>()?;
    Ok((val, eval, faulty))
}

/// The AVRIL configuration of a task and round for a method.
pub fn avril_config(cfg: &PipelineConfig, task: Task, method: Method, seed: u64) -> AvrilConfig {
    let prior = match (method, task) {
        (Method::AvrilNormal, _) => cfg.avril.ablation_prior,
        (_, Task::Door) => cfg.avril.door_prior,
        (_, Task::Lift) => cfg.avril.lift_prior,
    };
    let contrast_weight = match method {
        Method::AvrilBetaPaper => 0.0,
        _ => cfg.avril.train.contrast_weight,
    };
    AvrilConfig {
        prior,
        seed,
        progress: false,
        contrast_weight,
        ..cfg.avril.train.clone()
    }
}

/// The configured method of a task and round: the one place a `Method` meets its config.
pub fn detection_method(
    cfg: &PipelineConfig,
    task: Task,
    method: Method,
    seed: u64,
) -> Box<dyn DetectionMethod> {
    let svm = |section: &OcSvmSection, reading| {
        Box::new(OcSvmSection {
            reading,
            seed,
            ..section.clone()
        })
    };
    match method {
        Method::AvrilBeta | Method::AvrilNormal | Method::AvrilBetaPaper => {
            Box::new(avril_config(cfg, task, method, seed))
        }
        Method::OcSvm => svm(&cfg.ocsvm, Reading::Signed),
        Method::OcSvmAbs => svm(&cfg.ocsvm, Reading::Absolute),
        Method::OcSvmRbf => svm(&cfg.ocsvm_rbf, Reading::Signed),
        Method::Knn => Box::new(KnnConfig {
            seed,
            ..cfg.knn.clone()
        }),
        Method::Mahalanobis => Box::new(cfg.mahalanobis.clone()),
        Method::LstmAe => Box::new(LstmAeConfig {
            seed,
            ..cfg.lstm_ae.clone()
        }),
    }
}

/// Fits `method` on the round's normal training episodes (validation episodes for early
/// stopping) and scores every evaluation episode. With `keep_artifacts`, AVRIL-Beta also
/// returns its checkpoint, blobs and Fig. 3 trace.
pub fn run_method(
    cfg: &PipelineConfig,
    data: &TaskData,
    sp: &Split,
    method: Method,
    round: usize,
    keep_artifacts: bool,
) -> Result<(MethodScores, Option<AvrilArtifacts>), ExperimentError> {
    let seed = round_seed(cfg, round)
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(method as u64 * 7919 + data.task as u64 * 104_729);
    let err = |error| ExperimentError::Method {
        task: data.task,
        method,
        error,
    };
    let train = NormalEpisodes::new(pick(&data.normal, &sp.train)).map_err(err)?;
    let val = NormalEpisodes::new(pick(&data.normal, &sp.val)).map_err(err)?;
    let t0 = Instant::now();
    let scorer = detection_method(cfg, data.task, method, seed)
        .fit(&train, &val)
        .map_err(err)?;
    let train_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (v, e, f) = score_all(data, sp, &|ep| scorer.score(ep))?;
    let scores = MethodScores {
        val: v,
        eval: e,
        faulty: f,
        train_seconds,
        score_seconds: t1.elapsed().as_secs_f64(),
        note: scorer.note(),
    };
    let artifacts = match scorer.avril() {
        Some(out) if builds_artifacts(method, keep_artifacts) => {
            let acfg = avril_config(cfg, data.task, method, seed);
            let built = avril_artifacts(cfg, data, &train, &val, out, &acfg, round);
            Some(built.map_err(|error| ExperimentError::Artifacts {
                task: data.task,
                method,
                error: Box::new(error),
            })?)
        }
        _ => None,
    };
    Ok((scores, artifacts))
}

/// Whether `method`'s fit, in a round that keeps artefacts, also builds the detector files
/// (blobs, checkpoint, loss curve): AVRIL Beta's alone, the method that ships.
pub fn builds_artifacts(method: Method, keep_artifacts: bool) -> bool {
    keep_artifacts && method == Method::AvrilBeta
}

/// Which faulty episodes an entry covers: a number of faulty joints, or all.
pub const JOINT_GROUPS: [Option<usize>; 4] = [Some(1), Some(2), Some(3), None];

/// The name of a joint group: `1`, `2`, `3` or `all`.
pub fn group_name(g: Option<usize>) -> String {
    g.map_or_else(|| "all".to_string(), |n| n.to_string())
}

/// AUC_a of one round × task × method × fault kind × joint group.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AucEntry {
    /// Round.
    pub round: usize,
    /// Task.
    pub task: String,
    /// Method key.
    pub method: Method,
    /// Fault kind.
    pub fault: FaultKind,
    /// `1`, `2`, `3` or `all`.
    pub joints: String,
    /// AUC_a (Eq. 7).
    pub auc_a: f64,
    /// Its per-injection-step AUCs.
    pub per_step: Vec<AucAtStep>,
}

/// Everything a round produced for one task.
#[derive(Debug, Clone, Default)]
pub struct TaskRound {
    /// AUC_a entries.
    pub auc: Vec<AucEntry>,
    /// Alarm entries.
    pub alarm: Vec<AlarmEntry>,
    /// Per-episode operating points.
    pub episode_alarm: Vec<EpisodeAlarmEntry>,
}

/// AUC_a and the alarm study of one task's scores.
pub fn assess(
    cfg: &PipelineConfig,
    data: &TaskData,
    round: usize,
    method: Method,
    s: &MethodScores,
) -> Result<TaskRound, ExperimentError> {
    let w = cfg.protocol.window;
    let steps = 1..=cfg.protocol.latest_injection;
    let thr = per_step_thresholds(&s.val, w, cfg.alarm.false_alarm_rate)?;
    let (mut fa, mut nw) = (0usize, 0usize);
    for e in &s.eval {
        let a = alarms(e, &thr, w);
        fa += a.iter().skip(w - 1).filter(|&&x| x).count();
        nw += a.len().saturating_sub(w - 1);
    }
    let realised_far = fa as f64 / nw.max(1) as f64;
    let mut out = TaskRound {
        episode_alarm: episode_operating_points(cfg, data, round, method, s)?,
        ..TaskRound::default()
    };
    for ((kind, eps), scores) in data.faulty.iter().zip(&s.faulty) {
        for g in JOINT_GROUPS {
            let chosen: Vec<FaultyScores> = eps
                .iter()
                .zip(scores)
                .filter_map(|(ep, sc)| {
                    let f = ep.fault.as_ref()?;
                    (g.is_none_or(|n| f.joints.len() == n)).then(|| FaultyScores {
                        injection_step: f.injection_step,
                        scores: sc.clone(),
                    })
                })
                .collect();
            if chosen.is_empty() {
                continue;
            }
            if let Ok(a) = auc_a(&s.eval, &chosen, steps.clone(), w) {
                out.auc.push(AucEntry {
                    round,
                    task: data.task.name().into(),
                    method,
                    fault: *kind,
                    joints: group_name(g),
                    auc_a: a.mean,
                    per_step: a.per_step,
                });
            }
            let dets: Vec<Detection> = chosen
                .iter()
                .map(|f| detect(&f.scores, f.injection_step, &thr, w))
                .collect();
            let n = dets.len();
            let share = |p: &dyn Fn(&Detection) -> bool| {
                dets.iter().filter(|d| p(d)).count() as f64 / n as f64
            };
            out.alarm.push(AlarmEntry {
                round,
                task: data.task.name().into(),
                method,
                fault: *kind,
                joints: group_name(g),
                target_far: cfg.alarm.false_alarm_rate,
                realised_far,
                detected_within_horizon: share(&|d| d.delay.is_some_and(|x| x < cfg.alarm.horizon)),
                early_alarm: share(&|d| d.early_alarm),
                never: share(&|d| d.delay.is_none()),
                delays: dets.iter().map(|d| d.delay).collect(),
                n,
            });
        }
    }
    Ok(out)
}

/// One round's results for every task and method.
#[derive(Debug, Clone, Default)]
pub struct RoundResult {
    /// Round index.
    pub round: usize,
    /// Its seed.
    pub seed: u64,
    /// AUC_a entries.
    pub auc: Vec<AucEntry>,
    /// Alarm entries.
    pub alarm: Vec<AlarmEntry>,
    /// (task, method, train s, score s, note).
    pub timings: Vec<(String, Method, f64, f64, String)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_disjoint_sized_and_seeded() {
        let cfg = super::super::PipelineConfig::quick();
        let a = split(&cfg, 120, 0).unwrap();
        assert_eq!(a.train.len() + a.val.len(), cfg.protocol.train_episodes);
        assert_eq!(a.val.len(), cfg.protocol.val_episodes);
        assert_eq!(a.eval.len(), cfg.protocol.eval_episodes);
        let mut all: Vec<usize> = a
            .train
            .iter()
            .chain(&a.val)
            .chain(&a.eval)
            .copied()
            .collect();
        all.sort_unstable();
        all.dedup();
        let used = cfg.protocol.train_episodes + cfg.protocol.eval_episodes;
        assert_eq!(all.len(), used, "disjoint");
        assert!(all.iter().all(|&i| i < 120));
        assert_eq!(a, split(&cfg, 120, 0).unwrap());
        assert_ne!(a, split(&cfg, 120, 1).unwrap());
        assert!(split(&cfg, used - 1, 0).is_err());
    }
}
