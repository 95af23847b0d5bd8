//! The alarm study of a round (see [`super`]): the per-step thresholds calibrated on normal
//! validation windows and the online detection they give, and the per-episode operating
//! points (a target share of normal episodes that alarm at all), with one threshold for every
//! step (what a blob holds) and, as an analysis, with a threshold per phase of the task
//! ([`phase_thresholds`]).

use serde::{Deserialize, Serialize};
use sim_host::FaultKind;

use super::{Method, MethodScores, TaskData};
use crate::alarm::{calibrate_threshold, Detection};
use crate::experiment::config::PipelineConfig;
use crate::export::ThresholdPolicy;
use crate::metrics::{window_scores, MetricError};
use crate::stats;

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

/// How an operating point's threshold varies over an episode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdShape {
    /// One θ for every step: what a device blob holds.
    #[default]
    Constant,
    /// θ per window-end step from the validation windows near that step ([`phase_thresholds`]):
    /// an analysis; no blob holds it.
    Phase,
}

impl ThresholdShape {
    /// Both, the deployable one first.
    pub const ALL: [Self; 2] = [Self::Constant, Self::Phase];

    /// The name in CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Constant => "constant",
            Self::Phase => "phase",
        }
    }
}

/// The per-episode operating point of one round × task × method × fault kind (all faulty
/// joints): thresholds calibrated on the validation normal episodes so that at most
/// `target_episode_far` of them alarm at all (an episode alarms when any of its windows is
/// below its threshold; the device's alarm latches). With [`ThresholdShape::Constant`] one θ
/// for every step, the deployable point.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeAlarmEntry {
    /// One θ for every step, or one per phase (absent in runs before it existed: constant).
    #[serde(default)]
    pub shape: ThresholdShape,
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
    /// θ (a phase operating point: θ_z, the threshold on the standardised windows).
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
    for (shape, far) in ThresholdShape::ALL
        .into_iter()
        .flat_map(|shape| EPISODE_FAR.map(|far| (shape, far)))
    {
        // θ for each window-end step of an episode of `len` steps.
        let (threshold, per_step): (f64, Box<dyn Fn(usize) -> Vec<f64>>) = match shape {
            ThresholdShape::Constant => {
                let thr = ThresholdPolicy::EpisodeMinimum.calibrate(&s.val, w, far)?;
                (thr, Box::new(move |len| vec![thr; len]))
            }
            ThresholdShape::Phase => {
                let phase = phase_thresholds(&s.val, w, far)?;
                let z = phase.z;
                (z, Box::new(move |len| phase.for_length(len)))
            }
        };
        let alarms_at_all = |e: &Vec<f64>| alarms(e, &per_step(e.len()), w).contains(&true);
        let alarmed = s.eval.iter().filter(|e| alarms_at_all(e)).count();
        let realised = alarmed as f64 / s.eval.len().max(1) as f64;
        for ((kind, eps), scores) in data.faulty.iter().zip(&s.faulty) {
            let (dets, succeeded): (Vec<Detection>, Vec<bool>) = eps
                .iter()
                .zip(scores)
                .filter_map(|(ep, sc)| {
                    let f = ep.fault.as_ref()?;
                    let d = detect(sc, f.injection_step, &per_step(sc.len()), w);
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
            let median = stats::median(&mut delays);
            out.push(EpisodeAlarmEntry {
                shape,
                round,
                task: data.task.name().into(),
                method,
                fault: *kind,
                target_episode_far: far,
                threshold,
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

/// Steps on either side of a window-end step whose validation windows give its phase
/// statistics (5 steps pooled: 50 windows from the quick profile's 10 episodes).
const PHASE_HALF_WIDTH: usize = 2;

/// Thresholds per window-end step e, calibrated for a per-episode false-alarm rate: each
/// window is standardised by the median and 1.4826 × MAD (floored at 1e-12) of the validation
/// windows ending within ±[`PHASE_HALF_WIDTH`] steps of it, θ_z is the
/// [`ThresholdPolicy::EpisodeMinimum`] threshold of the standardised validation windows, and
/// θ_e = median_e + θ_z · scale_e. A normal episode thus alarms where it is far from what is
/// normal *at that phase*, not from the episode's most variable moment.
pub struct PhaseThresholds {
    /// θ_z.
    pub z: f64,
    /// (median, scale) per window-end step; index e − (window − 1).
    stats: Vec<(f64, f64)>,
    window: usize,
}

impl PhaseThresholds {
    /// θ_e for every step of an episode of `len` steps (−∞ before the first full window; an
    /// end step past the longest validation episode takes the last step's statistics).
    pub fn for_length(&self, len: usize) -> Vec<f64> {
        let first = self.window.saturating_sub(1);
        (0..len)
            .map(|e| match e.checked_sub(first) {
                None => f64::NEG_INFINITY,
                Some(i) => match self.stats.get(i).or(self.stats.last()) {
                    Some(&(median, scale)) => median + self.z * scale,
                    None => f64::NEG_INFINITY,
                },
            })
            .collect()
    }
}

/// [`PhaseThresholds`] from the validation normal episodes' per-step scores.
pub fn phase_thresholds(
    val: &[Vec<f64>],
    window: usize,
    far: f64,
) -> Result<PhaseThresholds, MetricError> {
    let online: Vec<Vec<f64>> = val.iter().map(|s| window_scores(s, window)).collect();
    if online.iter().flatten().any(|v| !v.is_finite()) {
        return Err(MetricError::NonFinite("normal"));
    }
    let n = online.iter().map(Vec::len).max().unwrap_or(0);
    let stats: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(PHASE_HALF_WIDTH), i + PHASE_HALF_WIDTH);
            // Never empty: the longest episode has a window at i (the 0 is never read).
            let mut at: Vec<f64> = (online.iter())
                .flat_map(|w| w.iter().take(hi + 1).skip(lo))
                .copied()
                .collect();
            let m = stats::median(&mut at).unwrap_or(0.0);
            let mut dev: Vec<f64> = at.iter().map(|v| (v - m).abs()).collect();
            let mad = stats::median(&mut dev).unwrap_or(0.0);
            (m, (1.4826 * mad).max(1e-12))
        })
        .collect();
    let minima: Vec<f64> = online
        .iter()
        .filter(|w| !w.is_empty())
        .map(|w| {
            (w.iter().zip(&stats))
                .map(|(v, (m, sc))| (v - m) / sc)
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    Ok(PhaseThresholds {
        z: calibrate_threshold(&minima, far)?,
        stats,
        window,
    })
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
        // 1 % and 5 %, one θ, then per phase.
        assert_eq!(e.len(), 4);
        let shapes: Vec<ThresholdShape> = e.iter().map(|e| e.shape).collect();
        use ThresholdShape::{Constant, Phase};
        assert_eq!(shapes, [Constant, Constant, Phase, Phase]);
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

    #[test]
    fn phase_thresholds_follow_each_phase_by_hand() {
        // 10 validation episodes of 12 steps: steps 0..6 score 1 ± 0.01, steps 6.. score 5 ± 1
        // (a variable phase), alternating per episode so each phase has a spread.
        let val: Vec<Vec<f64>> = (0..10)
            .map(|i| {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                (0..12)
                    .map(|t| if t < 6 { 1.0 + 0.01 * sign } else { 5.0 + sign })
                    .collect()
            })
            .collect();
        let p = phase_thresholds(&val, 1, 0.01).unwrap();
        let thr = p.for_length(14);
        assert_eq!(thr.len(), 14);
        // Every episode's lowest standardised window is −0.674 (its low side, in either
        // phase), so θ is each phase's low side: 0.99 in the quiet phase, 4 in the variable
        // one (the steps between pool both phases). One θ for the episode would be the lowest
        // minimum, 0.99, which a drop from 5 to 3 in the variable phase never crosses.
        assert!(thr[..6].iter().all(|t| (t - 0.99).abs() < 1e-12), "{thr:?}");
        assert!(
            thr[8..12].iter().all(|t| (t - 4.0).abs() < 1e-12),
            "{thr:?}"
        );
        let mut drop = val[0].clone();
        drop[9] = 3.0;
        assert_eq!(detect(&drop, 8, &p.for_length(12), 1).delay, Some(1));
        assert_eq!(detect(&drop, 8, &[0.99; 12], 1).delay, None);
        // No validation episode alarms at its own θ (1 % of 10: the lowest minimum).
        for v in &val {
            assert!(alarms(v, &p.for_length(v.len()), 1).iter().all(|a| !a));
        }
        // Past the longest validation episode the last step's statistics hold.
        assert_eq!(thr[13], thr[11]);
        // With a window of 3 the first two steps have no threshold.
        let w3 = phase_thresholds(&val, 3, 0.05).unwrap().for_length(12);
        assert!(w3[..2].iter().all(|t| t.is_infinite()) && w3[2].is_finite());
        assert!(phase_thresholds(&[], 3, 0.01).is_err());
        assert!(phase_thresholds(&[vec![f64::NAN; 5]], 3, 0.01).is_err());
    }
}
