//! The firmware main loop, as it would run on the microcontroller:
//!
//! ```text
//! receive path (interrupt):  frame → bounded RxQueue            (never blocks, counts overflow)
//! main loop:                 RxQueue → Monitor (StepAssembler → Detector) → detector frame
//!                            Monitor::tick: a stale step closed degraded; silence reported
//!                            status timer → status frame (model id, bad / missing / late)
//! ```
//! [`Firmware`] is the state and the per-event logic (no I/O, unit-testable) over
//! detector-core's [`Monitor`], which holds the assembler, the detector, the step and silence
//! timers and the alarm-reset policy (see its module docs); [`Firmware`] adds the wall clock
//! (an [`Instant`] turned into the monitor's millisecond tick), the status timer and the
//! firmware's own counters. [`run`] is the loop over a [`Bus`].
//!
//! **Never quiet, never a lost alarm.** Every step, including a silent one (no frame for
//! `silence_timeout`), gives a detector frame. Each output is sent before the next frame is
//! pushed, so an alarm's frame is on the bus before any later episode start can reset
//! anything; a detector frame raising an alarm (state Alarm) that the bus refuses is kept and
//! sent again at the next loop turn, until it goes out (`alarm_resends`), ahead of any newer
//! frame.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use detector_core::can::{
    ids, AssemblerConfig, LinkCounters, Message, Monitor, MonitorConfig, MonitorCounters,
    MonitorOutput, RawFrame, StepSource,
};
use detector_core::{AlarmReset, Detector, DetectorState, RewardEncoder};
use serde::Serialize;

use can_link::bus::{Bus, BusError};
use can_link::rx_queue::Received;

/// Timing and policies of the firmware.
#[derive(Debug, Clone, Copy)]
pub struct FirmwareConfig {
    /// How often the status frame is sent.
    pub status_period: Duration,
    /// How long a step may stay open before it is closed as degraded (1.5 control periods).
    pub step_timeout: Duration,
    /// With an episode open, how long without any step before a degraded frame is sent (and
    /// again every this long): five control periods.
    pub silence_timeout: Duration,
    /// What an episode start does to a latched alarm (default: latched until restart).
    pub alarm_reset: AlarmReset,
    /// At most one episode reset per this many steps (more are refused and counted).
    pub min_steps_between_resets: u16,
    /// Consecutive late frames after which the assembler follows their stream (0: never).
    pub resync_after_late: u8,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        let m = MonitorConfig::DEFAULT;
        Self {
            status_period: Duration::from_secs(1),
            step_timeout: Duration::from_millis(u64::from(m.step_timeout_ms)),
            silence_timeout: Duration::from_millis(u64::from(m.silence_timeout_ms)),
            alarm_reset: m.alarm_reset,
            min_steps_between_resets: m.min_steps_between_resets,
            resync_after_late: m.assembler.resync_after_late,
        }
    }
}

impl FirmwareConfig {
    /// The detector-core monitor's configuration (durations in whole ms, at most 2³¹ − 1).
    pub fn monitor_config(&self) -> MonitorConfig {
        let ms = |d: Duration| d.as_millis().min(i32::MAX as u128) as u32;
        MonitorConfig {
            alarm_reset: self.alarm_reset,
            step_timeout_ms: ms(self.step_timeout),
            silence_timeout_ms: ms(self.silence_timeout),
            min_steps_between_resets: self.min_steps_between_resets,
            assembler: AssemblerConfig {
                resync_after_late: self.resync_after_late,
            },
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
    /// Frames the kernel dropped on the receive socket before the firmware read them (its
    /// receive buffer was full; SocketCAN only, [`Bus::kernel_dropped`]). Refreshed with each
    /// status frame and by [`settle`].
    pub kernel_dropped: u64,
    /// Frames that had reached the receive path when the loop stopped (still queued or in the
    /// socket), read off and counted by [`settle`], not processed.
    pub rx_unread_at_stop: u64,
    /// Detector frames sent (one per closed step, and one per silent period).
    pub detector_frames_sent: u64,
    /// Of those, frames in state Alarm.
    pub alarm_frames_sent: u64,
    /// Alarm frames the bus refused and that were sent again later.
    pub alarm_resends: u64,
    /// Status frames sent.
    pub status_frames_sent: u64,
    /// Sends the bus refused.
    pub send_errors: u64,
    /// Steps scored with a complete observation.
    pub steps_complete: u64,
    /// Steps reported degraded (frames of theirs arrived; silent periods not included).
    pub steps_degraded: u64,
    /// Steps reported in alarm.
    pub alarm_steps: u64,
    /// Steps closed by the step timer.
    pub steps_timed_out: u64,
    /// Degraded frames sent for silence: an episode open and no step for `silence_timeout`.
    pub steps_silent: u64,
}

/// The firmware's state.
pub struct Firmware<'a> {
    monitor: Monitor<'a>,
    config: FirmwareConfig,
    counters: FirmwareCounters,
    last_status: Option<Instant>,
    /// The instant of the monitor's tick 0 (the first event).
    epoch: Option<Instant>,
}

impl<'a> Firmware<'a> {
    /// Firmware running `encoder` with the blob's window and threshold.
    pub fn new(encoder: RewardEncoder<'a>, config: FirmwareConfig) -> Self {
        Self {
            monitor: Monitor::new(encoder, config.monitor_config()),
            config,
            counters: FirmwareCounters::default(),
            last_status: None,
            epoch: None,
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &FirmwareConfig {
        &self.config
    }

    /// The detector (threshold, counters).
    pub fn detector_mut(&mut self) -> &mut Detector<'a> {
        self.monitor.detector_mut()
    }

    /// The monitor (assembler, detector, policies).
    pub fn monitor(&self) -> &Monitor<'a> {
        &self.monitor
    }

    /// Firmware counters.
    pub fn counters(&self) -> FirmwareCounters {
        self.counters
    }

    /// The link counters of the step assembler.
    pub fn link_counters(&self) -> LinkCounters {
        *self.monitor.link_counters()
    }

    /// The monitor's counters (resets, refused resets, alarms, timeouts, silent steps).
    pub fn monitor_counters(&self) -> MonitorCounters {
        *self.monitor.counters()
    }

    /// `now` on the monitor's millisecond tick (wrapping `u32`, from the first event).
    fn tick_ms(&mut self, now: Instant) -> u32 {
        let epoch = *self.epoch.get_or_insert(now);
        now.saturating_duration_since(epoch).as_millis() as u32
    }

    /// Handles one received frame; returns the detector frame if a step closed.
    pub fn on_frame(&mut self, frame: &RawFrame, now: Instant) -> Option<RawFrame> {
        self.counters.frames_received += 1;
        let ms = self.tick_ms(now);
        let out = self.monitor.push(frame, ms)?;
        Some(self.account(out))
    }

    /// Runs the timers: a stale step is closed as degraded, a silent period is reported
    /// degraded, the status frame falls due.
    pub fn on_tick(&mut self, now: Instant) -> [Option<RawFrame>; 2] {
        let ms = self.tick_ms(now);
        let mut out = [None, None];
        out[0] = self.monitor.tick(ms).map(|o| self.account(o));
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
        let out = self.monitor.flush()?;
        Some(self.account(out))
    }

    /// The status frame for the current counters.
    pub fn status_frame(&self) -> RawFrame {
        Message::Status(self.monitor.status()).to_raw()
    }

    fn account(&mut self, out: MonitorOutput) -> RawFrame {
        let c = &mut self.counters;
        match (out.report.state, out.source) {
            (DetectorState::Degraded, StepSource::Silence) => c.steps_silent += 1,
            (DetectorState::Degraded, _) => c.steps_degraded += 1,
            (DetectorState::Alarm, _) => {
                c.alarm_steps += 1;
                c.steps_complete += 1;
            }
            _ => c.steps_complete += 1,
        }
        if out.source == StepSource::TimedOut {
            c.steps_timed_out += 1;
        }
        out.message().to_raw()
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
    // An alarm frame the bus refused: sent again before anything newer.
    let mut unsent_alarm: Option<RawFrame> = None;
    while !stop.load(Ordering::Relaxed) {
        let received: Option<Received> = bus.recv(Duration::from_millis(5))?;
        let now = Instant::now();
        let mut outgoing = [unsent_alarm.take(), None, None, None];
        let resending = outgoing[0].is_some();
        if let Some(r) = received {
            last_frame = Some(now);
            outgoing[1] = fw.on_frame(&r.frame, now);
        }
        let [timed_out, status] = fw.on_tick(now);
        outgoing[2] = timed_out;
        outgoing[3] = status;
        for (k, frame) in outgoing.iter().enumerate() {
            let Some(frame) = frame else { continue };
            let is_detector = frame_is_detector(frame);
            let is_alarm = is_detector && frame_is_alarm(frame);
            match bus.send(frame) {
                Ok(()) if is_detector => {
                    fw.counters.detector_frames_sent += 1;
                    if is_alarm {
                        fw.counters.alarm_frames_sent += 1;
                    }
                    if k == 0 && resending {
                        fw.counters.alarm_resends += 1;
                    }
                }
                Ok(()) => {
                    fw.counters.status_frames_sent += 1;
                    // Once per status period: on SocketCAN a system call.
                    fw.counters.kernel_dropped = bus.kernel_dropped();
                }
                Err(BusError::Closed) => return Err(BusError::Closed),
                Err(_) => {
                    fw.counters.send_errors += 1;
                    if is_alarm && unsent_alarm.is_none() {
                        unsent_alarm = Some(*frame);
                    }
                }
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
            if now.duration_since(t) >= idle && !fw.monitor.assembler().has_open_step() {
                break;
            }
        }
    }
    Ok(())
}

/// After [`run`] returned: the frames that had reached the receive path but were not
/// processed (still in the receive queue or the socket) are read off and counted in
/// `rx_unread_at_stop`, until no frame has come for `quiet` (or `budget` has passed, on a bus
/// that never goes quiet; or the bus reports an error); then the receive-side drop counters are
/// read a last time. Once the bus went quiet, every frame that reached this endpoint during the
/// run is in exactly one of the link counters (processed), `rx_overflow`, `kernel_dropped` or
/// `rx_unread_at_stop`. Returns the frames read off.
pub fn settle(fw: &mut Firmware<'_>, bus: &mut dyn Bus, quiet: Duration, budget: Duration) -> u64 {
    let start = Instant::now();
    let mut unread = 0u64;
    while start.elapsed() < budget {
        match bus.recv(quiet) {
            Ok(Some(_)) => unread += 1,
            Ok(None) | Err(_) => break,
        }
    }
    fw.counters.rx_unread_at_stop += unread;
    fw.counters.rx_overflow = bus.rx_overflow();
    fw.counters.kernel_dropped = bus.kernel_dropped();
    unread
}

fn frame_is_detector(frame: &RawFrame) -> bool {
    frame.standard_id() == Some(ids::DETECTOR_OUTPUT)
}

fn frame_is_alarm(frame: &RawFrame) -> bool {
    matches!(
        Message::parse(ids::DETECTOR_OUTPUT, embedded_can::Frame::data(frame)),
        Ok(Message::DetectorOutput(o)) if o.state == DetectorState::Alarm
    )
}
