//! The alarm study of a round (see [`super`]): the per-step thresholds calibrated on normal
//! validation windows and the online detection they give, and the per-episode operating
//! points (one threshold, a target share of normal episodes that alarm at all).

use serde::{Deserialize, Serialize};
use sim_host::FaultKind;

use super::{Method, MethodScores, TaskData};
use crate::alarm::{calibrate_threshold, Detection};
use crate::experiment::config::PipelineConfig;
use crate::export::ThresholdPolicy;
use crate::metrics::{window_scores, MetricError};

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
    /// Faulty episodes that ended in task failure (absent in runs before it existed).
    #[serde(default)]
    pub failed_n: usize,
    /// Share of those detected as `detected_within_horizon` counts (the fault library's goal
    /// reads this one); `None` when no faulty episode failed.
    #[serde(default)]
    pub failed_detected_within_horizon: Option<f64>,
}

/// The per-episode false-alarm rates the operating points are calibrated for.
pub const EPISODE_FAR: [f64; 2] = [0.01, 0.05];

/// The lowest window score of an episode (+∞ when it has no full window).
fn min_window(scores: &[f64], window: usize) -> f64 {
    window_scores(scores, window)
        .into_iter()
        .fold(f64::INFINITY, f64::min)
}

/// The per-episode operating points of one method's scores on one task.
pub(super) fn episode_operating_points(
    cfg: &PipelineConfig,
    data: &TaskData,
    round: usize,
    method: Method,
    s: &MethodScores,
) -> Result<Vec<EpisodeAlarmEntry>, MetricError> {
    let w = cfg.protocol.window;
    let h = cfg.alarm.horizon;
    let mut out = Vec::new();
    for far in EPISODE_FAR {
        let thr = ThresholdPolicy::EpisodeMinimum.calibrate(&s.val, w, far)?;
        let alarmed = s.eval.iter().filter(|e| min_window(e, w) < thr).count();
        let realised = alarmed as f64 / s.eval.len().max(1) as f64;
        for ((kind, eps), scores) in data.faulty.iter().zip(&s.faulty) {
            let (dets, succeeded): (Vec<Detection>, Vec<bool>) = eps
                .iter()
                .zip(scores)
                .filter_map(|(ep, sc)| {
                    let f = ep.fault.as_ref()?;
                    let d = detect(sc, f.injection_step, &vec![thr; sc.len()], w);
                    Some((d, ep.success))
                })
                .unzip();
            let in_time = |d: &Detection| !d.early_alarm && d.delay.is_some_and(|x| x < h);
            let failed: Vec<&Detection> = dets
                .iter()
                .zip(&succeeded)
                .filter(|(_, &ok)| !ok)
                .map(|(d, _)| d)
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
                failed_n: failed.len(),
                failed_detected_within_horizon: (!failed.is_empty()).then(|| {
                    failed.iter().filter(|d| in_time(d)).count() as f64 / failed.len() as f64
                }),
            });
        }
    }
    Ok(out)
}

/// Per-step thresholds θ_e (index e = window end step), from validation normal scores.
pub fn per_step_thresholds(
    val: &[Vec<f64>],
    window: usize,
    far: f64,
) -> Result<Vec<f64>, MetricError> {
    let online: Vec<Vec<f64>> = val.iter().map(|s| window_scores(s, window)).collect();
    let n = online.iter().map(Vec::len).max().unwrap_or(0);
    let mut thr = vec![f64::NEG_INFINITY; window.saturating_sub(1)];
    for i in 0..n {
        let at: Vec<f64> = online.iter().filter_map(|w| w.get(i).copied()).collect();
        thr.push(calibrate_threshold(&at, far)?);
    }
    Ok(thr)
}

/// Online alarms of an episode with per-step thresholds: `alarm[e]` for window end e.
pub(super) fn alarms(scores: &[f64], thr: &[f64], window: usize) -> Vec<bool> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use sim_host::Task;

    #[test]
    fn episode_operating_point_by_hand() {
        let cfg = super::super::PipelineConfig::quick();
        let task = crate::synthetic::SyntheticTask::default();
        let mut faulty = task.faulty(2, 3..=3, 0);
        for ep in &mut faulty {
            ep.fault.as_mut().unwrap().injection_step = 3;
        }
        // The second episode ends in task failure.
        faulty[1].success = false;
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
        // Of the failed episodes (the second, never detected) none is detected in time.
        assert_eq!(
            (five.failed_n, five.failed_detected_within_horizon),
            (1, Some(0.0))
        );
        faulty_success_all(&data, &s, &cfg);
    }

    /// With no failed episode the share is absent, not 0.
    fn faulty_success_all(data: &TaskData, s: &MethodScores, cfg: &super::super::PipelineConfig) {
        let mut data = data.clone();
        data.faulty[0].1.iter_mut().for_each(|e| e.success = true);
        let e = episode_operating_points(cfg, &data, 0, Method::Knn, s).unwrap();
        assert!(e
            .iter()
            .all(|e| e.failed_n == 0 && e.failed_detected_within_horizon.is_none()));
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
