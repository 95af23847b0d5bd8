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
use crate::alarm::{calibrate_threshold, Detection};
use crate::avril::{checkpoint, AvrilConfig};
use crate::dataset::Episode;
use crate::export::{quantize, Scheme, ThresholdPolicy};
use crate::lstm_ae::LstmAeConfig;
use crate::method::knn::KnnConfig;
use crate::method::ocsvm::{OcSvmSection, Reading};
use crate::method::{DetectionMethod, NormalEpisodes};
use crate::metrics::{auc_a, window_scores, AucAtStep, FaultyScores};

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
pub fn split(cfg: &PipelineConfig, n_normal: usize, round: usize) -> Result<Split, String> {
    let p = &cfg.protocol;
    if p.train_episodes + p.eval_episodes > n_normal {
        return Err(format!(
            "{} normal episodes, the protocol needs {} + {}",
            n_normal, p.train_episodes, p.eval_episodes
        ));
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

/// What round 0 keeps of AVRIL-Beta: the detector and its training record.
#[derive(Debug, Clone, Default)]
pub struct AvrilArtifacts {
    /// Checkpoint (safetensors, `avril::checkpoint`).
    pub checkpoint: Vec<u8>,
    /// f32 device blob (postcard, `AvrilModel::export_f32_blob`), with a single alarm
    /// threshold calibrated on all validation windows at the target rate.
    pub blob: Vec<u8>,
    /// The blob's threshold.
    pub blob_threshold: f64,
    /// The same detector quantized (scheme name, blob), calibrated on the round's normal
    /// training observations, with the same window and threshold.
    pub quantized: Vec<(String, Vec<u8>)>,
    /// Loss history (CSV).
    pub loss_csv: String,
    /// Loss curves (SVG).
    pub loss_svg: String,
    /// Fig. 3: (normal trace, faulty trace, injection step, faulty joints, kind, seed).
    pub trace: Option<RewardTrace>,
}

/// R_AVRIL over the steps of a normal and a faulty episode from the same seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RewardTrace {
    /// Seed of both episodes.
    pub seed: u64,
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joints (0-based).
    pub joints: Vec<u8>,
    /// Injection step.
    pub injection_step: u32,
    /// Reward per step, normal episode.
    pub normal: Vec<f64>,
    /// Reward per step, faulty episode.
    pub faulty: Vec<f64>,
}

pub(crate) fn pick(eps: &[Episode], idx: &[usize]) -> Vec<Episode> {
    idx.iter().map(|&i| eps[i].clone()).collect()
}

/// Per-step scores of (validation, held-out normal, faulty per kind) episodes.
type AllScores = (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>);

fn score_all(
    data: &TaskData,
    sp: &Split,
    f: &dyn Fn(&Episode) -> Result<Vec<f64>, String>,
) -> Result<AllScores, String> {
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
) -> Result<(MethodScores, Option<AvrilArtifacts>), String> {
    let seed = round_seed(cfg, round)
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(method as u64 * 7919 + data.task as u64 * 104_729);
    let err = |e: &dyn std::fmt::Display| format!("{} {}: {e}", data.task.name(), method.key());
    let train = NormalEpisodes::new(pick(&data.normal, &sp.train)).map_err(|e| err(&e))?;
    let val = NormalEpisodes::new(pick(&data.normal, &sp.val)).map_err(|e| err(&e))?;
    let t0 = Instant::now();
    let scorer = detection_method(cfg, data.task, method, seed)
        .fit(&train, &val)
        .map_err(|e| err(&e))?;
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
        Some(out) if keep_artifacts && method == Method::AvrilBeta => {
            let acfg = avril_config(cfg, data.task, method, seed);
            Some(avril_artifacts(cfg, data, &train, &val, out, &acfg, round).map_err(|e| err(&e))?)
        }
        _ => None,
    };
    Ok((scores, artifacts))
}

/// Round 0's AVRIL-Beta detector: checkpoint, device blobs, loss curves and the Fig. 3 trace.
/// The blobs' threshold is a deployable operating point: at most [`EPISODE_FAR`]`[0]` of the
/// validation episodes raise the (latching) alarm on the device's rewards (the f32 blob on
/// CAN-quantized observations), as `export` calibrates it. A pooled-window threshold at 5 %
/// would alarm on most normal episodes of 100 windows.
fn avril_artifacts(
    cfg: &PipelineConfig,
    data: &TaskData,
    train: &[Episode],
    val: &[Episode],
    out: &crate::avril::TrainOutcome,
    acfg: &AvrilConfig,
    round: usize,
) -> Result<AvrilArtifacts, String> {
    let model = &out.model;
    let window = cfg.protocol.window.min(255) as u8;
    // One f32 model: its device rewards set the threshold it is then written with.
    let f32_model = model
        .export_f32_blob(data.task as u32 + 1)
        .map_err(|e| e.to_string())?;
    let uncalibrated = f32_model.to_bytes().map_err(|e| format!("{e:?}"))?;
    let device =
        crate::export::report::device_rewards(&uncalibrated, val).map_err(|e| e.to_string())?;
    let thr = ThresholdPolicy::EpisodeMinimum
        .calibrate(&device, cfg.protocol.window, EPISODE_FAR[0])
        .map_err(|e| e.to_string())?;
    let blob = f32_model
        .with_alarm(window, thr as f32)
        .to_bytes()
        .map_err(|e| format!("{e:?}"))?;
    let mut quantized = Vec::new();
    for scheme in [Scheme::Int8, Scheme::Int16x8] {
        let q = quantize(
            model,
            scheme,
            data.task as u32 + 1,
            train,
            window,
            thr as f32,
        )
        .map_err(|e| e.to_string())?
        .to_bytes()
        .map_err(|e| format!("{e:?}"))?;
        quantized.push((scheme.name().to_string(), q));
    }
    let trace = match &data.trace_pair {
        Some((n, f)) => {
            let fi = f.fault.clone().ok_or("trace pair without a fault")?;
            Some(RewardTrace {
                seed: f.seed,
                kind: fi.kind,
                joints: fi.joints,
                injection_step: fi.injection_step,
                normal: model.reward_trace(n).map_err(|e| e.to_string())?,
                faulty: model.reward_trace(f).map_err(|e| e.to_string())?,
            })
        }
        None => None,
    };
    Ok(AvrilArtifacts {
        checkpoint: checkpoint::to_bytes(model, acfg).map_err(|e| e.to_string())?,
        blob,
        blob_threshold: thr,
        quantized,
        loss_csv: out.history.to_csv(),
        loss_svg: out
            .history
            .to_svg(&format!("AVRIL {} loss, round {round}", data.task.name())),
        trace,
    })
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

/// The alarm study of one round × task × method × fault kind × joint group.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AlarmEntry {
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
    /// Target false-alarm rate per window (per-step calibration on validation normals).
    pub target_far: f64,
    /// Realised false-alarm rate over all windows of the held-out normal episodes.
    pub realised_far: f64,
    /// Share of faulty episodes whose first alarm at or after injection comes < horizon steps
    /// after it.
    pub detected_within_horizon: f64,
    /// Share of faulty episodes with an alarm before injection.
    pub early_alarm: f64,
    /// Share never alarming at or after injection.
    pub never: f64,
    /// Delays (steps from injection to first alarm at or after it; `None`: never).
    pub delays: Vec<Option<usize>>,
    /// Faulty episodes.
    pub n: usize,
}

/// The deployable operating point of one round × task × method × fault kind (all faulty
/// joints): one threshold θ for every step, calibrated on the validation normal episodes so
/// that at most `target_episode_far` of them alarm at all (an episode alarms when any of its
/// windows is below θ; the device's alarm latches).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeAlarmEntry {
    /// Round.
    pub round: usize,
    /// Task.
    pub task: String,
    /// Method key.
    pub method: Method,
    /// Fault kind.
    pub fault: FaultKind,
    /// Target per-episode false-alarm rate.
    pub target_episode_far: f64,
    /// θ.
    pub threshold: f64,
    /// Share of held-out normal episodes that alarm.
    pub realised_episode_far: f64,
    /// Share of faulty episodes with no alarm before injection and a first alarm < horizon
    /// steps after it.
    pub detected_within_horizon: f64,
    /// Share of faulty episodes alarming before injection (a false alarm: the fault is not
    /// detected, the alarm was already up).
    pub early_alarm: f64,
    /// Median delay (steps) over the faulty episodes detected after injection.
    pub median_delay: Option<f64>,
    /// Faulty episodes.
    pub n: usize,
}

/// The per-episode false-alarm rates the operating points are calibrated for.
pub const EPISODE_FAR: [f64; 2] = [0.01, 0.05];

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

/// The lowest window score of an episode (+∞ when it has no full window).
fn min_window(scores: &[f64], window: usize) -> f64 {
    window_scores(scores, window)
        .into_iter()
        .fold(f64::INFINITY, f64::min)
}

/// The per-episode operating points of one method's scores on one task.
fn episode_operating_points(
    cfg: &PipelineConfig,
    data: &TaskData,
    round: usize,
    method: Method,
    s: &MethodScores,
) -> Result<Vec<EpisodeAlarmEntry>, String> {
    let w = cfg.protocol.window;
    let h = cfg.alarm.horizon;
    let mut out = Vec::new();
    for far in EPISODE_FAR {
        let thr = ThresholdPolicy::EpisodeMinimum
            .calibrate(&s.val, w, far)
            .map_err(|e| e.to_string())?;
        let alarmed = s.eval.iter().filter(|e| min_window(e, w) < thr).count();
        let realised = alarmed as f64 / s.eval.len().max(1) as f64;
        for ((kind, eps), scores) in data.faulty.iter().zip(&s.faulty) {
            let dets: Vec<Detection> = eps
                .iter()
                .zip(scores)
                .filter_map(|(ep, sc)| {
                    let f = ep.fault.as_ref()?;
                    Some(detect(sc, f.injection_step, &vec![thr; sc.len()], w))
                })
                .collect();
            let n = dets.len();
            let detected: Vec<usize> = dets
                .iter()
                .filter(|d| !d.early_alarm)
                .filter_map(|d| d.delay)
                .collect();
            let mut delays: Vec<f64> = detected.iter().map(|&d| d as f64).collect();
            delays.sort_by(f64::total_cmp);
            let median = (!delays.is_empty()).then(|| {
                let m = delays.len() / 2;
                if delays.len() % 2 == 1 {
                    delays[m]
                } else {
                    (delays[m - 1] + delays[m]) / 2.0
                }
            });
            out.push(EpisodeAlarmEntry {
                round,
                task: data.task.name().into(),
                method,
                fault: *kind,
                target_episode_far: far,
                threshold: thr,
                realised_episode_far: realised,
                detected_within_horizon: detected.iter().filter(|&&d| d < h).count() as f64
                    / n.max(1) as f64,
                early_alarm: dets.iter().filter(|d| d.early_alarm).count() as f64 / n.max(1) as f64,
                median_delay: median,
                n,
            });
        }
    }
    Ok(out)
}

/// Per-step thresholds θ_e (index e = window end step), from validation normal scores.
pub fn per_step_thresholds(val: &[Vec<f64>], window: usize, far: f64) -> Result<Vec<f64>, String> {
    let online: Vec<Vec<f64>> = val.iter().map(|s| window_scores(s, window)).collect();
    let n = online.iter().map(Vec::len).max().unwrap_or(0);
    let mut thr = vec![f64::NEG_INFINITY; window.saturating_sub(1)];
    for i in 0..n {
        let at: Vec<f64> = online.iter().filter_map(|w| w.get(i).copied()).collect();
        thr.push(calibrate_threshold(&at, far).map_err(|e| e.to_string())?);
    }
    Ok(thr)
}

/// Online alarms of an episode with per-step thresholds: `alarm[e]` for window end e.
fn alarms(scores: &[f64], thr: &[f64], window: usize) -> Vec<bool> {
    let mut a = vec![false; window.saturating_sub(1)];
    for (i, w) in window_scores(scores, window).iter().enumerate() {
        let e = i + window - 1;
        a.push(thr.get(e).is_some_and(|t| *w < *t));
    }
    a
}

/// Detection of one faulty episode with per-step thresholds.
pub fn detect(scores: &[f64], injection_step: u32, thr: &[f64], window: usize) -> Detection {
    let a = alarms(scores, thr, window);
    let t0 = injection_step as usize;
    Detection {
        injection_step,
        early_alarm: a.iter().take(t0).any(|&x| x),
        delay: a.iter().skip(t0).position(|&x| x),
    }
}

/// AUC_a and the alarm study of one task's scores.
pub fn assess(
    cfg: &PipelineConfig,
    data: &TaskData,
    round: usize,
    method: Method,
    s: &MethodScores,
) -> Result<TaskRound, String> {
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

    #[test]
    fn episode_operating_point_by_hand() {
        let cfg = super::super::PipelineConfig::quick();
        let task = crate::synthetic::SyntheticTask::default();
        let mut faulty = task.faulty(2, 3..=3, 0);
        for ep in &mut faulty {
            ep.fault.as_mut().unwrap().injection_step = 3;
        }
        let data = TaskData {
            task: Task::Door,
            normal: Vec::new(),
            faulty: vec![(FaultKind::StuckAtZero, faulty)],
            trace_pair: None,
        };
        // 20 validation episodes: 19 constant 1.0 and one low → θ = 1.0 at 5 %, 0.0 at 1 %.
        let mut val = vec![vec![1.0; 10]; 19];
        val.push(vec![0.0; 10]);
        let mut drop = vec![1.0; 10];
        drop.iter_mut().skip(4).for_each(|v| *v = 0.5);
        let s = MethodScores {
            val,
            eval: vec![vec![1.0; 10], vec![0.9; 10]],
            faulty: vec![vec![drop, vec![1.0; 10]]],
            ..MethodScores::default()
        };
        let e = episode_operating_points(&cfg, &data, 0, Method::Knn, &s).unwrap();
        assert_eq!(e.len(), 2);
        let (one, five) = (&e[0], &e[1]);
        assert_eq!((one.target_episode_far, one.threshold), (0.01, 0.0));
        assert_eq!(
            (one.realised_episode_far, one.detected_within_horizon),
            (0.0, 0.0)
        );
        assert_eq!((five.threshold, five.realised_episode_far), (1.0, 0.5));
        // The first faulty episode's window (2, 3, 4) dips at step 4: delay 1; the second never.
        assert_eq!(
            (five.detected_within_horizon, five.median_delay),
            (0.5, Some(1.0))
        );
        assert_eq!((five.early_alarm, five.n), (0.0, 2));
    }

    #[test]
    fn per_step_thresholds_and_detection() {
        // Validation: 20 episodes of constant 1.0 except one low episode → θ_e = 1.0 at 5 %.
        let mut val = vec![vec![1.0; 10]; 19];
        val.push(vec![0.0; 10]);
        let thr = per_step_thresholds(&val, 3, 0.05).unwrap();
        assert_eq!(thr.len(), 10);
        assert!(thr[..2].iter().all(|t| t.is_infinite()));
        assert!(thr[2..].iter().all(|&t| t == 1.0));
        // A faulty episode dropping at step 4 with injection at 3: the window ending at 4
        // (steps 2, 3, 4) is below 1 → delay 1; nothing before.
        let mut s = vec![1.0; 10];
        for v in s.iter_mut().skip(4) {
            *v = 0.5;
        }
        let d = detect(&s, 3, &thr, 3);
        assert_eq!(d.delay, Some(1));
        assert!(!d.early_alarm);
        let d = detect(&[1.0; 10], 3, &thr, 3);
        assert_eq!(d.delay, None);
    }
}
