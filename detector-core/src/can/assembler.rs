//! `StepAssembler`: gathers the six frames of one control step into an observation.
//!
//! A step is the step marker plus the four IMU frames and the target frame carrying its counter.
//! Frames may arrive in any order; the step is **complete** the moment its sixth frame is in,
//! and is then handed out at once (lowest latency). It is closed **degraded** when a frame of a
//! later step arrives first, when the firmware's step timer calls [`StepAssembler::flush`], or
//! when its target frame says the target is lost.
//!
//! Every frame pushed is counted exactly once, in one of `accepted`, `duplicate`, `late`,
//! `unknown_id`, `malformed` or `ignored` (see [`LinkCounters::accounted`]); nothing is lost
//! silently. Counters wrap modulo 256 like the CAN counter itself: a frame whose counter is up
//! to 127 steps ahead opens a new step, one up to 128 behind is late.
//!
//! **Resynchronisation.** A sensor that restarts (a new episode, a reboot) may restart its
//! counter anywhere; its frames would then all be "late" for up to 128 steps (≈ 6 s at 20 Hz)
//! and the monitor would go quiet. The assembler re-anchors to the new stream instead
//! ([`LinkCounters::resyncs`]):
//! - on a step marker flagged `episode_start` whose counter is behind (late), unless it is the
//!   counter of the step that just closed (a duplicated or straggling marker of that step);
//! - on the next frame that would be late after [`AssemblerConfig::resync_after_late`]
//!   consecutive late frames (default 8: more than the 6 frames of one delayed step, so one
//!   straggling step never triggers it; any accepted frame restarts the run).
//!
//! The frame that triggers a resync is accepted: an open step is closed (degraded) and a new
//! step opens at the frame's counter. The late frames before it stay counted as late (a
//! restarted stream without an `episode_start` marker costs its first 8 frames, so its first
//! one or two steps are degraded).
//!
//! ```
//! use detector_core::can::{Message, StepAssembler, StepMarkerRepr, ImuRepr, TargetRepr};
//! let mut asm = StepAssembler::new();
//! let mut out = None;
//! out = out.or(asm.push_message(Message::StepMarker(StepMarkerRepr { counter: 1, episode_start: true })));
//! for node in 0..4 {
//!     let repr = ImuRepr { counter: 1, position: [0.1, 0.2, 0.3], angular_velocity: 0.0 };
//!     out = out.or(asm.push_message(Message::Imu { node, repr }));
//! }
//! let target = TargetRepr { counter: 1, relative_position: [0.0; 3], tracked: true };
//! let step = asm.push_message(Message::Target(target)).unwrap();
//! assert!(out.is_none());
//! assert!(step.observation.is_some() && step.episode_start);
//! ```

use super::{FrameError, Message};
use crate::observation::{position_index, velocity_index, Observation, OBS_DIM, TARGET_START};

/// Bit of each frame in a step's received/missing mask.
pub mod slot {
    /// IMU node `n` (0–3) is bit `n`.
    pub const IMU_MASK: u8 = 0x0F;
    /// The target frame.
    pub const TARGET: u8 = 1 << 4;
    /// The step marker.
    pub const MARKER: u8 = 1 << 5;
    /// All six frames.
    pub const ALL: u8 = 0x3F;
}

/// What the link has delivered since start-up. Each pushed frame lands in exactly one of the
/// first six fields.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames used in a step.
    pub accepted: u32,
    /// Frames for a slot already filled in the open step.
    pub duplicate: u32,
    /// Frames whose step had already closed.
    pub late: u32,
    /// Standard-id frames with an id this link does not define.
    pub unknown_id: u32,
    /// Short, extended-id, remote or invalid frames.
    pub malformed: u32,
    /// Well-formed frames that are not sensor input (other monitors' output and status).
    pub ignored: u32,
    /// Accepted frames that arrived before their step marker (out of order, still used).
    pub early: u32,
    /// Steps handed out complete.
    pub steps_complete: u32,
    /// Steps handed out degraded.
    pub steps_degraded: u32,
    /// Steps skipped entirely (no frame of theirs ever arrived).
    pub steps_lost: u32,
    /// Frames missing from degraded steps.
    pub frames_missing: u32,
    /// Target frames reporting the target lost.
    pub target_lost: u32,
    /// Times the assembler re-anchored its counter to a new stream (an `episode_start` marker
    /// behind the last step, or [`AssemblerConfig::resync_after_late`] late frames in a row).
    pub resyncs: u32,
}

impl LinkCounters {
    /// Every frame pushed, by where it went.
    pub fn accounted(&self) -> u64 {
        [
            self.accepted,
            self.duplicate,
            self.late,
            self.unknown_id,
            self.malformed,
            self.ignored,
        ]
        .iter()
        .map(|v| u64::from(*v))
        .sum()
    }

    /// Frames the status frame reports as bad.
    pub fn bad(&self) -> u32 {
        self.unknown_id.saturating_add(self.malformed)
    }
}

/// One control step, assembled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssembledStep {
    /// The step's counter.
    pub counter: u8,
    /// The step marker flagged the first step of an episode.
    pub episode_start: bool,
    /// The observation, if every frame arrived and the target was tracked.
    pub observation: Option<Observation>,
    /// Frames that did not arrive (see [`slot`]).
    pub missing: u8,
}

impl AssembledStep {
    /// Whether the step must be treated as degraded.
    pub fn is_degraded(&self) -> bool {
        self.observation.is_none()
    }
}

#[derive(Debug, Clone, Copy)]
struct OpenStep {
    counter: u8,
    received: u8,
    early: u8,
    episode_start: bool,
    target_lost: bool,
    observation: Observation,
}

impl OpenStep {
    fn new(counter: u8) -> Self {
        Self {
            counter,
            received: 0,
            early: 0,
            episode_start: false,
            target_lost: false,
            observation: [0.0; OBS_DIM],
        }
    }
}

/// The six frames a sensor side sends for one step, in bus order: the step marker, the IMU
/// nodes on links 4–7, the target tracker. The inverse of [`StepAssembler`] up to the frames'
/// quantization.
pub fn step_messages(counter: u8, episode_start: bool, observation: &Observation) -> [Message; 6] {
    use super::{ImuRepr, StepMarkerRepr, TargetRepr};
    let imu = |n: usize| Message::Imu {
        node: n as u8,
        repr: ImuRepr {
            counter,
            position: [0, 1, 2].map(|a| observation[position_index(n, a)]),
            angular_velocity: observation[velocity_index(n)],
        },
    };
    let mut target = [0.0f32; 3];
    target.copy_from_slice(&observation[TARGET_START..TARGET_START + 3]);
    [
        Message::StepMarker(StepMarkerRepr {
            counter,
            episode_start,
        }),
        imu(0),
        imu(1),
        imu(2),
        imu(3),
        Message::Target(TargetRepr {
            counter,
            relative_position: target,
            tracked: true,
        }),
    ]
}

/// An observation as the monitor receives it: through the frames' quantization.
pub fn quantize_observation(observation: &Observation) -> Observation {
    let mut asm = StepAssembler::new();
    let mut out = *observation;
    for m in step_messages(0, false, observation) {
        // Through the bytes: a parsed `Message` still holds the unquantized values.
        if let Some(step) = asm.push(&m.to_raw()) {
            if let Some(o) = step.observation {
                out = o;
            }
        }
    }
    out
}

/// How the assembler follows the step counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AssemblerConfig {
    /// Consecutive late frames after which the assembler re-anchors to their stream; 0 never
    /// (only an `episode_start` marker resynchronises then). Default 8.
    pub resync_after_late: u8,
}

impl AssemblerConfig {
    /// The default: resynchronise after 8 consecutive late frames.
    pub const DEFAULT: Self = Self {
        resync_after_late: 8,
    };
}

impl Default for AssemblerConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Assembles control steps from a stream of frames; bounded state, never panics.
#[derive(Debug, Clone)]
pub struct StepAssembler {
    open: Option<OpenStep>,
    last_closed: Option<u8>,
    counters: LinkCounters,
    config: AssemblerConfig,
    /// Late frames since the last accepted one.
    late_run: u8,
}

impl Default for StepAssembler {
    fn default() -> Self {
        Self::new()
    }
}

/// The signed distance from `from` to `to` on the wrapping 8-bit counter.
fn counter_delta(from: u8, to: u8) -> i8 {
    to.wrapping_sub(from) as i8
}

impl StepAssembler {
    /// An assembler with no step open and the default [`AssemblerConfig`].
    pub const fn new() -> Self {
        Self::with_config(AssemblerConfig::DEFAULT)
    }

    /// An assembler with no step open.
    pub const fn with_config(config: AssemblerConfig) -> Self {
        Self {
            config,
            late_run: 0,
            open: None,
            last_closed: None,
            counters: LinkCounters {
                accepted: 0,
                duplicate: 0,
                late: 0,
                unknown_id: 0,
                malformed: 0,
                ignored: 0,
                early: 0,
                steps_complete: 0,
                steps_degraded: 0,
                steps_lost: 0,
                frames_missing: 0,
                target_lost: 0,
                resyncs: 0,
            },
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> AssemblerConfig {
        self.config
    }

    /// The counter of the last step handed out (None before the first).
    pub fn last_closed(&self) -> Option<u8> {
        self.last_closed
    }

    /// Counters since creation.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }

    /// Whether a step is open (waiting for frames).
    pub fn has_open_step(&self) -> bool {
        self.open.is_some()
    }

    /// Pushes a raw frame of any `embedded-can` implementation.
    pub fn push<F: embedded_can::Frame>(&mut self, frame: &F) -> Option<AssembledStep> {
        match Message::parse_frame(frame) {
            Ok(m) => self.push_message(m),
            Err(e) => {
                self.count_error(e);
                None
            }
        }
    }

    /// Pushes the id and data of a standard frame (transports that already split them).
    pub fn push_parts(&mut self, id: u16, data: &[u8]) -> Option<AssembledStep> {
        match Message::parse(id, data) {
            Ok(m) => self.push_message(m),
            Err(e) => {
                self.count_error(e);
                None
            }
        }
    }

    fn count_error(&mut self, e: FrameError) {
        let c = match e {
            FrameError::UnknownId(_) => &mut self.counters.unknown_id,
            _ => &mut self.counters.malformed,
        };
        *c = c.saturating_add(1);
    }

    /// Pushes a parsed frame. Returns the step this frame completed or forced closed.
    pub fn push_message(&mut self, message: Message) -> Option<AssembledStep> {
        let (counter, bit, episode_start) = match &message {
            Message::StepMarker(m) => (m.counter, slot::MARKER, m.episode_start),
            Message::Imu { node, repr } => (repr.counter, 1u8 << (*node).min(3), false),
            Message::Target(t) => (t.counter, slot::TARGET, false),
            Message::DetectorOutput(_) | Message::Status(_) => {
                self.counters.ignored = self.counters.ignored.saturating_add(1);
                return None;
            }
        };
        let mut closed = None;
        match self.open {
            Some(open) if open.counter == counter => {}
            Some(open) if counter_delta(open.counter, counter) > 0 => {
                closed = self.close();
                self.count_lost(open.counter, counter);
                self.open = Some(OpenStep::new(counter));
            }
            Some(_) => {
                // Behind the open step: late, unless the stream restarted.
                if !self.resync_due(episode_start, counter) {
                    return self.late();
                }
                closed = self.resync(counter);
            }
            None => match self.last_closed {
                Some(last) if counter_delta(last, counter) <= 0 => {
                    if !self.resync_due(episode_start, counter) {
                        return self.late();
                    }
                    closed = self.resync(counter);
                }
                Some(last) => {
                    self.count_lost(last, counter);
                    self.open = Some(OpenStep::new(counter));
                }
                None => self.open = Some(OpenStep::new(counter)),
            },
        }
        self.late_run = 0;
        let Some(step) = self.open.as_mut() else {
            return closed;
        };
        if step.received & bit != 0 {
            self.counters.duplicate = self.counters.duplicate.saturating_add(1);
            return closed;
        }
        step.received |= bit;
        self.counters.accepted = self.counters.accepted.saturating_add(1);
        match message {
            Message::StepMarker(m) => {
                step.episode_start = m.episode_start;
                self.counters.early = self.counters.early.saturating_add(u32::from(step.early));
            }
            Message::Imu { node, repr } => {
                let n = usize::from(node.min(3));
                for axis in 0..3 {
                    step.observation[position_index(n, axis)] = repr.position[axis];
                }
                step.observation[velocity_index(n)] = repr.angular_velocity;
                if step.received & slot::MARKER == 0 {
                    step.early += 1;
                }
            }
            Message::Target(t) => {
                step.observation[TARGET_START..TARGET_START + 3]
                    .copy_from_slice(&t.relative_position);
                if !t.tracked {
                    step.target_lost = true;
                    self.counters.target_lost = self.counters.target_lost.saturating_add(1);
                }
                if step.received & slot::MARKER == 0 {
                    step.early += 1;
                }
            }
            Message::DetectorOutput(_) | Message::Status(_) => {}
        }
        if step.received == slot::ALL {
            // A later step's frame cannot have forced a close here: a fresh step has one frame.
            return self.close().or(closed);
        }
        closed
    }

    /// Closes the open step now (the firmware's step timer ran out). Degraded unless complete.
    pub fn flush(&mut self) -> Option<AssembledStep> {
        self.close()
    }

    fn late(&mut self) -> Option<AssembledStep> {
        self.counters.late = self.counters.late.saturating_add(1);
        self.late_run = self.late_run.saturating_add(1);
        None
    }

    /// Whether a frame that would be late re-anchors the counter instead: an episode-start
    /// marker (not the one of the step that just closed: a duplicate or a straggler), or any
    /// frame after `resync_after_late` late ones in a row.
    fn resync_due(&self, episode_start_marker: bool, counter: u8) -> bool {
        let k = self.config.resync_after_late;
        (episode_start_marker && self.last_closed != Some(counter)) || (k > 0 && self.late_run >= k)
    }

    /// Re-anchors to `counter`: the open step (if any) closes degraded, a new one opens.
    fn resync(&mut self, counter: u8) -> Option<AssembledStep> {
        self.counters.resyncs = self.counters.resyncs.saturating_add(1);
        let closed = self.close();
        self.open = Some(OpenStep::new(counter));
        closed
    }

    fn count_lost(&mut self, from: u8, to: u8) {
        let skipped = counter_delta(from, to).max(1) as u32 - 1;
        self.counters.steps_lost = self.counters.steps_lost.saturating_add(skipped);
    }

    fn close(&mut self) -> Option<AssembledStep> {
        let step = self.open.take()?;
        self.last_closed = Some(step.counter);
        let missing = slot::ALL & !step.received;
        let complete = missing == 0 && !step.target_lost;
        if complete {
            self.counters.steps_complete = self.counters.steps_complete.saturating_add(1);
        } else {
            self.counters.steps_degraded = self.counters.steps_degraded.saturating_add(1);
            self.counters.frames_missing = self
                .counters
                .frames_missing
                .saturating_add(missing.count_ones());
        }
        Some(AssembledStep {
            counter: step.counter,
            episode_start: step.episode_start,
            observation: complete.then_some(step.observation),
            missing,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{ImuRepr, RawFrame, StepMarkerRepr, TargetRepr};
    use proptest::prelude::*;

    fn step_frames(counter: u8, start: bool) -> Vec<Message> {
        let mut v = vec![Message::StepMarker(StepMarkerRepr {
            counter,
            episode_start: start,
        })];
        for node in 0..4u8 {
            let f = f32::from(node);
            v.push(Message::Imu {
                node,
                repr: ImuRepr {
                    counter,
                    position: [f, f + 0.5, 1.0],
                    angular_velocity: 0.25 * f,
                },
            });
        }
        v.push(Message::Target(TargetRepr {
            counter,
            relative_position: [0.1, -0.1, 0.05],
            tracked: true,
        }));
        v
    }

    fn push_all(asm: &mut StepAssembler, msgs: &[Message]) -> Vec<AssembledStep> {
        msgs.iter().filter_map(|m| asm.push_message(*m)).collect()
    }

    #[test]
    fn step_messages_round_trip_through_the_assembler() {
        let mut obs = [0.0f32; OBS_DIM];
        for (i, v) in obs.iter_mut().enumerate() {
            *v = 0.01 * i as f32 - 0.05;
        }
        let mut asm = StepAssembler::new();
        let out: Vec<_> = step_messages(9, true, &obs)
            .iter()
            .filter_map(|m| asm.push(&m.to_raw()))
            .collect();
        assert_eq!(out.len(), 1);
        let got = out[0].observation.unwrap();
        assert_eq!(got, quantize_observation(&obs));
        for (g, o) in got.iter().zip(&obs) {
            assert!((g - o).abs() <= 0.00025, "{g} vs {o}");
        }
    }

    #[test]
    fn complete_step_fills_observation_in_order() {
        let mut asm = StepAssembler::new();
        let out = push_all(&mut asm, &step_frames(3, true));
        assert_eq!(out.len(), 1);
        let obs = out[0].observation.unwrap();
        assert_eq!(&obs[0..6], &[0.0, 0.5, 1.0, 1.0, 1.5, 1.0]);
        assert_eq!(&obs[12..16], &[0.0, 0.25, 0.5, 0.75]);
        assert_eq!(&obs[16..19], &[0.1, -0.1, 0.05]);
        assert!(out[0].episode_start);
        assert_eq!(asm.counters().steps_complete, 1);
    }

    #[test]
    fn out_of_order_within_a_step_is_fine_and_counted_early() {
        let mut asm = StepAssembler::new();
        let mut frames = step_frames(10, false);
        frames.reverse(); // marker last
        let out = push_all(&mut asm, &frames);
        assert_eq!(out.len(), 1);
        assert!(out[0].observation.is_some());
        assert_eq!(asm.counters().early, 5);
    }

    #[test]
    fn missing_frame_degrades_when_next_step_starts() {
        let mut asm = StepAssembler::new();
        let mut frames = step_frames(1, false);
        frames.remove(2); // IMU node 1
        assert!(push_all(&mut asm, &frames).is_empty());
        let out = push_all(&mut asm, &step_frames(2, false));
        assert_eq!(out.len(), 2);
        assert_eq!(
            (out[0].counter, out[0].missing, out[0].observation),
            (1, 0b10, None)
        );
        assert!(out[1].observation.is_some());
        let c = asm.counters();
        assert_eq!(
            (c.steps_degraded, c.frames_missing, c.steps_complete),
            (1, 1, 1)
        );
    }

    #[test]
    fn duplicates_late_unknown_and_short_are_counted() {
        let mut asm = StepAssembler::new();
        let frames = step_frames(7, false);
        push_all(&mut asm, &frames[..3]);
        push_all(&mut asm, &frames[1..2]); // duplicate
        push_all(&mut asm, &frames[3..]); // completes
        push_all(&mut asm, &frames[4..5]); // late (step closed)
        asm.push_parts(0x321, &[0; 8]); // unknown id
        asm.push_parts(0x182, &[0; 3]); // short
        let c = *asm.counters();
        assert_eq!(
            (c.accepted, c.duplicate, c.late, c.unknown_id, c.malformed),
            (6, 1, 1, 1, 1)
        );
        assert_eq!(c.accounted(), 10);
    }

    #[test]
    fn lost_target_degrades_and_flush_closes() {
        let mut asm = StepAssembler::new();
        let mut frames = step_frames(4, false);
        if let Message::Target(t) = &mut frames[5] {
            t.tracked = false;
        }
        let out = push_all(&mut asm, &frames);
        assert_eq!(out.len(), 1);
        assert!(out[0].is_degraded());
        assert_eq!(out[0].missing, 0);
        push_all(&mut asm, &step_frames(5, false)[..2]);
        let flushed = asm.flush().unwrap();
        assert_eq!((flushed.counter, flushed.missing), (5, 0b1_1110));
        assert_eq!(asm.flush(), None);
    }

    #[test]
    fn counter_wraps_and_skipped_steps_are_lost() {
        let mut asm = StepAssembler::new();
        assert_eq!(push_all(&mut asm, &step_frames(254, false)).len(), 1);
        assert_eq!(push_all(&mut asm, &step_frames(255, false)).len(), 1);
        assert_eq!(push_all(&mut asm, &step_frames(0, false)).len(), 1);
        assert_eq!(push_all(&mut asm, &step_frames(3, false)).len(), 1);
        assert_eq!(asm.counters().steps_lost, 2);
        assert_eq!(asm.counters().steps_complete, 4);
    }

    #[test]
    fn detector_frames_are_ignored() {
        let mut asm = StepAssembler::new();
        asm.push_parts(crate::can::ids::STATUS, &[0; 8]);
        assert_eq!(asm.counters().ignored, 1);
    }

    #[test]
    fn restarted_counter_resyncs_after_eight_late_frames() {
        let mut asm = StepAssembler::new();
        for c in 100..=102 {
            assert_eq!(push_all(&mut asm, &step_frames(c, false)).len(), 1);
        }
        // The sensor restarts at 0 without an episode-start flag: behind 102, so late. Before
        // resynchronisation every frame stayed late for 128 steps.
        let out: Vec<_> = (0..4)
            .flat_map(|c| push_all(&mut asm, &step_frames(c, false)))
            .collect();
        let got: Vec<_> = out.iter().map(|s| (s.counter, s.missing)).collect();
        // Step 0 and step 1's marker and node 0 late (8 frames); node 1 re-anchors.
        assert_eq!(got, vec![(1, slot::MARKER | 0b1), (2, 0), (3, 0)]);
        let c = asm.counters();
        assert_eq!((c.late, c.resyncs, c.accepted), (8, 1, 18 + 16));
        assert_eq!(c.accounted(), 18 + 24);
    }

    #[test]
    fn episode_start_marker_behind_resyncs_at_once() {
        let mut asm = StepAssembler::new();
        push_all(&mut asm, &step_frames(200, false));
        // A partly received step 201 is open when the sensor restarts an episode at 150.
        push_all(&mut asm, &step_frames(201, false)[..3]);
        let out = push_all(&mut asm, &step_frames(150, true));
        assert_eq!(out.len(), 2);
        assert_eq!((out[0].counter, out[0].missing), (201, 0b1_1100));
        assert!(out[1].observation.is_some() && out[1].episode_start);
        assert_eq!((asm.counters().late, asm.counters().resyncs), (0, 1));
        // The same with no step open.
        let out = push_all(&mut asm, &step_frames(120, true));
        assert_eq!(out.len(), 1);
        assert_eq!(asm.counters().resyncs, 2);
    }

    #[test]
    fn straggling_step_or_duplicate_marker_does_not_resync() {
        let mut asm = StepAssembler::new();
        push_all(&mut asm, &step_frames(9, true));
        // The episode-start marker of the step just closed, duplicated: late, not a restart.
        push_all(&mut asm, &step_frames(9, true)[..1]);
        assert!(!asm.has_open_step());
        push_all(&mut asm, &step_frames(10, false));
        // All six frames of step 8 after step 10 closed: late, no resync (6 < 8).
        assert!(push_all(&mut asm, &step_frames(8, false)).is_empty());
        // A run of late frames is broken by any accepted one.
        push_all(&mut asm, &step_frames(11, false)[..1]);
        assert!(push_all(&mut asm, &step_frames(8, false)[..4]).is_empty());
        let c = asm.counters();
        assert_eq!((c.late, c.resyncs), (11, 0));
        assert_eq!(push_all(&mut asm, &step_frames(11, false)[1..]).len(), 1);
    }

    #[test]
    fn resync_can_be_turned_off() {
        let mut asm = StepAssembler::with_config(AssemblerConfig {
            resync_after_late: 0,
        });
        assert_eq!(asm.config().resync_after_late, 0);
        push_all(&mut asm, &step_frames(100, false));
        for c in 0..20 {
            assert!(push_all(&mut asm, &step_frames(c, false)).is_empty());
        }
        assert_eq!(asm.counters().late, 120);
        assert_eq!(asm.last_closed(), Some(100));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(10_000))]

        /// Random ids and bytes never panic and every frame is accounted for.
        #[test]
        fn random_frames_never_panic_and_are_accounted(
            frames in proptest::collection::vec((0u16..0x800, proptest::collection::vec(any::<u8>(), 0..=8)), 1..40),
        ) {
            let mut asm = StepAssembler::new();
            for (id, data) in &frames {
                let id = [0x080, 0x181, 0x182, 0x183, 0x184, 0x185, 0x090, 0x7A0].get(usize::from(*id % 16)).copied().unwrap_or(*id);
                let f = RawFrame::standard(id, data).unwrap();
                let _ = asm.push(&f);
            }
            let _ = asm.flush();
            prop_assert_eq!(asm.counters().accounted(), frames.len() as u64);
        }

        /// Wherever a sensor restarts its counter, with or without an episode-start flag, its
        /// third step is complete at the latest.
        #[test]
        fn a_restarted_stream_is_followed_within_three_steps(
            last in any::<u8>(), restart in any::<u8>(), flagged in any::<bool>(),
        ) {
            let mut asm = StepAssembler::new();
            push_all(&mut asm, &step_frames(last.wrapping_sub(1), false));
            push_all(&mut asm, &step_frames(last, false));
            let complete: Vec<u8> = (0..3u8)
                .flat_map(|k| push_all(&mut asm, &step_frames(restart.wrapping_add(k), flagged && k == 0)))
                .filter(|s| s.observation.is_some())
                .map(|s| s.counter)
                .collect();
            prop_assert!(complete.contains(&restart.wrapping_add(2)), "{:?}", complete);
        }
    }
}
