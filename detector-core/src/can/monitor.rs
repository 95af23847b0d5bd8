//! `Monitor`: the step assembler, the detector and the alarm-reset policy stepped as one unit:
//! sensor frames in, one detector frame per control step out, on a clock the firmware supplies.
//!
//! detector-core has no clock. The firmware passes a millisecond tick (`now_ms`, a free-running
//! `u32` such as SysTick's; it may wrap, intervals are taken with wrapping arithmetic and must
//! stay below 2³¹ ms) to [`Monitor::push`] and calls [`Monitor::tick`] from its main loop
//! (every few ms). Each call returns at most one [`MonitorOutput`]; the firmware sends its
//! `frame` before it pushes the next frame, so every step's verdict — an alarm above all — is
//! on the bus before anything a later step does (a reset included).
//!
//! **Never quiet.** A step is reported when its sixth frame arrives, when a later step's frame
//! arrives first, or:
//! - when it has been open for [`MonitorConfig::step_timeout_ms`] (default 75 ms, 1.5 control
//!   periods at 20 Hz): closed degraded with its missing-frame mask ([`StepSource::TimedOut`]);
//! - when no step is open, an episode is (a step has been reported since start-up), and no step
//!   was reported for [`MonitorConfig::silence_timeout_ms`] (default 250 ms, five control
//!   periods): a degraded frame for the step the monitor is waiting for (the last counter + 1,
//!   every frame missing, `0x3F`), repeated every `silence_timeout_ms` while the silence lasts
//!   ([`StepSource::Silence`]). A dead sensor, a cut bus or a stream the assembler drops as
//!   late thus reads `Degraded` on the bus within a quarter of a second, never as nothing.
//!   Each such step is a degraded step for the detector too, so after `window_len` of them
//!   the window is cleared.
//!
//! The assembler re-anchors to a restarted stream (see [`super::assembler`]: an
//! `episode_start` marker, or 8 late frames in a row), so a sensor restarting its counter is
//! followed again within one or two steps instead of ≈ 6 s.
//!
//! **Episode starts and the alarm-reset policy** ([`AlarmReset`]). A step marker flagged
//! `episode_start` starts a new episode: the window and the previous observation (motion state)
//! are reset before the step is scored. Whether that also clears a latched alarm is the policy:
//! - [`AlarmReset::PerEpisode`] (replays, evaluation: each episode judged on its own): the
//!   reset clears the latch, after the alarm's frames were sent; [`MonitorCounters::alarms_cleared`]
//!   counts the alarms so cleared;
//! - [`AlarmReset::Latched`] (a deployed monitor; the default): the alarm stays latched until
//!   restart ([`Monitor::clear_alarm`] is the operator's acknowledgement); an episode start
//!   resets only the window and the previous observation.
//!
//! CAN frames carry no sender: any node can send `0x080`. So episode starts are guarded:
//! - a **bare** marker, a step where the marker is the only frame that arrived, never resets
//!   (a real episode start comes with its sensor frames);
//! - resets are **rate-limited**: at most one per [`MonitorConfig::min_steps_between_resets`]
//!   reported steps (default 10, half a second at 20 Hz; more than the window, so a node
//!   flooding episode starts cannot keep the detector warming up, blind, forever);
//! - every refused one is counted ([`MonitorCounters::resets_refused`]), every applied one too
//!   ([`MonitorCounters::resets`]).
//!
//! ```
//! # use detector_core::owned::{FloatMlp, OwnedModel};
//! # use detector_core::blob::{Activation, OutputHead};
//! use detector_core::can::{step_messages, Monitor, MonitorConfig, StepSource};
//! use detector_core::{DetectorState, RewardEncoder};
//! # let bytes = OwnedModel::from_f32(&FloatMlp::random(19, &[8], Activation::Elu, 1), 1, OutputHead::Beta)
//! #     .with_alarm(3, 0.0).to_bytes().unwrap();
//! let encoder = RewardEncoder::from_bytes(&bytes).unwrap();
//! let mut monitor = Monitor::new(encoder, MonitorConfig::default());
//! let mut out = None;
//! for m in step_messages(0, true, &[0.1; 19]) {
//!     out = out.or(monitor.push(&m.to_raw(), 0));
//! }
//! assert_eq!(out.unwrap().frame.state, DetectorState::WarmingUp);
//! // Then the sensor goes silent: a degraded frame for step 1 once 250 ms have passed.
//! assert!(monitor.tick(249).is_none());
//! let silent = monitor.tick(250).unwrap();
//! assert_eq!((silent.source, silent.frame.counter, silent.frame.state),
//!            (StepSource::Silence, 1, DetectorState::Degraded));
//! ```

use super::assembler::slot;
use super::{
    AssembledStep, AssemblerConfig, DetectorOutputRepr, LinkCounters, Message, StatusRepr,
    StepAssembler,
};
use crate::detector::{Detector, StepReport};
use crate::encoder::RewardEncoder;

/// What an episode start does to a latched alarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlarmReset {
    /// Each episode is judged on its own: an episode start clears the latched alarm (replays).
    PerEpisode,
    /// The alarm stays latched until restart; an episode start resets only the window and the
    /// previous observation (a deployed monitor).
    Latched,
}

impl AlarmReset {
    /// The policy's name on command lines and in logs: `per-episode`, `latched`.
    pub fn name(&self) -> &'static str {
        match self {
            AlarmReset::PerEpisode => "per-episode",
            AlarmReset::Latched => "latched",
        }
    }

    /// The policy of a name given by [`AlarmReset::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "per-episode" => Some(AlarmReset::PerEpisode),
            "latched" => Some(AlarmReset::Latched),
            _ => None,
        }
    }
}

/// The monitor's timing and policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MonitorConfig {
    /// What an episode start does to a latched alarm. Default [`AlarmReset::Latched`].
    pub alarm_reset: AlarmReset,
    /// An open step is closed degraded this long after its first frame, ms. Default 75.
    pub step_timeout_ms: u32,
    /// With an episode open and no step open, a degraded frame is reported after this long
    /// without a step (and again every this long), ms. Default 250.
    pub silence_timeout_ms: u32,
    /// At most one reset per this many reported steps; an episode start sooner is refused
    /// (counted). Default 10. 0 or 1: every episode start with sensor frames resets.
    pub min_steps_between_resets: u16,
    /// How the assembler follows the step counter.
    pub assembler: AssemblerConfig,
}

impl MonitorConfig {
    /// The defaults (a deployed monitor at 20 Hz).
    pub const DEFAULT: Self = Self {
        alarm_reset: AlarmReset::Latched,
        step_timeout_ms: 75,
        silence_timeout_ms: 250,
        min_steps_between_resets: 10,
        assembler: AssemblerConfig::DEFAULT,
    };
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// What the monitor has done since start-up (the link's own counters are in [`LinkCounters`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MonitorCounters {
    /// Steps reported (detector frames produced), of every source.
    pub steps: u32,
    /// Open steps closed by the step timer.
    pub steps_timed_out: u32,
    /// Degraded frames reported for silence (no step for `silence_timeout_ms`).
    pub silent_steps: u32,
    /// Episode starts applied.
    pub resets: u32,
    /// Episode starts refused: bare markers, and those within `min_steps_between_resets`.
    pub resets_refused: u32,
    /// Alarms raised (the latch set; each is on the bus in that step's frame).
    pub alarms_raised: u32,
    /// Latched alarms an episode start cleared ([`AlarmReset::PerEpisode`] only).
    pub alarms_cleared: u32,
}

/// Why a step was reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepSource {
    /// Assembled from frames: complete, or closed by a later step's frame.
    Assembled,
    /// Closed by the step timer, degraded.
    TimedOut,
    /// No step at all for `silence_timeout_ms`: degraded, every frame missing.
    Silence,
    /// Closed by [`Monitor::flush`] (end of input).
    Flushed,
}

/// What a step's episode-start flag did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetOutcome {
    /// The episode was reset; `cleared_alarm` when a latched alarm was cleared with it.
    Applied {
        /// A latched alarm was cleared ([`AlarmReset::PerEpisode`]).
        cleared_alarm: bool,
    },
    /// Refused: the marker was the step's only frame.
    RefusedBare,
    /// Refused: the last reset was fewer than `min_steps_between_resets` steps ago.
    RefusedRateLimit,
}

/// One reported step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorOutput {
    /// The detector frame to send.
    pub frame: DetectorOutputRepr,
    /// The detector's report behind it.
    pub report: StepReport,
    /// Why the step was reported now.
    pub source: StepSource,
    /// What its episode-start flag did (None when the step had none).
    pub reset: Option<ResetOutcome>,
}

impl MonitorOutput {
    /// The detector frame as a CAN message.
    pub fn message(&self) -> Message {
        Message::DetectorOutput(self.frame)
    }
}

/// The fault monitor: assembler, detector and policies; bounded state, never panics.
#[derive(Debug, Clone)]
pub struct Monitor<'a> {
    detector: Detector<'a>,
    assembler: StepAssembler,
    config: MonitorConfig,
    counters: MonitorCounters,
    /// When the open step got its first frame.
    step_opened_at: Option<u32>,
    /// When the last step was reported (None: no episode yet).
    last_step_at: Option<u32>,
    /// Steps reported since the last applied reset (None: none yet).
    steps_since_reset: Option<u32>,
}

/// Milliseconds from `then` to `now` on a wrapping tick; 0 if `now` is before `then`.
fn elapsed(then: u32, now: u32) -> u32 {
    let d = now.wrapping_sub(then);
    if d > i32::MAX as u32 {
        0
    } else {
        d
    }
}

impl<'a> Monitor<'a> {
    /// A monitor running `encoder` with the blob's window and threshold.
    pub fn new(encoder: RewardEncoder<'a>, config: MonitorConfig) -> Self {
        Self {
            detector: Detector::new(encoder),
            assembler: StepAssembler::with_config(config.assembler),
            config,
            counters: MonitorCounters::default(),
            step_opened_at: None,
            last_step_at: None,
            steps_since_reset: None,
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &MonitorConfig {
        &self.config
    }

    /// The detector (threshold, counters).
    pub fn detector(&self) -> &Detector<'a> {
        &self.detector
    }

    /// The detector, to change its threshold.
    pub fn detector_mut(&mut self) -> &mut Detector<'a> {
        &mut self.detector
    }

    /// The step assembler.
    pub fn assembler(&self) -> &StepAssembler {
        &self.assembler
    }

    /// The link counters of the step assembler.
    pub fn link_counters(&self) -> &LinkCounters {
        self.assembler.counters()
    }

    /// The monitor's counters.
    pub fn counters(&self) -> &MonitorCounters {
        &self.counters
    }

    /// The operator acknowledges the alarm: clears the latch (under either policy). Counted
    /// in [`MonitorCounters::alarms_cleared`] when an alarm was latched.
    pub fn clear_alarm(&mut self) {
        if self.detector.alarm_latched() {
            self.counters.alarms_cleared = self.counters.alarms_cleared.saturating_add(1);
        }
        self.detector.clear_alarm();
    }

    /// The status frame for the current counters.
    pub fn status(&self) -> StatusRepr {
        let link = self.assembler.counters();
        StatusRepr::saturating(
            self.detector.encoder().blob().meta.model_id,
            link.bad(),
            link.frames_missing,
            link.late,
        )
    }

    /// Pushes a received frame (any `embedded-can` implementation) at `now_ms`; returns the
    /// step it completed or forced closed.
    pub fn push<F: embedded_can::Frame>(
        &mut self,
        frame: &F,
        now_ms: u32,
    ) -> Option<MonitorOutput> {
        let closed = self.assembler.push(frame);
        self.after_push(closed, now_ms)
    }

    /// Pushes a parsed frame at `now_ms`.
    pub fn push_message(&mut self, message: Message, now_ms: u32) -> Option<MonitorOutput> {
        let closed = self.assembler.push_message(message);
        self.after_push(closed, now_ms)
    }

    fn after_push(&mut self, closed: Option<AssembledStep>, now_ms: u32) -> Option<MonitorOutput> {
        self.step_opened_at = match (self.assembler.has_open_step(), self.step_opened_at) {
            (false, _) => None,
            (true, Some(t)) if closed.is_none() => Some(t),
            (true, _) => Some(now_ms),
        };
        closed.map(|step| self.report(step, StepSource::Assembled, Some(now_ms)))
    }

    /// Runs the timers at `now_ms`: closes a step open for `step_timeout_ms`, or reports a
    /// silent step after `silence_timeout_ms` without one. Call it every few ms.
    pub fn tick(&mut self, now_ms: u32) -> Option<MonitorOutput> {
        if let Some(opened) = self.step_opened_at {
            if elapsed(opened, now_ms) < self.config.step_timeout_ms {
                return None;
            }
            self.step_opened_at = None;
            let step = self.assembler.flush()?;
            self.counters.steps_timed_out = self.counters.steps_timed_out.saturating_add(1);
            return Some(self.report(step, StepSource::TimedOut, Some(now_ms)));
        }
        let (Some(last_at), Some(last)) = (self.last_step_at, self.assembler.last_closed()) else {
            return None;
        };
        if self.assembler.has_open_step()
            || elapsed(last_at, now_ms) < self.config.silence_timeout_ms
        {
            return None;
        }
        self.counters.silent_steps = self.counters.silent_steps.saturating_add(1);
        let step = AssembledStep {
            counter: last.wrapping_add(1),
            episode_start: false,
            observation: None,
            missing: slot::ALL,
        };
        Some(self.report(step, StepSource::Silence, Some(now_ms)))
    }

    /// Closes the open step now (end of input).
    pub fn flush(&mut self) -> Option<MonitorOutput> {
        self.step_opened_at = None;
        let step = self.assembler.flush()?;
        Some(self.report(step, StepSource::Flushed, None))
    }

    fn report(
        &mut self,
        step: AssembledStep,
        source: StepSource,
        now: Option<u32>,
    ) -> MonitorOutput {
        let reset = step.episode_start.then(|| self.episode_start(&step));
        let latched_before = self.detector.alarm_latched();
        let report = self
            .detector
            .step(step.observation.as_ref().map(|o| &o[..]));
        if report.alarm_latched && !latched_before {
            self.counters.alarms_raised = self.counters.alarms_raised.saturating_add(1);
        }
        self.counters.steps = self.counters.steps.saturating_add(1);
        self.steps_since_reset = self.steps_since_reset.map(|n| n.saturating_add(1));
        if now.is_some() {
            self.last_step_at = now;
        }
        MonitorOutput {
            frame: DetectorOutputRepr {
                counter: step.counter,
                reward: report.reward,
                window_mean: report.window_mean,
                state: report.state,
                alarm_latched: report.alarm_latched,
                missing: step.missing,
            },
            report,
            source,
            reset,
        }
    }

    fn episode_start(&mut self, step: &AssembledStep) -> ResetOutcome {
        let refused = if step.missing == slot::ALL & !slot::MARKER {
            Some(ResetOutcome::RefusedBare)
        } else if self
            .steps_since_reset
            .is_some_and(|n| n < u32::from(self.config.min_steps_between_resets))
        {
            Some(ResetOutcome::RefusedRateLimit)
        } else {
            None
        };
        if let Some(r) = refused {
            self.counters.resets_refused = self.counters.resets_refused.saturating_add(1);
            return r;
        }
        let cleared_alarm = match self.config.alarm_reset {
            AlarmReset::PerEpisode => {
                let latched = self.detector.alarm_latched();
                self.detector.reset();
                latched
            }
            AlarmReset::Latched => {
                self.detector.reset_episode();
                false
            }
        };
        if cleared_alarm {
            self.counters.alarms_cleared = self.counters.alarms_cleared.saturating_add(1);
        }
        self.counters.resets = self.counters.resets.saturating_add(1);
        self.steps_since_reset = Some(0);
        ResetOutcome::Applied { cleared_alarm }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{step_messages, RawFrame, StepMarkerRepr};
    use crate::detector::DetectorState;
    use proptest::prelude::*;

    /// reward = obs[0] (identity f32 layer, Normal head), window 3, alarm below 0.5.
    fn identity_blob() -> Vec<u8> {
        crate::owned::identity_reward_model(0xA1A2, 0.5)
            .to_bytes()
            .unwrap()
    }

    fn obs(r: f32) -> [f32; 19] {
        let mut o = [0.0; 19];
        o[0] = r;
        o
    }

    /// Pushes one whole step (reward `r`) at `now`; the outputs it produced.
    fn step(m: &mut Monitor<'_>, counter: u8, start: bool, r: f32, now: u32) -> Vec<MonitorOutput> {
        step_messages(counter, start, &obs(r))
            .iter()
            .filter_map(|f| m.push(&f.to_raw(), now))
            .collect()
    }

    fn one(v: Vec<MonitorOutput>) -> MonitorOutput {
        assert_eq!(v.len(), 1, "{v:?}");
        v[0]
    }

    /// A bare `episode_start` marker (bytes as on the bus: counter, flag 0x01).
    fn bare_marker(counter: u8) -> RawFrame {
        RawFrame::standard(crate::can::ids::STEP_MARKER, &[counter, 0x01]).unwrap()
    }

    /// Steps 0–2 normal, 3–5 low: the alarm latches at step 4.
    fn raise_alarm(m: &mut Monitor<'_>) {
        for (k, r) in [0.9, 0.9, 0.9, 0.1, 0.1, 0.1].iter().enumerate() {
            one(step(m, k as u8, k == 0, *r, 50 * k as u32));
        }
        assert!(m.detector().alarm_latched());
        assert_eq!(m.counters().alarms_raised, 1);
    }

    fn config(policy: AlarmReset) -> MonitorConfig {
        MonitorConfig {
            alarm_reset: policy,
            ..MonitorConfig::default()
        }
    }

    #[test]
    fn latched_policy_keeps_the_alarm_across_an_episode_start() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            MonitorConfig::default(),
        );
        assert_eq!(m.config().alarm_reset, AlarmReset::Latched);
        raise_alarm(&mut m);
        // A real episode start, 10 steps after the first one: applied, the window restarts…
        for k in 6..10u8 {
            one(step(&mut m, k, false, 0.9, 50 * u32::from(k)));
        }
        let o = one(step(&mut m, 10, true, 0.9, 500));
        assert_eq!(
            o.reset,
            Some(ResetOutcome::Applied {
                cleared_alarm: false
            })
        );
        assert_eq!(o.frame.state, DetectorState::WarmingUp);
        // … and the alarm stays latched.
        assert!(o.frame.alarm_latched);
        assert_eq!((m.counters().resets, m.counters().alarms_cleared), (2, 0));
        // Only the operator clears it (the window is kept).
        m.clear_alarm();
        let o = one(step(&mut m, 11, false, 0.9, 550));
        assert_eq!(
            (o.frame.state, o.frame.alarm_latched),
            (DetectorState::WarmingUp, false)
        );
        assert_eq!(
            one(step(&mut m, 12, false, 0.9, 600)).frame.state,
            DetectorState::Normal
        );
        assert_eq!(m.counters().alarms_cleared, 1);
    }

    #[test]
    fn bare_episode_start_marker_never_resets() {
        for policy in [AlarmReset::PerEpisode, AlarmReset::Latched] {
            let bytes = identity_blob();
            let mut m = Monitor::new(RewardEncoder::from_bytes(&bytes).unwrap(), config(policy));
            raise_alarm(&mut m);
            for k in 6..20u8 {
                one(step(&mut m, k, false, 0.1, 50 * u32::from(k)));
            }
            // Any node sends 0x080 [20, 0x01]; the real step 21 follows.
            assert!(m.push(&bare_marker(20), 1000).is_none());
            let out = step(&mut m, 21, false, 0.9, 1050);
            assert_eq!(out.len(), 2, "{out:?}");
            let closed = out[0];
            assert_eq!(closed.frame.counter, 20);
            assert_eq!(closed.frame.missing, 0x1F);
            assert_eq!(closed.reset, Some(ResetOutcome::RefusedBare));
            assert!(closed.frame.alarm_latched, "{policy:?}");
            assert_eq!((m.counters().resets, m.counters().resets_refused), (1, 1));
        }
    }

    #[test]
    fn per_episode_reset_clears_the_alarm_after_its_frame_and_is_rate_limited() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            config(AlarmReset::PerEpisode),
        );
        raise_alarm(&mut m); // the alarm frames of steps 4 and 5 were handed out first
                             // An episode start 6 steps after the last reset: refused, the alarm stays.
        let o = one(step(&mut m, 6, true, 0.9, 300));
        assert_eq!(o.reset, Some(ResetOutcome::RefusedRateLimit));
        assert!(o.frame.alarm_latched);
        for k in 7..10u8 {
            one(step(&mut m, k, false, 0.9, 50 * u32::from(k)));
        }
        // 10 steps after: applied, the alarm is cleared and counted.
        let o = one(step(&mut m, 10, true, 0.9, 500));
        assert_eq!(
            o.reset,
            Some(ResetOutcome::Applied {
                cleared_alarm: true
            })
        );
        assert_eq!(
            (o.frame.state, o.frame.alarm_latched),
            (DetectorState::WarmingUp, false)
        );
        let c = *m.counters();
        assert_eq!(
            (
                c.resets,
                c.resets_refused,
                c.alarms_raised,
                c.alarms_cleared
            ),
            (2, 1, 1, 1)
        );
        // Flooding episode starts cannot keep the detector warming up: it decides again.
        let states: Vec<_> = (11..31u8)
            .map(|k| {
                one(step(&mut m, k, true, 0.9, 50 * u32::from(k)))
                    .frame
                    .state
            })
            .collect();
        assert!(
            states
                .iter()
                .filter(|s| **s == DetectorState::Normal)
                .count()
                >= 14,
            "{states:?}"
        );
        assert_eq!(m.counters().resets, 4); // at steps 20 and 30
    }

    #[test]
    fn silence_yields_a_degraded_frame_every_timeout() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            MonitorConfig::default(),
        );
        // No episode yet: silence is not a fault.
        assert!(m.tick(10_000).is_none());
        one(step(&mut m, 7, true, 0.9, 10_000));
        assert!(m.tick(10_249).is_none());
        let o = m.tick(10_250).unwrap();
        assert_eq!(o.source, StepSource::Silence);
        let b = o.frame.to_bytes();
        // Step 8, degraded (state 3), every frame missing.
        assert_eq!(b, [0x08, 0, 0, 0, 0, 0x03, 0x3F, 0]);
        assert!(m.tick(10_499).is_none());
        assert_eq!(m.tick(10_500).unwrap().frame.counter, 8);
        assert_eq!(m.counters().silent_steps, 2);
        // The stream resumes at step 8: reported as usual.
        assert_eq!(one(step(&mut m, 8, false, 0.9, 10_510)).frame.counter, 8);
    }

    #[test]
    fn open_step_times_out_then_silence_follows() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            MonitorConfig::default(),
        );
        one(step(&mut m, 0, true, 0.9, 0));
        let frames = step_messages(1, false, &obs(0.9));
        for f in &frames[..3] {
            assert!(m.push(&f.to_raw(), 50).is_none());
        }
        assert!(m.tick(124).is_none());
        let o = m.tick(125).unwrap();
        assert_eq!(
            (o.source, o.frame.counter, o.frame.missing),
            (StepSource::TimedOut, 1, 0x1C)
        );
        assert!(m.tick(374).is_none());
        assert_eq!(m.tick(375).unwrap().source, StepSource::Silence);
        assert_eq!(m.counters().steps_timed_out, 1);
    }

    #[test]
    fn a_stream_dropped_as_late_is_reported_degraded_then_followed() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            MonitorConfig::default(),
        );
        one(step(&mut m, 100, true, 0.9, 0));
        // The sensor restarts at counter 0, no episode-start flag, 20 Hz.
        let mut out = Vec::new();
        for k in 0..4u8 {
            let t = 50 * (u32::from(k) + 1);
            out.extend(step(&mut m, k, false, 0.9, t));
            out.extend(m.tick(t + 1));
        }
        // Step 0's frames and step 1's marker and first IMU frame were late; the ninth frame
        // re-anchored: step 1 degraded, steps 2 and 3 complete.
        let got: Vec<_> = out
            .iter()
            .map(|o| (o.frame.counter, o.frame.missing))
            .collect();
        assert_eq!(got, vec![(1, 0x21), (2, 0), (3, 0)]);
        assert_eq!((m.link_counters().late, m.link_counters().resyncs), (8, 1));
    }

    #[test]
    fn timer_intervals_survive_the_tick_wrapping() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            MonitorConfig::default(),
        );
        let t0 = u32::MAX - 100;
        one(step(&mut m, 0, true, 0.9, t0));
        assert!(m.tick(t0.wrapping_add(249)).is_none());
        assert!(m.tick(t0.wrapping_add(250)).is_some());
        // A tick from before the last step (a clock that stepped back) is no timeout.
        assert!(m.tick(t0 - 1000).is_none());
    }

    #[test]
    fn monitor_state_is_small_and_fixed() {
        let (monitor, detector, assembler) = (
            core::mem::size_of::<Monitor<'static>>(),
            core::mem::size_of::<Detector<'static>>(),
            core::mem::size_of::<StepAssembler>(),
        );
        std::println!("Monitor {monitor} B = Detector {detector} B + StepAssembler {assembler} B + timers, counters");
        assert!(monitor <= detector + assembler + 96, "{monitor}");
    }

    #[test]
    fn alarm_reset_names_round_trip() {
        for p in [AlarmReset::PerEpisode, AlarmReset::Latched] {
            assert_eq!(AlarmReset::from_name(p.name()), Some(p));
        }
        assert_eq!(AlarmReset::from_name("never"), None);
    }

    #[test]
    fn status_frame_carries_the_link_counters() {
        let bytes = identity_blob();
        let mut m = Monitor::new(
            RewardEncoder::from_bytes(&bytes).unwrap(),
            MonitorConfig::default(),
        );
        one(step(&mut m, 3, true, 0.9, 0));
        m.push(&RawFrame::standard(0x3FF, &[0; 8]).unwrap(), 1); // unknown id: bad
        m.push_message(
            Message::StepMarker(StepMarkerRepr {
                counter: 3,
                episode_start: false,
            }),
            2,
        ); // late
        let b = m.status().to_bytes();
        assert_eq!(b, [0xA2, 0xA1, 0x01, 0x00, 0x00, 0x00, 0x01, 0x00]);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2_000))]

        /// Any frames at any times: never a panic; a silence longer than the timeout after a
        /// reported step always yields a degraded frame; every output is finite.
        #[test]
        fn monitor_never_panics_and_never_goes_quiet(
            frames in proptest::collection::vec(
                (0u16..0x800, proptest::collection::vec(any::<u8>(), 0..=8), 0u32..400),
                1..60,
            ),
            policy in proptest::bool::ANY,
        ) {
            let bytes = identity_blob();
            let policy = if policy { AlarmReset::PerEpisode } else { AlarmReset::Latched };
            let mut m = Monitor::new(RewardEncoder::from_bytes(&bytes).unwrap(), config(policy));
            let mut now = 0u32;
            for (id, data, dt) in &frames {
                let id = [0x080, 0x181, 0x182, 0x183, 0x184, 0x185].get(usize::from(*id % 8)).copied().unwrap_or(*id);
                now = now.wrapping_add(*dt);
                let f = RawFrame::standard(id, data).unwrap();
                for o in m.push(&f, now).into_iter().chain(m.tick(now)) {
                    prop_assert!(o.frame.reward.is_none_or(f32::is_finite));
                    prop_assert!(o.frame.window_mean.is_none_or(f32::is_finite));
                }
            }
            if m.counters().steps > 0 {
                // Silence: within step_timeout + silence_timeout, a degraded frame.
                let mut degraded = false;
                for t in 1..=(75 + 250) {
                    if let Some(o) = m.tick(now.wrapping_add(t)) {
                        degraded |= o.frame.state == DetectorState::Degraded;
                    }
                }
                prop_assert!(degraded);
            }
            let c = m.counters();
            prop_assert!(c.alarms_cleared <= c.alarms_raised);
            prop_assert_eq!(m.link_counters().accounted(), frames.len() as u64);
        }
    }
}
