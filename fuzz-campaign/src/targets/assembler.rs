//! `assembler`: the `StepAssembler` fed arbitrary frame sequences, each step it hands out run
//! through two `Detector`s (the shipped Door int8 blob, and an f32 motion-state model), as the
//! firmware loop does (a step marker flagged `episode_start` resets the detector).
//!
//! Input: a sequence of operations ([`Op`], encoded as tagged records): raw standard,
//! extended and remote frames, `push_parts` with any id and up to 64 data bytes, parsed
//! messages pushed directly (their floats may be NaN or infinite), and step-timer flushes.
//!
//! Seeds: real steps from `step_messages` over a smooth episode, with the monitor's own
//! frames in between. Mutations: frames reordered, duplicated, dropped; step markers late or
//! missing; counters rewritten (random, ±1, ±128, wrap-around); whole steps dropped or
//! repeated; unknown ids, short, extended, remote and over-long frames; data bytes flipped;
//! the target lost; non-finite floats in pushed messages.
//!
//! Oracle: no panic; every frame pushed is accounted exactly once (`LinkCounters::accounted`);
//! steps handed out = complete + degraded; a step's observation is present iff no frame is
//! missing (and none on a degraded one); step counters handed out strictly increase (mod 256);
//! an observation assembled from bus frames is finite (a frame carries scaled integers); and
//! every `StepReport` passes [`super::check_report`]: a non-finite observation (pushed as a
//! message) must come out `Degraded`, never `Normal`.

use detector_core::blob::{Activation, InputKind, OutputHead};
use detector_core::can::assembler::slot;
use detector_core::can::assembler::AssemblerConfig;
use detector_core::can::{
    AssembledStep, ImuRepr, Message, RawFrame, StepAssembler, StepMarkerRepr, TargetRepr,
};
use detector_core::owned::{FloatMlp, OwnedModel};
use detector_core::{Detector, RewardEncoder, OBS_DIM};
use embedded_can::{ExtendedId, Frame, StandardId};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{check_report, Reader, StepInput, Target};
use crate::corpus::{episode, monitor_frame, SHIPPED_BLOBS};
use crate::mutate::special_f32;

/// Most operations per case.
pub const MAX_OPS: usize = 400;

/// One thing done to the assembler.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// `push` of a frame (standard, extended or remote).
    Frame(RawFrame),
    /// `push_parts(id, data)`: any u16 id, up to 64 bytes.
    Parts(u16, Vec<u8>),
    /// `push_message` of a sensor message (floats as given, NaN included).
    Msg(Message),
    /// `flush()`: the step timer ran out.
    Flush,
}

const TAG_STD: u8 = 0;
const TAG_EXT: u8 = 1;
const TAG_REMOTE: u8 = 2;
const TAG_PARTS: u8 = 3;
const TAG_MARKER: u8 = 4;
const TAG_IMU: u8 = 5;
const TAG_TARGET: u8 = 6;
const TAG_FLUSH: u8 = 7;

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

impl Op {
    /// Appends the op's record.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Op::Frame(f) => {
                let mut data = [0u8; 8];
                data[..f.data().len()].copy_from_slice(f.data());
                match (f.id(), f.is_remote_frame()) {
                    (embedded_can::Id::Standard(id), true) => {
                        out.push(TAG_REMOTE);
                        out.extend_from_slice(&id.as_raw().to_le_bytes());
                        out.push(f.dlc() as u8);
                    }
                    (embedded_can::Id::Standard(id), false) => {
                        out.push(TAG_STD);
                        out.extend_from_slice(&id.as_raw().to_le_bytes());
                        out.push(f.dlc() as u8);
                        out.extend_from_slice(&data);
                    }
                    (embedded_can::Id::Extended(id), _) => {
                        out.push(TAG_EXT);
                        out.extend_from_slice(&id.as_raw().to_le_bytes());
                        out.push(f.dlc() as u8);
                        out.extend_from_slice(&data);
                    }
                }
            }
            Op::Parts(id, data) => {
                out.push(TAG_PARTS);
                out.extend_from_slice(&id.to_le_bytes());
                out.push(data.len() as u8);
                out.extend_from_slice(data);
            }
            Op::Msg(Message::StepMarker(m)) => {
                out.extend_from_slice(&[TAG_MARKER, m.counter, u8::from(m.episode_start)]);
            }
            Op::Msg(Message::Imu { node, repr }) => {
                out.extend_from_slice(&[TAG_IMU, *node, repr.counter]);
                put_f32s(out, &repr.position);
                put_f32s(out, &[repr.angular_velocity]);
            }
            Op::Msg(Message::Target(t)) => {
                out.extend_from_slice(&[TAG_TARGET, t.counter]);
                put_f32s(out, &t.relative_position);
                out.push(u8::from(t.tracked));
            }
            // Monitor messages are only ever pushed as raw frames.
            Op::Msg(m) => Op::Frame(m.to_raw()).encode(out),
            Op::Flush => out.push(TAG_FLUSH),
        }
    }

    /// Reads one record; `None` at the end (a truncated record ends the input).
    pub fn decode(r: &mut Reader<'_>) -> Option<Op> {
        let tag = r.u8()?;
        Some(match tag % 8 {
            TAG_STD => {
                let id = r.u16()? & 0x7FF;
                let len = usize::from(r.u8()? % 9);
                let data = r.take(8)?;
                Op::Frame(RawFrame::standard(id, &data[..len])?)
            }
            TAG_EXT => {
                let id = r.u32()? & 0x1FFF_FFFF;
                let len = usize::from(r.u8()? % 9);
                let data = r.take(8)?;
                Op::Frame(RawFrame::new(ExtendedId::new(id)?, &data[..len])?)
            }
            TAG_REMOTE => {
                let id = r.u16()? & 0x7FF;
                let dlc = usize::from(r.u8()? % 9);
                Op::Frame(RawFrame::new_remote(StandardId::new(id)?, dlc)?)
            }
            TAG_PARTS => {
                let id = r.u16()?;
                let len = usize::from(r.u8()? % 65);
                Op::Parts(id, r.take(len)?.to_vec())
            }
            TAG_MARKER => Op::Msg(Message::StepMarker(StepMarkerRepr {
                counter: r.u8()?,
                episode_start: r.u8()? & 1 == 1,
            })),
            TAG_IMU => {
                let node = r.u8()?;
                let counter = r.u8()?;
                let position = [r.f32()?, r.f32()?, r.f32()?];
                let angular_velocity = r.f32()?;
                Op::Msg(Message::Imu {
                    node,
                    repr: ImuRepr {
                        counter,
                        position,
                        angular_velocity,
                    },
                })
            }
            TAG_TARGET => {
                let counter = r.u8()?;
                let relative_position = [r.f32()?, r.f32()?, r.f32()?];
                Op::Msg(Message::Target(TargetRepr {
                    counter,
                    relative_position,
                    tracked: r.u8()? & 1 == 1,
                }))
            }
            _ => Op::Flush,
        })
    }

    /// The message this op carries, parsed from its frame if need be.
    fn message(&self) -> Option<Message> {
        match self {
            Op::Msg(m) => Some(*m),
            Op::Frame(f) => Message::parse_frame(f).ok(),
            _ => None,
        }
    }

    /// Whether the op pushes a frame (is counted by the assembler).
    fn is_frame(&self) -> bool {
        !matches!(self, Op::Flush)
    }

    /// Whether the op pushes a message with a non-finite float.
    fn non_finite(&self) -> bool {
        match self {
            Op::Msg(Message::Imu { repr, .. }) => repr
                .position
                .iter()
                .chain([&repr.angular_velocity])
                .any(|v| !v.is_finite()),
            Op::Msg(Message::Target(t)) => t.relative_position.iter().any(|v| !v.is_finite()),
            _ => false,
        }
    }
}

/// A sensor message with its counter replaced.
fn with_counter(m: Message, counter: u8) -> Message {
    match m {
        Message::StepMarker(mut s) => {
            s.counter = counter;
            Message::StepMarker(s)
        }
        Message::Imu { node, mut repr } => {
            repr.counter = counter;
            Message::Imu { node, repr }
        }
        Message::Target(mut t) => {
            t.counter = counter;
            Message::Target(t)
        }
        other => other,
    }
}

fn counter_of(m: &Message) -> Option<u8> {
    match m {
        Message::StepMarker(s) => Some(s.counter),
        Message::Imu { repr, .. } => Some(repr.counter),
        Message::Target(t) => Some(t.counter),
        _ => None,
    }
}

/// The same kind of op (frame or message) for an edited message.
fn rebuild(like: &Op, m: Message) -> Op {
    match like {
        Op::Msg(_) => Op::Msg(m),
        _ => Op::Frame(m.to_raw()),
    }
}

/// The assembler target.
pub struct AssemblerTarget {
    int8: RewardEncoder<'static>,
    delta: RewardEncoder<'static>,
}

impl AssemblerTarget {
    /// Loads the Door int8 blob and builds the motion-state model.
    pub fn new() -> Self {
        let door = SHIPPED_BLOBS
            .iter()
            .find(|(n, _)| *n == "door_int8")
            .map(|(_, b)| *b)
            .unwrap_or(&[]);
        let kind = InputKind::ObservationDelta;
        let mlp = FloatMlp::random(kind.state_len(), &[32], Activation::Elu, 5);
        let delta_bytes = OwnedModel::from_f32(&mlp, 5, OutputHead::Beta)
            .with_input_kind(kind)
            .with_alarm(3, 0.5)
            .to_bytes()
            .expect("a valid synthetic model");
        let delta_bytes: &'static [u8] = Box::leak(delta_bytes.into_boxed_slice());
        let int8 = RewardEncoder::from_bytes(door)
            .or_else(|_| RewardEncoder::from_bytes(delta_bytes))
            .expect("a loadable model");
        let delta = RewardEncoder::from_bytes(delta_bytes).expect("a loadable model");
        Self { int8, delta }
    }
}

impl Default for AssemblerTarget {
    fn default() -> Self {
        Self::new()
    }
}

const OUTCOMES: [&str; 3] = [
    "no step handed out",
    "only degraded steps",
    "complete steps scored",
];

/// A junk frame: unknown id, short, extended, remote, over-long `push_parts`, random data.
fn junk(rng: &mut ChaCha8Rng, like: Option<&Op>) -> Op {
    let data: Vec<u8> = (0..8).map(|_| rng.random()).collect();
    let len = rng.random_range(0..=8);
    let std = |id: u16, d: &[u8]| RawFrame::standard(id & 0x7FF, d).map_or(Op::Flush, Op::Frame);
    match rng.random_range(0..7) {
        0 => std(rng.random(), &data[..len]),
        1 => {
            // A sensor id with too few bytes.
            let id =
                [0x080u16, 0x181, 0x182, 0x183, 0x184, 0x185, 0x090, 0x7A0][rng.random_range(0..8)];
            std(id, &data[..len.min(rng.random_range(0..=2))])
        }
        2 => ExtendedId::new(rng.random_range(0..0x2000_0000))
            .and_then(|id| RawFrame::new(id, &data[..len]))
            .map_or(Op::Flush, Op::Frame),
        3 => StandardId::new(rng.random_range(0x080..0x186))
            .and_then(|id| RawFrame::new_remote(id, len))
            .map_or(Op::Flush, Op::Frame),
        4 => {
            let n = rng.random_range(0..=64);
            let id = if rng.random_bool(0.5) {
                rng.random()
            } else {
                0x181
            };
            Op::Parts(id, (0..n).map(|_| rng.random()).collect())
        }
        5 => match like.and_then(|o| o.message()) {
            // A sensor frame with a random data byte.
            Some(m) => {
                let mut f = m.to_raw();
                let mut d = [0u8; 8];
                let n = f.data().len();
                d[..n].copy_from_slice(f.data());
                if n > 0 {
                    d[rng.random_range(0..n)] = rng.random();
                }
                f = RawFrame::new(f.id(), &d[..n]).unwrap_or(f);
                Op::Frame(f)
            }
            None => Op::Flush,
        },
        _ => {
            let c: u8 = rng.random();
            Op::Frame(monitor_frame(rng, c))
        }
    }
}

impl AssemblerTarget {
    fn base(rng: &mut ChaCha8Rng) -> Vec<Op> {
        let steps = rng.random_range(1..=24);
        let start: u8 = if rng.random_bool(0.2) {
            // Near the wrap-around.
            rng.random_range(240..=255)
        } else {
            rng.random()
        };
        let as_messages = rng.random_bool(0.15);
        let mut ops = Vec::new();
        for (t, mut o) in episode(rng, steps).into_iter().enumerate() {
            if rng.random_bool(0.05) {
                // Beyond what a frame's scaled integer holds: saturation.
                o[rng.random_range(0..OBS_DIM)] = [5.0f32, -40.0, 1e9][rng.random_range(0..3)];
            }
            let counter = start.wrapping_add(t as u8);
            for m in detector_core::can::step_messages(counter, t == 0, &o) {
                ops.push(if as_messages || rng.random_bool(0.03) {
                    Op::Msg(m)
                } else {
                    Op::Frame(m.to_raw())
                });
            }
            if rng.random_bool(0.3) {
                ops.push(Op::Frame(monitor_frame(rng, counter)));
            }
            if rng.random_bool(0.1) {
                ops.push(Op::Flush);
            }
        }
        ops
    }

    fn mutate(rng: &mut ChaCha8Rng, ops: &mut Vec<Op>) {
        if ops.is_empty() {
            ops.push(Op::Flush);
        }
        let n = ops.len();
        let i = rng.random_range(0..n);
        match rng.random_range(0..13) {
            // Reorder a window.
            0 => {
                let w = rng.random_range(2..=8).min(n - i);
                for k in (1..w).rev() {
                    let j = rng.random_range(0..=k);
                    ops.swap(i + k, i + j);
                }
            }
            // Duplicate a frame, now or later.
            1 => {
                let op = ops[i].clone();
                let at = rng.random_range(i..=n);
                ops.insert(at, op);
            }
            // Drop a frame.
            2 => {
                ops.remove(i);
            }
            // Drop or repeat a whole step (six frames).
            3 => {
                let end = (i + 6).min(n);
                if rng.random_bool(0.5) {
                    ops.drain(i..end);
                } else {
                    let copy: Vec<Op> = ops[i..end].to_vec();
                    let at = rng.random_range(end..=n);
                    ops.splice(at..at, copy);
                }
            }
            // Move a frame (a step marker, often) later: late or out of order.
            4 => {
                let from = (i..n)
                    .find(|&k| matches!(ops[k].message(), Some(Message::StepMarker(_))))
                    .unwrap_or(i);
                let op = ops.remove(from);
                let to = rng.random_range(from..=ops.len().min(from + 14));
                ops.insert(to, op);
            }
            // Rewrite a counter.
            5 => {
                if let Some(m) = ops[i].message() {
                    if let Some(c) = counter_of(&m) {
                        let nc = match rng.random_range(0..5) {
                            0 => rng.random(),
                            1 => c.wrapping_add(1),
                            2 => c.wrapping_sub(1),
                            3 => c.wrapping_add(128),
                            _ => c.wrapping_add(127),
                        };
                        ops[i] = rebuild(&ops[i], with_counter(m, nc));
                    }
                }
            }
            // Shift every counter from here on (a jump: lost steps, or a wrap-around).
            6 => {
                let d: u8 = rng.random();
                for op in ops[i..].iter_mut() {
                    if let Some(m) = op.message() {
                        if let Some(c) = counter_of(&m) {
                            *op = rebuild(op, with_counter(m, c.wrapping_add(d)));
                        }
                    }
                }
            }
            // Junk frames.
            7 | 8 => {
                let j = junk(rng, ops.get(i));
                ops.insert(i, j);
            }
            // The target lost.
            9 => {
                if let Some(Message::Target(mut t)) = ops[i].message() {
                    t.tracked = false;
                    ops[i] = rebuild(&ops[i], Message::Target(t));
                }
            }
            // A flush.
            10 => ops.insert(i, Op::Flush),
            // Non-finite or huge floats in a pushed message.
            11 => {
                if let Some(m) = ops[i].message() {
                    let v = special_f32(rng);
                    let m = match m {
                        Message::Imu { node, mut repr } => {
                            match rng.random_range(0..4) {
                                3 => repr.angular_velocity = v,
                                a => repr.position[a] = v,
                            }
                            Message::Imu { node, repr }
                        }
                        Message::Target(mut t) => {
                            t.relative_position[rng.random_range(0..3)] = v;
                            Message::Target(t)
                        }
                        other => other,
                    };
                    ops[i] = Op::Msg(m);
                }
            }
            // An IMU message for a node beyond 3 (the parsed form allows any u8).
            _ => {
                if let Some(Message::Imu { repr, .. }) = ops[i].message() {
                    ops[i] = Op::Msg(Message::Imu {
                        node: rng.random_range(4..=255),
                        repr,
                    });
                }
            }
        }
        ops.truncate(MAX_OPS);
    }
}

/// What one step did to the detectors: checks every report.
fn score(
    detector: &mut Detector<'_>,
    latched: &mut bool,
    step: &AssembledStep,
) -> Result<(), String> {
    if step.episode_start {
        detector.reset();
        *latched = false;
    }
    let obs = step.observation.as_ref().map(|o| &o[..]);
    let report = detector.step(obs);
    check_report(&report, StepInput::of(obs), detector.threshold(), *latched)
        .map_err(|e| format!("step {}: {e}", step.counter))?;
    *latched = report.alarm_latched;
    Ok(())
}

impl Target for AssemblerTarget {
    fn name(&self) -> &'static str {
        "assembler"
    }

    fn describe(&self) -> &'static str {
        "StepAssembler on reordered/duplicated/missing/late frames and random counters, into two Detectors"
    }

    fn outcomes(&self) -> &'static [&'static str] {
        &OUTCOMES
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        // The assembler's configuration: the default mostly, any resync threshold else.
        out.push(if rng.random_bool(0.7) {
            AssemblerConfig::DEFAULT.resync_after_late
        } else {
            rng.random()
        });
        let mut ops = if rng.random_bool(0.03) {
            // No seed at all: random ops.
            (0..rng.random_range(1..64))
                .map(|_| junk(rng, None))
                .collect()
        } else {
            Self::base(rng)
        };
        let edits = rng.random_range(0..=8);
        for _ in 0..edits {
            Self::mutate(rng, &mut ops);
        }
        for op in &ops {
            op.encode(out);
        }
        if rng.random_bool(0.02) {
            // Random bytes decoded as records.
            for _ in 0..rng.random_range(1..64) {
                out.push(rng.random());
            }
        }
    }

    fn check(&self, input: &[u8]) -> Result<usize, String> {
        let mut r = Reader::new(input);
        let resync_after_late = r.u8().unwrap_or(AssemblerConfig::DEFAULT.resync_after_late);
        let mut asm = StepAssembler::with_config(AssemblerConfig { resync_after_late });
        let mut detectors = [
            (Detector::new(self.int8.clone()), false),
            (Detector::new(self.delta.clone()), false),
        ];
        let mut pushed = 0u64;
        let mut handed_out = 0u64;
        let mut complete = 0u64;
        let mut non_finite_pushed = false;
        let mut last_counter: Option<u8> = None;
        let mut last_resyncs = 0u32;
        let mut ops = 0usize;
        let mut handle = |step: AssembledStep,
                          non_finite_pushed: bool,
                          resyncs: (u32, u32),
                          detectors: &mut [(Detector<'_>, bool); 2]|
         -> Result<(), String> {
            handed_out += 1;
            if step.missing & !slot::ALL != 0 {
                return Err(format!(
                    "missing mask {:#x} beyond the six slots",
                    step.missing
                ));
            }
            match (&step.observation, step.missing) {
                (Some(_), m) if m != 0 => {
                    return Err(format!("an observation with frames missing ({m:#x})"))
                }
                (Some(o), _) => {
                    complete += 1;
                    if !non_finite_pushed && o.iter().any(|v| !v.is_finite()) {
                        return Err(format!(
                            "a non-finite observation assembled from bus frames: {o:?}"
                        ));
                    }
                }
                (None, _) => {}
            }
            // Counters advance, unless the assembler re-anchored to a restarted stream since
            // the previous step was handed out (a resync hands out the step it closes, so
            // the count before the op that handed that one out is the reference).
            let (resyncs_before, resyncs_after) = resyncs;
            if let Some(prev) = last_counter {
                if (step.counter.wrapping_sub(prev) as i8) <= 0 && resyncs_after == last_resyncs {
                    return Err(format!(
                        "step {} handed out after step {prev}, no resync between",
                        step.counter
                    ));
                }
            }
            last_counter = Some(step.counter);
            last_resyncs = resyncs_before;
            for (d, latched) in detectors.iter_mut() {
                score(d, latched, &step)?;
            }
            Ok(())
        };
        while let Some(op) = Op::decode(&mut r) {
            ops += 1;
            if ops > MAX_OPS * 2 {
                break;
            }
            non_finite_pushed |= op.non_finite();
            if op.is_frame() {
                pushed += 1;
            }
            let resyncs_before = asm.counters().resyncs;
            let step = match &op {
                Op::Frame(f) => asm.push(f),
                Op::Parts(id, data) => asm.push_parts(*id, data),
                Op::Msg(m) => asm.push_message(*m),
                Op::Flush => asm.flush(),
            };
            if let Some(step) = step {
                let resyncs = (resyncs_before, asm.counters().resyncs);
                handle(step, non_finite_pushed, resyncs, &mut detectors)?;
            }
            let accounted = asm.counters().accounted();
            if accounted != pushed {
                return Err(format!(
                    "{pushed} frames pushed, {accounted} accounted for: {:?}",
                    asm.counters()
                ));
            }
        }
        if let Some(step) = asm.flush() {
            let resyncs = (asm.counters().resyncs, asm.counters().resyncs);
            handle(step, non_finite_pushed, resyncs, &mut detectors)?;
        }
        if asm.flush().is_some() || asm.has_open_step() {
            return Err("a second flush handed out a step".into());
        }
        let c = asm.counters();
        let counted = u64::from(c.steps_complete) + u64::from(c.steps_degraded);
        if counted != handed_out {
            return Err(format!(
                "{handed_out} steps handed out, counters say {counted}: {c:?}"
            ));
        }
        if u64::from(c.steps_complete) != complete {
            return Err(format!(
                "{complete} complete steps handed out, counters say {}",
                c.steps_complete
            ));
        }
        Ok(match (handed_out, complete) {
            (0, _) => 0,
            (_, 0) => 1,
            _ => 2,
        })
    }
}
