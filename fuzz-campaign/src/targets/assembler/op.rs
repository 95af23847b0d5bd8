//! The assembler target's input record: one [`Op`] on the `StepAssembler`, tagged, with its
//! frame or message fields; `decode` reads any bytes (a truncated record ends the input).

use detector_core::can::{ImuRepr, Message, RawFrame, StepMarkerRepr, TargetRepr};
use embedded_can::{ExtendedId, Frame, StandardId};

use crate::targets::Reader;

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
    pub(super) fn message(&self) -> Option<Message> {
        match self {
            Op::Msg(m) => Some(*m),
            Op::Frame(f) => Message::parse_frame(f).ok(),
            _ => None,
        }
    }

    /// Whether the op pushes a frame (is counted by the assembler).
    pub(super) fn is_frame(&self) -> bool {
        !matches!(self, Op::Flush)
    }

    /// Whether the op pushes a message with a non-finite float.
    pub(super) fn non_finite(&self) -> bool {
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
