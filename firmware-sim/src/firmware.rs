//! The firmware main loop, as it would run on the microcontroller:
//!
//! ```text
//! receive path (interrupt):  frame → bounded RxQueue            (never blocks, counts overflow)
//! main loop:                 RxQueue → StepAssembler → Detector → detector frame (one per step)
//!                            step timer → close a stale step as degraded
//!                            status timer → status frame (model id, bad / missing / late)
//! ```
//! [`Firmware`] is the state and the per-event logic (no I/O, unit-testable); [`run`] is the
//! loop over a [`Bus`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use detector_core::can::{
    AssembledStep, DetectorOutputRepr, LinkCounters, Message, RawFrame, StatusRepr, StepAssembler,
};
use detector_core::{Detector, RewardEncoder};
use serde::Serialize;

use crate::bus::{Bus, BusError};
use crate::rx_queue::Received;

/// Timing of the firmware.
#[derive(Debug, Clone, Copy)]
pub struct FirmwareConfig {
    /// How often the status frame is sent.
    pub status_period: Duration,
    /// How long a step may stay open before it is closed as degraded (1.5 control periods).
    pub step_timeout: Duration,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        Self {
            status_period: Duration::from_secs(1),
            step_timeout: Duration::from_millis(75),
        }
    }
}

/// What the firmware has done since start-up.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct FirmwareCounters {
    /// Frames taken from the receive queue.
    pub frames_received: u64,
    /// Frames the receive queue dropped because it was full.
    pub rx_overflow: u64,
    /// Detector frames sent (one per closed step).
    pub detector_frames_sent: u64,
    /// Status frames sent.
    pub status_frames_sent: u64,
    /// Sends the bus refused.
    pub send_errors: u64,
    /// Steps scored with a complete observation.
    pub steps_complete: u64,
    /// Steps reported degraded.
    pub steps_degraded: u64,
    /// Steps reported in alarm.
    pub alarm_steps: u64,
    /// Steps closed by the step timer.
    pub steps_timed_out: u64,
}

/// The firmware's state.
pub struct Firmware<'a> {
    detector: Detector<'a>,
    assembler: StepAssembler,
    config: FirmwareConfig,
    counters: FirmwareCounters,
    last_status: Option<Instant>,
    step_opened_at: Option<Instant>,
}

impl<'a> Firmware<'a> {
    /// Firmware running `encoder` with the blob's window and threshold.
    pub fn new(encoder: RewardEncoder<'a>, config: FirmwareConfig) -> Self {
        Self {
            detector: Detector::new(encoder),
            assembler: StepAssembler::new(),
            config,
            counters: FirmwareCounters::default(),
            last_status: None,
            step_opened_at: None,
        }
    }

    /// The detector (threshold, counters).
    pub fn detector_mut(&mut self) -> &mut Detector<'a> {
        &mut self.detector
    }

    /// Firmware counters.
    pub fn counters(&self) -> FirmwareCounters {
        self.counters
    }

    /// The link counters of the step assembler.
    pub fn link_counters(&self) -> LinkCounters {
        *self.assembler.counters()
    }

    /// Handles one received frame; returns the detector frame if a step closed.
    pub fn on_frame(&mut self, frame: &RawFrame, now: Instant) -> Option<RawFrame> {
        self.counters.frames_received += 1;
        let closed = self.assembler.push(frame);
        self.step_opened_at = match (
            self.assembler.has_open_step(),
            self.step_opened_at,
            closed.is_some(),
        ) {
            (false, _, _) => None,
            (true, Some(t), false) => Some(t),
            (true, _, _) => Some(now),
        };
        closed.map(|step| self.report(step))
    }

    /// Runs the timers: a stale step is closed as degraded, the status frame falls due.
    pub fn on_tick(&mut self, now: Instant) -> [Option<RawFrame>; 2] {
        let mut out = [None, None];
        if let Some(t) = self.step_opened_at {
            if now.duration_since(t) >= self.config.step_timeout {
                self.step_opened_at = None;
                if let Some(step) = self.assembler.flush() {
                    self.counters.steps_timed_out += 1;
                    out[0] = Some(self.report(step));
                }
            }
        }
        let due = self
            .last_status
            .is_none_or(|t| now.duration_since(t) >= self.config.status_period);
        if due {
            self.last_status = Some(now);
            out[1] = Some(self.status_frame());
        }
        out
    }

    /// Closes the open step now (end of input), returning its detector frame.
    pub fn flush_step(&mut self) -> Option<RawFrame> {
        self.step_opened_at = None;
        let step = self.assembler.flush()?;
        Some(self.report(step))
    }

    /// The status frame for the current counters.
    pub fn status_frame(&self) -> RawFrame {
        let link = self.assembler.counters();
        let status = StatusRepr::saturating(
            self.detector.encoder().blob().meta.model_id,
            link.bad(),
            link.frames_missing,
            link.late,
        );
        Message::Status(status).to_raw()
    }

    fn report(&mut self, step: AssembledStep) -> RawFrame {
        if step.episode_start {
            self.detector.reset();
        }
        let report = self
            .detector
            .step(step.observation.as_ref().map(|o| &o[..]));
        match report.state {
            detector_core::DetectorState::Degraded => self.counters.steps_degraded += 1,
            detector_core::DetectorState::Alarm => {
                self.counters.alarm_steps += 1;
                self.counters.steps_complete += 1;
            }
            _ => self.counters.steps_complete += 1,
        }
        Message::DetectorOutput(DetectorOutputRepr {
            counter: step.counter,
            reward: report.reward,
            window_mean: report.window_mean,
            state: report.state,
            alarm_latched: report.alarm_latched,
            missing: step.missing,
        })
        .to_raw()
    }
}

/// When [`run`] stops by itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunLimits {
    /// Stop after this many detector frames.
    pub max_steps: Option<u64>,
    /// Stop when no frame arrived for this long (after at least one did).
    pub idle_exit: Option<Duration>,
}

/// Runs the loop until `stop` is set, a limit is reached, or the bus closes.
pub fn run(
    fw: &mut Firmware<'_>,
    bus: &mut dyn Bus,
    stop: &AtomicBool,
    limits: RunLimits,
) -> Result<(), BusError> {
    let mut last_frame: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        let received: Option<Received> = bus.recv(Duration::from_millis(5))?;
        let now = Instant::now();
        let mut outgoing = [None, None, None];
        if let Some(r) = received {
            last_frame = Some(now);
            outgoing[0] = fw.on_frame(&r.frame, now);
        }
        let [timed_out, status] = fw.on_tick(now);
        outgoing[1] = timed_out;
        outgoing[2] = status;
        for frame in outgoing.iter().flatten() {
            let is_detector = frame_is_detector(frame);
            match bus.send(frame) {
                Ok(()) if is_detector => fw.counters.detector_frames_sent += 1,
                Ok(()) => fw.counters.status_frames_sent += 1,
                Err(BusError::Closed) => return Err(BusError::Closed),
                Err(_) => fw.counters.send_errors += 1,
            }
        }
        fw.counters.rx_overflow = bus.rx_overflow();
        if limits
            .max_steps
            .is_some_and(|m| fw.counters.detector_frames_sent >= m)
        {
            break;
        }
        if let (Some(idle), Some(t)) = (limits.idle_exit, last_frame) {
            if now.duration_since(t) >= idle && !fw.assembler.has_open_step() {
                break;
            }
        }
    }
    Ok(())
}

fn frame_is_detector(frame: &RawFrame) -> bool {
    frame.standard_id() == Some(detector_core::can::ids::DETECTOR_OUTPUT)
}
