//! The fault monitor: reward per step, window mean, and the normal / alarm / degraded state.
//!
//! Per control step the firmware hands the detector either a complete observation or the news
//! that the step was degraded (frames missing, late or corrupt). The rules:
//! - a complete step is scored: R_AVRIL is pushed into the window; once the window is full its
//!   mean r_a decides **Alarm** (r_a < threshold) or **Normal**;
//! - while the window fills after a reset the state is **WarmingUp** (no decision is possible);
//! - a degraded step is **Degraded**: never counted as normal, and it adds nothing to the window.
//!   The window keeps the rewards it had, so one lost step does not blind the monitor for the
//!   next `len` steps; after more than `len` consecutive degraded steps it is cleared, since its
//!   contents no longer describe the recent motion;
//! - non-finite values fail closed: a NaN or infinite reward (finite weights and inputs can
//!   still overflow) makes the step **Degraded** ([`DegradedReason::NonFiniteReward`]) and is
//!   *not* pushed into the window: it would stay there for `len` steps, and a NaN mean compares
//!   as "not below the threshold" (Normal), +∞ would hide every low reward beside it and −∞
//!   would raise alarms on them. Kept out, it costs one step, like a lost frame. A window mean
//!   that is not finite although every reward in it is (their sum overflowed) is **Degraded**
//!   too ([`DegradedReason::NonFiniteWindow`]); those rewards are real outputs and stay;
//! - the alarm latches ([`StepReport::alarm_latched`]) until [`Detector::reset`] (a new episode or
//!   an operator acknowledging it), while the per-step state keeps following r_a.
//!
//! ```
//! # use detector_core::owned::{FloatMlp, OwnedModel};
//! # use detector_core::blob::{Activation, OutputHead};
//! use detector_core::{Detector, DetectorState, RewardEncoder};
//! # let bytes = OwnedModel::from_f32(&FloatMlp::random(19, &[8], Activation::Elu, 1), 1, OutputHead::Beta)
//! #     .with_alarm(3, 0.0).to_bytes().unwrap();
//! let encoder = RewardEncoder::from_bytes(&bytes).unwrap();
//! let mut detector = Detector::new(encoder);
//! let obs = [0.1f32; 19];
//! assert_eq!(detector.step(Some(&obs)).state, DetectorState::WarmingUp);
//! assert_eq!(detector.step(None).state, DetectorState::Degraded);
//! ```

use core::fmt;

use crate::encoder::{InferenceError, RewardEncoder};
use crate::window::RewardWindow;

/// What the monitor concludes about one control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum DetectorState {
    /// The window is not yet full: no decision.
    WarmingUp = 0,
    /// r_a at or above the threshold.
    Normal = 1,
    /// r_a below the threshold: a fault is suspected.
    Alarm = 2,
    /// The step's observation was incomplete, stale or invalid.
    Degraded = 3,
}

impl DetectorState {
    /// The state from its wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::WarmingUp),
            1 => Some(Self::Normal),
            2 => Some(Self::Alarm),
            3 => Some(Self::Degraded),
            _ => None,
        }
    }
}

/// Why a step is [`DetectorState::Degraded`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DegradedReason {
    /// No complete observation: frames missing, late or corrupt (the firmware passed `None`).
    Incomplete,
    /// The encoder refused the observation.
    Refused(InferenceError),
    /// The encoder's reward was NaN or infinite; it was kept out of the window.
    NonFiniteReward,
    /// The window mean was NaN or infinite (the sum of its rewards overflowed).
    NonFiniteWindow,
}

impl fmt::Display for DegradedReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DegradedReason::Incomplete => write!(f, "observation incomplete"),
            DegradedReason::Refused(e) => write!(f, "observation refused: {e}"),
            DegradedReason::NonFiniteReward => write!(f, "reward is not finite"),
            DegradedReason::NonFiniteWindow => write!(f, "window mean is not finite"),
        }
    }
}

/// The detector's answer for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// R_AVRIL of this step (None when degraded; always finite).
    pub reward: Option<f32>,
    /// r_a over the window ending at this step (None while warming up or degraded; always
    /// finite).
    pub window_mean: Option<f32>,
    /// This step's state.
    pub state: DetectorState,
    /// Whether an alarm has been raised since the last reset.
    pub alarm_latched: bool,
    /// Why the step is degraded (Some exactly when `state` is Degraded).
    pub degraded: Option<DegradedReason>,
}

/// Counts of what the detector has seen since it was created.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DetectorCounters {
    /// Steps scored.
    pub scored: u32,
    /// Steps degraded (missing frames, refused observations, non-finite values).
    pub degraded: u32,
    /// Steps in alarm.
    pub alarms: u32,
}

/// The AVRIL fault monitor over one encoder.
#[derive(Debug, Clone)]
pub struct Detector<'a> {
    encoder: RewardEncoder<'a>,
    window: RewardWindow,
    threshold: f32,
    degraded_run: usize,
    latched: bool,
    counters: DetectorCounters,
}

impl<'a> Detector<'a> {
    /// A detector with the window length and threshold stored in the encoder's blob.
    pub fn new(encoder: RewardEncoder<'a>) -> Self {
        let meta = encoder.blob().meta;
        Self {
            window: RewardWindow::new(usize::from(meta.window_len)),
            threshold: meta.alarm_threshold,
            encoder,
            degraded_run: 0,
            latched: false,
            counters: DetectorCounters::default(),
        }
    }

    /// The encoder.
    pub fn encoder(&self) -> &RewardEncoder<'a> {
        &self.encoder
    }

    /// The alarm threshold in use.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// Replaces the alarm threshold (the blob's value is the default).
    pub fn set_threshold(&mut self, threshold: f32) {
        if threshold.is_finite() {
            self.threshold = threshold;
        }
    }

    /// Counters since creation.
    pub fn counters(&self) -> DetectorCounters {
        self.counters
    }

    /// Starts a new episode: empties the window and clears the latched alarm.
    pub fn reset(&mut self) {
        self.window.clear();
        self.degraded_run = 0;
        self.latched = false;
    }

    /// Processes one control step: `Some(observation)` when complete, `None` when degraded.
    pub fn step(&mut self, observation: Option<&[f32]>) -> StepReport {
        let reward = match observation.map(|o| self.encoder.infer(o)) {
            Some(Ok(p)) if p.reward.is_finite() => p.reward,
            Some(Ok(_)) => return self.degraded(DegradedReason::NonFiniteReward),
            Some(Err(e)) => return self.degraded(DegradedReason::Refused(e)),
            None => return self.degraded(DegradedReason::Incomplete),
        };
        self.degraded_run = 0;
        self.counters.scored = self.counters.scored.saturating_add(1);
        self.window.push(reward);
        let window_mean = self.window.mean();
        let state = match window_mean {
            None => DetectorState::WarmingUp,
            Some(m) if !m.is_finite() => {
                // The reward was scored and stays in the window; the verdict cannot be made.
                self.counters.degraded = self.counters.degraded.saturating_add(1);
                return StepReport {
                    reward: None,
                    window_mean: None,
                    state: DetectorState::Degraded,
                    alarm_latched: self.latched,
                    degraded: Some(DegradedReason::NonFiniteWindow),
                };
            }
            Some(m) if m < self.threshold => DetectorState::Alarm,
            Some(_) => DetectorState::Normal,
        };
        if state == DetectorState::Alarm {
            self.latched = true;
            self.counters.alarms = self.counters.alarms.saturating_add(1);
        }
        StepReport {
            reward: Some(reward),
            window_mean,
            state,
            alarm_latched: self.latched,
            degraded: None,
        }
    }

    fn degraded(&mut self, reason: DegradedReason) -> StepReport {
        self.counters.degraded = self.counters.degraded.saturating_add(1);
        self.degraded_run = self.degraded_run.saturating_add(1);
        if self.degraded_run > self.window.len() {
            self.window.clear();
        }
        StepReport {
            reward: None,
            window_mean: None,
            state: DetectorState::Degraded,
            alarm_latched: self.latched,
            degraded: Some(reason),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::{Activation, OutputHead};
    use crate::owned::{FloatMlp, OwnedModel};

    /// An encoder whose reward is a known function of one input: a 1-layer identity network
    /// with the Normal head, so reward = obs[0] exactly.
    fn identity_model(threshold: f32) -> Vec<u8> {
        let mut mlp = FloatMlp::random(19, &[], Activation::Identity, 0);
        mlp.norm_mean = vec![0.0; 19];
        mlp.norm_std = vec![1.0; 19];
        let l = &mut mlp.layers[0];
        l.weights = vec![0.0; 38];
        l.weights[0] = 1.0;
        l.bias = vec![0.0; 2];
        OwnedModel::from_f32(&mlp, 9, OutputHead::Normal)
            .with_alarm(3, threshold)
            .to_bytes()
            .unwrap()
    }

    /// reward = w0 · obs[0] + w1 · obs[1] (Normal head, f32): finite weights and inputs whose
    /// products overflow give an infinite or NaN reward from a valid blob.
    fn linear_model(w0: f32, w1: f32, threshold: f32) -> Vec<u8> {
        let mut mlp = FloatMlp::random(19, &[], Activation::Identity, 0);
        mlp.norm_mean = vec![0.0; 19];
        mlp.norm_std = vec![1.0; 19];
        let l = &mut mlp.layers[0];
        l.weights = vec![0.0; 38];
        (l.weights[0], l.weights[1]) = (w0, w1);
        l.bias = vec![0.0; 2];
        OwnedModel::from_f32(&mlp, 9, OutputHead::Normal)
            .with_alarm(3, threshold)
            .to_bytes()
            .unwrap()
    }

    fn obs2(a: f32, b: f32) -> [f32; 19] {
        let mut o = [0.0; 19];
        (o[0], o[1]) = (a, b);
        o
    }

    fn obs(r: f32) -> [f32; 19] {
        let mut o = [0.0; 19];
        o[0] = r;
        o
    }

    #[test]
    fn warms_up_then_alarms_below_threshold_and_latches() {
        use DetectorState::*;
        let bytes = identity_model(0.5);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        let got: Vec<_> = [0.9, 0.9, 0.9, 0.3, 0.2, 0.9, 0.9, 0.9]
            .iter()
            .map(|r| d.step(Some(&obs(*r))))
            .map(|s| (s.state, s.alarm_latched))
            .collect();
        let want = vec![
            (WarmingUp, false),
            (WarmingUp, false),
            (Normal, false), // 0.9
            (Normal, false), // (0.9 + 0.9 + 0.3) / 3 = 0.7
            (Alarm, true),   // (0.9 + 0.3 + 0.2) / 3 ≈ 0.467
            (Alarm, true),   // (0.3 + 0.2 + 0.9) / 3 ≈ 0.467
            (Normal, true),  // ≈ 0.667: state recovers, the latch holds
            (Normal, true),
        ];
        assert_eq!(got, want);
        assert_eq!(d.counters().alarms, 2);
        d.reset();
        let s = d.step(Some(&obs(0.9)));
        assert_eq!((s.state, s.alarm_latched), (WarmingUp, false));
    }

    #[test]
    fn degraded_steps_are_never_normal_and_keep_the_window() {
        let bytes = identity_model(0.5);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        for _ in 0..3 {
            d.step(Some(&obs(0.9)));
        }
        let s = d.step(None);
        assert_eq!(
            (s.state, s.reward, s.window_mean, s.degraded),
            (
                DetectorState::Degraded,
                None,
                None,
                Some(DegradedReason::Incomplete)
            )
        );
        // One degraded step: the window still holds three rewards.
        assert_eq!(d.step(Some(&obs(0.9))).state, DetectorState::Normal);
        // More than `len` degraded steps clear it.
        for _ in 0..4 {
            d.step(None);
        }
        assert_eq!(d.step(Some(&obs(0.9))).state, DetectorState::WarmingUp);
        assert_eq!(d.counters().degraded, 5);
    }

    #[test]
    fn refused_observation_is_degraded_with_reason() {
        let bytes = identity_model(0.5);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        let s = d.step(Some(&[0.0; 5]));
        assert_eq!(s.state, DetectorState::Degraded);
        assert!(matches!(
            s.degraded,
            Some(DegradedReason::Refused(
                InferenceError::WrongInputLength { .. }
            ))
        ));
    }

    #[test]
    fn state_codes_round_trip() {
        for s in [
            DetectorState::WarmingUp,
            DetectorState::Normal,
            DetectorState::Alarm,
            DetectorState::Degraded,
        ] {
            assert_eq!(DetectorState::from_code(s as u8), Some(s));
        }
        assert_eq!(DetectorState::from_code(4), None);
    }

    #[test]
    fn non_finite_reward_is_degraded_and_kept_out_of_the_window() {
        use DetectorState::*;
        let bytes = linear_model(2.0, -2.0, 0.5);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        let max = f32::MAX;
        let steps = [
            (obs2(0.45, 0.0), WarmingUp, None), // reward 0.9
            (obs2(0.45, 0.0), WarmingUp, None),
            (
                obs2(max, max),
                Degraded,
                Some(DegradedReason::NonFiniteReward),
            ), // ∞ − ∞
            (obs2(0.45, 0.0), Normal, None), // the window holds three 0.9, no NaN
            (
                obs2(max, 0.0),
                Degraded,
                Some(DegradedReason::NonFiniteReward),
            ), // +∞
            (
                obs2(-max, 0.0),
                Degraded,
                Some(DegradedReason::NonFiniteReward),
            ), // −∞
            (obs2(0.15, 0.0), Normal, None), // (0.9 + 0.9 + 0.3) / 3 = 0.7
        ];
        for (k, (o, state, reason)) in steps.iter().enumerate() {
            let s = d.step(Some(o));
            assert_eq!((s.state, s.degraded), (*state, *reason), "step {k}: {s:?}");
            assert!(s.reward.is_none_or(f32::is_finite), "step {k}: {s:?}");
            assert!(s.window_mean.is_none_or(f32::is_finite), "step {k}: {s:?}");
            if *state == Degraded {
                assert_eq!((s.reward, s.window_mean), (None, None));
            }
        }
        let s = d.step(Some(&obs2(0.45, 0.0)));
        assert!((s.window_mean.unwrap() - 0.7).abs() < 1e-6, "{s:?}");
        // −∞ raised no alarm, and the counters saw three degraded steps.
        assert!(!s.alarm_latched);
        assert_eq!((d.counters().scored, d.counters().degraded), (5, 3));
        assert_eq!(
            std::format!("{}", DegradedReason::NonFiniteReward),
            "reward is not finite"
        );
    }

    #[test]
    fn overflowing_window_mean_is_degraded() {
        use DetectorState::*;
        let bytes = identity_model(0.5);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        let big = obs(f32::MAX);
        let states: Vec<_> = [&big, &big, &big, &obs(0.9), &obs(0.9), &obs(0.9)]
            .iter()
            .map(|o| {
                let s = d.step(Some(&o[..]));
                assert!(s.window_mean.is_none_or(f32::is_finite), "{s:?}");
                (s.state, s.degraded)
            })
            .collect();
        let overflow = (Degraded, Some(DegradedReason::NonFiniteWindow));
        assert_eq!(
            states,
            vec![
                (WarmingUp, None),
                (WarmingUp, None),
                overflow,       // MAX + MAX + MAX
                overflow,       // MAX + MAX + 0.9
                (Normal, None), // (MAX + 0.9 + 0.9) / 3 is finite
                (Normal, None),
            ]
        );
        assert_eq!(d.counters().degraded, 2);
    }
}
