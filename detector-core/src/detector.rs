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
//! - the encoder's state comes from the step's observation ([`crate::blob::InputKind`]); for
//!   [`InputKind::ObservationDelta`](crate::blob::InputKind::ObservationDelta) the detector
//!   keeps the previous complete step's observation and the state is [o_t, o_t − o_{t−1}].
//!   The first step after [`Detector::reset`] (an episode start) has no previous observation:
//!   its difference is zero (o_{t−1} := o_t), and it is scored as usual (the trainer scores
//!   step 0 the same way). A degraded step (`None`, or not [`OBS_DIM`](crate::OBS_DIM) finite
//!   values) leaves the previous observation unknown, so the next complete step is a warm-up
//!   step too (zero difference): a difference across a lost step would span two control
//!   periods and read as a jump twice the normal motion. An observation whose reward is not
//!   finite was still received whole and is kept as the next step's previous one;
//!   [`InputKind::ObservationDelta2`](crate::blob::InputKind::ObservationDelta2) keeps the
//!   observation before it too, and its second difference is zero until two consecutive
//!   complete steps precede the current one;
//! - the alarm latches ([`StepReport::alarm_latched`]) until [`Detector::reset`] (a new episode or
//!   an operator acknowledging it), while the per-step state keeps following r_a.
//!   [`Detector::reset_episode`] starts a new episode and keeps the latch: the monitor's
//!   [`AlarmReset::Latched`](crate::can::monitor::AlarmReset::Latched) policy, where only a
//!   restart clears an alarm.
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
use crate::observation::Observation;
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
    /// The last step's observation, when that step was complete and finite (the motion state).
    previous: Option<Observation>,
    /// The observation before `previous`, when both were (the second difference); `Some` only
    /// while `previous` is.
    before_previous: Option<Observation>,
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
            previous: None,
            before_previous: None,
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

    /// Starts a new episode: empties the window, forgets the previous observation (the next
    /// step's difference is zero) and clears the latched alarm.
    pub fn reset(&mut self) {
        self.window.clear();
        self.previous = None;
        self.before_previous = None;
        self.degraded_run = 0;
        self.latched = false;
    }

    /// Starts a new episode but keeps a latched alarm: empties the window and forgets the
    /// previous observation, as [`Detector::reset`] does, and nothing else.
    pub fn reset_episode(&mut self) {
        self.window.clear();
        self.previous = None;
        self.before_previous = None;
        self.degraded_run = 0;
    }

    /// Clears a latched alarm (an operator's acknowledgement); the window and the previous
    /// observation are kept.
    pub fn clear_alarm(&mut self) {
        self.latched = false;
    }

    /// Whether an alarm has been raised since the last [`Detector::reset`].
    pub fn alarm_latched(&self) -> bool {
        self.latched
    }

    /// Whether the next step has a previous observation to take its difference from (false
    /// after a reset or a degraded step: that step is a motion warm-up, zero difference).
    pub fn has_previous_observation(&self) -> bool {
        self.previous.is_some()
    }

    /// Processes one control step: `Some(observation)` (the [`OBS_DIM`](crate::OBS_DIM) raw
    /// values decoded from CAN) when complete, `None` when degraded.
    pub fn step(&mut self, observation: Option<&[f32]>) -> StepReport {
        let previous = self.previous.take();
        let before_previous = self.before_previous.take();
        let inferred = observation.map(|o| {
            // The next step's previous observation: this one, if whole and finite; the one
            // before it is then this step's previous (consecutive, or unknown).
            self.previous = Observation::try_from(o)
                .ok()
                .filter(|o| o.iter().all(|v| v.is_finite()));
            if self.previous.is_some() {
                self.before_previous = previous;
            }
            self.encoder
                .infer_history(o, previous.as_ref(), before_previous.as_ref())
        });
        let reward = match inferred {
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
    use crate::blob::{Activation, InputKind, Numeric, OutputHead};
    use crate::owned::{episode_states, random_inputs, FloatMlp, OwnedModel, WeightScales};

    /// An encoder whose reward is obs[0] exactly (`owned::identity_reward_model`).
    fn identity_model(threshold: f32) -> Vec<u8> {
        crate::owned::identity_reward_model(9, threshold)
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
    fn reset_episode_empties_the_window_and_keeps_the_latch() {
        use DetectorState::*;
        let bytes = identity_model(0.5);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        for r in [0.1, 0.1, 0.1] {
            d.step(Some(&obs(r)));
        }
        assert!(d.alarm_latched());
        d.reset_episode();
        assert!(d.alarm_latched());
        let s = d.step(Some(&obs(0.9)));
        assert_eq!((s.state, s.alarm_latched), (WarmingUp, true));
        d.reset();
        assert!(!d.alarm_latched());
        assert!(!d.step(Some(&obs(0.9))).alarm_latched);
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

    /// A 38-input f32 model reading only the difference part: reward = (d₀ − 0.25) / 2 with
    /// d₀ = o_t[0] − o_{t−1}[0] (Normal head; every value exact in binary).
    fn delta_only_model(threshold: f32) -> Vec<u8> {
        let mut mlp = FloatMlp::random(38, &[], Activation::Identity, 0);
        mlp.norm_mean = vec![0.0; 38];
        mlp.norm_std = vec![1.0; 38];
        (mlp.norm_mean[19], mlp.norm_std[19]) = (0.25, 2.0);
        let l = &mut mlp.layers[0];
        l.weights = vec![0.0; 76];
        l.weights[19] = 1.0; // output 0 reads the difference of input 0 only
        l.bias = vec![0.0; 2];
        OwnedModel::from_f32(&mlp, 9, OutputHead::Normal)
            .with_input_kind(InputKind::ObservationDelta)
            .with_alarm(3, threshold)
            .to_bytes()
            .unwrap()
    }

    #[test]
    fn delta_state_warms_up_at_reset_and_after_a_degraded_step() {
        let bytes = delta_only_model(-10.0);
        let enc = RewardEncoder::from_bytes(&bytes).unwrap();
        assert_eq!(enc.input_kind(), InputKind::ObservationDelta);
        assert_eq!(enc.input_dim(), 38);
        let mut d = Detector::new(enc);
        assert!(!d.has_previous_observation());
        let mut reward = |o: Option<f32>| d.step(o.map(obs).as_ref().map(|o| &o[..])).reward;
        // Step 0: no previous observation, difference 0: (0 − 0.25) / 2, whatever o_0 is.
        assert_eq!(reward(Some(5.0)), Some(-0.125));
        // Step 1: d₀ = 5.5 − 5 = 0.5: (0.5 − 0.25) / 2.
        assert_eq!(reward(Some(5.5)), Some(0.125));
        // d₀ = −1.
        assert_eq!(reward(Some(4.5)), Some(-0.625));
        // A degraded step: the previous observation is unknown, so the next complete step
        // warms up again (not (2 − 4.5 − 0.25) / 2 across the gap).
        assert_eq!(reward(None), None);
        assert_eq!(reward(Some(2.0)), Some(-0.125));
        assert_eq!(reward(Some(2.5)), Some(0.125));
        // A refused observation (NaN) is no previous observation either.
        let mut nan = obs(1.0);
        nan[3] = f32::NAN;
        let s = d.step(Some(&nan));
        assert_eq!(
            s.degraded,
            Some(DegradedReason::Refused(InferenceError::NonFiniteInput {
                index: 3
            }))
        );
        assert!(!d.has_previous_observation());
        assert_eq!(d.step(Some(&obs(7.0))).reward, Some(-0.125));
        assert_eq!(d.step(Some(&obs(7.5))).reward, Some(0.125));
        // Reset (an episode start) forgets it too.
        assert!(d.has_previous_observation());
        d.reset();
        assert!(!d.has_previous_observation());
        assert_eq!(d.step(Some(&obs(-3.0))).reward, Some(-0.125));
        // The observation still has OBS_DIM values, not the state's 38.
        let s = d.step(Some(&[0.0; 38]));
        assert_eq!(
            s.degraded,
            Some(DegradedReason::Refused(InferenceError::WrongInputLength {
                expected: 19,
                found: 38
            }))
        );
        assert!(!d.has_previous_observation());
    }

    #[test]
    fn delta_difference_that_overflows_is_refused_and_the_observation_kept() {
        let bytes = delta_only_model(-10.0);
        let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
        d.step(Some(&obs(-f32::MAX)));
        // Finite observations, infinite difference: refused at the difference's index.
        let s = d.step(Some(&obs(f32::MAX)));
        assert_eq!(
            s.degraded,
            Some(DegradedReason::Refused(InferenceError::NonFiniteInput {
                index: 19
            }))
        );
        // The observation itself was whole: it is the next step's previous one.
        assert_eq!(d.step(Some(&obs(f32::MAX))).reward, Some(-0.125));
    }

    #[test]
    fn second_difference_state_follows_the_trainer_and_warms_up_after_a_lost_step() {
        let kind = InputKind::ObservationDelta2;
        let mlp = FloatMlp::random(57, &[16], Activation::Elu, 8);
        let mut ep: Vec<Observation> = Vec::new();
        for (t, o) in random_inputs(19, 12, 3).chunks_exact(19).enumerate() {
            let mut x: Observation = o.try_into().unwrap();
            x[0] = (t * t) as f32 * 0.01;
            ep.push(x);
        }
        let calib = episode_states(kind, &ep);
        assert_eq!(calib.len(), 12 * 57);
        // Steps 0 and 1 have no second difference; step 2 has o_2 − 2·o_1 + o_0.
        assert!(calib[38..57]
            .iter()
            .chain(&calib[57 + 38..114])
            .all(|v| *v == 0.0));
        assert_eq!(
            calib[114 + 38],
            (ep[2][0] - ep[1][0]) - (ep[1][0] - ep[0][0])
        );
        for m in [
            OwnedModel::from_f32(&mlp, 4, OutputHead::Beta),
            OwnedModel::quantize_int8(&mlp, 4, OutputHead::Beta, &calib).unwrap(),
        ] {
            let bytes = m
                .with_input_kind(kind)
                .with_alarm(3, 0.0)
                .to_bytes()
                .unwrap();
            let enc = RewardEncoder::from_bytes(&bytes).unwrap();
            assert_eq!(enc.input_kind(), kind);
            let want: Vec<f32> = calib
                .chunks_exact(57)
                .map(|s| enc.infer(s).unwrap().reward)
                .collect();
            let mut d = Detector::new(enc.clone());
            let got: Vec<f32> = ep
                .iter()
                .map(|o| d.step(Some(&o[..])).reward.unwrap())
                .collect();
            assert_eq!(got, want);
            // A lost step: the next two complete steps are warm-up again, as at an episode
            // start (the trainer's states of the episode that restarts there).
            d.reset();
            for o in &ep[..5] {
                d.step(Some(&o[..]));
            }
            assert!(d.step(None).degraded.is_some());
            let after: Vec<f32> = ep[6..]
                .iter()
                .map(|o| d.step(Some(&o[..])).reward.unwrap())
                .collect();
            let restart: Vec<f32> = episode_states(kind, &ep[6..])
                .chunks_exact(57)
                .map(|s| enc.infer(s).unwrap().reward)
                .collect();
            assert_eq!(after, restart);
        }
    }

    /// A random 38-64-64-2 model in each scheme, calibrated on episode states as the trainer
    /// exports it.
    fn delta_models() -> Vec<(Numeric, Vec<u8>, Vec<Observation>)> {
        let mlp = FloatMlp::random(38, &[64, 64], Activation::Elu, 5);
        let episode = |seed: u64| -> Vec<Observation> {
            let flat = random_inputs(19, 40, seed);
            let mut out: Vec<Observation> = Vec::new();
            for o in flat.chunks_exact(19) {
                let mut x: Observation = o.try_into().unwrap();
                // A smooth walk: small steps, so the difference has a range of its own.
                if let Some(p) = out.last() {
                    for (v, pv) in x.iter_mut().zip(p) {
                        *v = pv + 0.05 * *v;
                    }
                }
                out.push(x);
            }
            out
        };
        let kind = InputKind::ObservationDelta;
        let calib: Vec<f32> = (0..4)
            .flat_map(|s| episode_states(kind, &episode(s)))
            .collect();
        let ep = episode(99);
        [
            OwnedModel::from_f32(&mlp, 3, OutputHead::Beta),
            OwnedModel::quantize_int8(&mlp, 3, OutputHead::Beta, &calib).unwrap(),
            OwnedModel::quantize_int16x8(
                &mlp,
                3,
                OutputHead::Beta,
                &calib,
                WeightScales::PerChannel,
                4.0,
            )
            .unwrap(),
        ]
        .into_iter()
        .map(|m| {
            let m = m.with_input_kind(kind).with_alarm(3, 0.0);
            (m.numeric, m.to_bytes().unwrap(), ep.clone())
        })
        .collect()
    }

    #[test]
    fn every_scheme_scores_the_delta_state_the_trainer_builds() {
        let mut f32_rewards = Vec::new();
        for (numeric, bytes, ep) in delta_models() {
            let enc = RewardEncoder::from_bytes(&bytes).unwrap();
            assert_eq!(enc.blob().meta.numeric, numeric);
            let states = episode_states(InputKind::ObservationDelta, &ep);
            let mut d = Detector::new(enc.clone());
            let got: Vec<f32> = ep
                .iter()
                .map(|o| d.step(Some(&o[..])).reward.unwrap())
                .collect();
            // Bit for bit what the encoder gives on the host-built states…
            let want: Vec<f32> = states
                .chunks_exact(38)
                .map(|s| enc.infer(s).unwrap().reward)
                .collect();
            assert_eq!(got, want, "{numeric:?}");
            // … whose difference part is zero at step 0 and o_t − o_{t−1} after.
            assert!(states[19..38].iter().all(|v| *v == 0.0));
            assert_eq!(states[38 + 19 + 4], ep[1][4] - ep[0][4]);
            // and through `infer_observation` with an explicit previous observation.
            let r1 = enc.infer_observation(&ep[1], Some(&ep[0])).unwrap().reward;
            assert_eq!(r1, got[1]);
            let r0 = enc.infer_observation(&ep[0], None).unwrap().reward;
            assert_eq!(r0, got[0]);
            match numeric {
                Numeric::F32 => f32_rewards = got,
                _ => {
                    let err = got
                        .iter()
                        .zip(&f32_rewards)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0f32, f32::max);
                    std::println!("{numeric:?} delta model vs f32: max reward error {err}");
                    assert!(err < 0.05, "{numeric:?}: {err}");
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2_000))]

        /// Any sequence of observations (NaN, ±∞, huge, missing) through a delta model in
        /// every scheme: no panic, and a reward is either absent or finite.
        #[test]
        fn delta_detector_never_panics(
            steps in proptest::collection::vec(
                proptest::option::of(proptest::collection::vec(
                    proptest::prop_oneof![
                        -2.0f32..2.0,
                        proptest::prelude::Just(f32::NAN),
                        proptest::prelude::Just(f32::INFINITY),
                        proptest::prelude::Just(f32::MAX),
                        proptest::prelude::Just(-f32::MAX),
                    ],
                    17..21,
                )),
                1..12,
            ),
            resets in proptest::prelude::any::<u16>(),
        ) {
            for (_, bytes, _) in delta_models() {
                let mut d = Detector::new(RewardEncoder::from_bytes(&bytes).unwrap());
                for (k, o) in steps.iter().enumerate() {
                    if resets & (1 << (k % 16)) != 0 {
                        d.reset();
                    }
                    let s = d.step(o.as_deref());
                    proptest::prop_assert!(s.reward.is_none_or(f32::is_finite));
                    proptest::prop_assert_eq!(s.reward.is_none(), s.degraded.is_some());
                }
            }
        }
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
