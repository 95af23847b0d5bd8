//! Alarm threshold calibration on normal data only, and detection delay at that threshold,
//! with the device's semantics (`detector_core::detector`): online, the window at step t is the
//! mean score of steps t−w+1 … t (Eq. 6's r_a(o_{t−w+1}), known at step t), and the monitor
//! alarms when it is **below** the threshold.
//!
//! A fault injected at step t₀ is *detected within k steps* if the first alarm at or after t₀
//! comes at step t₀ + d with d < k (the paper's horizon: k = 3, so the window ending at t₀ + 2,
//! which is r_a(o_{t₀}), is the last one that counts). An alarm before t₀ is an early (false)
//! alarm and is reported apart.

use serde::{Deserialize, Serialize};

use crate::metrics::{window_scores, FaultyScores, MetricError};

/// The threshold at which at most `false_alarm_rate` of the normal windows are below it.
/// `normal_windows` are window scores of held-out **normal** episodes (never faults).
pub fn calibrate_threshold(
    normal_windows: &[f64],
    false_alarm_rate: f64,
) -> Result<f64, MetricError> {
    if normal_windows.is_empty() {
        return Err(MetricError::Empty("normal"));
    }
    if normal_windows.iter().any(|v| !v.is_finite()) {
        return Err(MetricError::NonFinite("normal"));
    }
    let mut s = normal_windows.to_vec();
    s.sort_by(f64::total_cmp);
    let rate = if false_alarm_rate.is_finite() {
        false_alarm_rate.clamp(0.0, 1.0)
    } else {
        0.0
    };
    // #{v < s[k]} ≤ k ≤ rate·n for k = ⌊rate·n⌋; at rate 1 every window may alarm.
    let k = (rate * s.len() as f64).floor() as usize;
    Ok(s.get(k).copied().unwrap_or(f64::INFINITY))
}

/// What happened in one faulty episode at a given threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Detection {
    /// Injection step t₀.
    pub injection_step: u32,
    /// Steps from t₀ to the first alarm at or after it (`None`: never).
    pub delay: Option<usize>,
    /// Whether an alarm fired before t₀.
    pub early_alarm: bool,
}

/// Detection outcomes of faulty episodes at `threshold` with windows of `window` steps.
pub fn detections(faulty: &[FaultyScores], threshold: f64, window: usize) -> Vec<Detection> {
    faulty
        .iter()
        .map(|f| {
            // Online window ending at step t = index + window − 1.
            let online = window_scores(&f.scores, window);
            let t0 = f.injection_step as usize;
            let alarm_at = |i: usize| online[i] < threshold;
            let end = |i: usize| i + window.max(1) - 1;
            let early_alarm = (0..online.len()).any(|i| end(i) < t0 && alarm_at(i));
            let delay = (0..online.len())
                .find(|&i| end(i) >= t0 && alarm_at(i))
                .map(|i| end(i) - t0);
            Detection {
                injection_step: f.injection_step,
                delay,
                early_alarm,
            }
        })
        .collect()
}

/// Fraction of detections with a delay below `horizon` steps (the paper: 3).
pub fn detection_rate(detections: &[Detection], horizon: usize) -> Option<f64> {
    if detections.is_empty() {
        return None;
    }
    let hit = detections
        .iter()
        .filter(|d| d.delay.is_some_and(|x| x < horizon))
        .count();
    Some(hit as f64 / detections.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::WINDOW;

    #[test]
    fn threshold_bounds_the_false_alarm_rate() {
        let normal: Vec<f64> = (0..100).map(|i| f64::from(i) / 100.0).collect();
        for rate in [0.0, 0.01, 0.05, 0.1, 0.5] {
            let thr = calibrate_threshold(&normal, rate).unwrap();
            let below = normal.iter().filter(|v| **v < thr).count();
            assert!(
                below as f64 <= rate * 100.0 + 1e-9,
                "rate {rate}: {below} below {thr}"
            );
            assert_eq!(
                below,
                (rate * 100.0).floor() as usize,
                "not needlessly strict"
            );
        }
        assert_eq!(calibrate_threshold(&normal, 1.0).unwrap(), f64::INFINITY);
        // Ties never push the realised rate over the target.
        let tied = [0.5; 10];
        let thr = calibrate_threshold(&tied, 0.3).unwrap();
        assert_eq!(tied.iter().filter(|v| **v < thr).count(), 0);
        assert!(calibrate_threshold(&[], 0.1).is_err());
        assert!(calibrate_threshold(&[f64::NAN], 0.1).is_err());
    }

    #[test]
    fn delays_follow_the_online_window() {
        // Scores: 1 until the drop, 0 after; threshold 0.5 with a 3-step window: the online mean
        // falls below 0.5 once two of its three steps are 0.
        let ep = |t0: u32, drop: usize| FaultyScores {
            injection_step: t0,
            scores: (0..12).map(|i| if i >= drop { 0.0 } else { 1.0 }).collect(),
        };
        let d = detections(&[ep(3, 4), ep(3, 8), ep(3, 1), ep(5, 20)], 0.5, WINDOW);
        // Drop at 4: steps 4, 5 are 0 → the window ending at 5 alarms: delay 2 (< 3: detected).
        assert_eq!(d[0].delay, Some(2));
        assert!(!d[0].early_alarm);
        // Drop at 8: window ending at 9, delay 6 (too late for the 3-step horizon).
        assert_eq!(d[1].delay, Some(6));
        // Drop before the injection: an early alarm, and the alarm persists at t₀.
        assert!(d[2].early_alarm);
        assert_eq!(d[2].delay, Some(0));
        // Never drops.
        assert_eq!(d[3].delay, None);
        assert_eq!(detection_rate(&d, 3), Some(0.5));
        assert_eq!(detection_rate(&[], 3), None);
    }
}
