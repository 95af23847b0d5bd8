//! The assembler target's seeds (real steps from `step_messages` over a smooth episode, with
//! the monitor's own frames between them) and the edits made to them: frames reordered,
//! duplicated, dropped, late; counters rewritten; junk frames; non-finite pushed messages.

use detector_core::can::{Message, RawFrame};
use detector_core::OBS_DIM;
use embedded_can::{ExtendedId, Frame, StandardId};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{AssemblerTarget, Op, MAX_OPS};
use crate::corpus::{episode, monitor_frame};
use crate::mutate::special_f32;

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

/// A junk frame: unknown id, short, extended, remote, over-long `push_parts`, random data.
pub(super) fn junk(rng: &mut ChaCha8Rng, like: Option<&Op>) -> Op {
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
    pub(super) fn base(rng: &mut ChaCha8Rng) -> Vec<Op> {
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

    pub(super) fn mutate(rng: &mut ChaCha8Rng, ops: &mut Vec<Op>) {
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
