//! The CAN link between the sensor nodes and the monitor, as classic 8-byte frames.
//!
//! One control step on the bus (standard 11-bit ids, all signals little-endian, `can/avril.dbc`
//! is the same layout for cantools and candump users):
//!
//! | id      | frame                  | sender          | module             |
//! |---------|------------------------|-----------------|--------------------|
//! | `0x080` | step marker (SYNC)     | sensor master   | [`step_marker`]    |
//! | `0x181`–`0x184` | IMU node on links 4–7 | IMU nodes | [`imu`]            |
//! | `0x185` | target tracker         | tracker         | [`target`]         |
//! | `0x090` | detector output        | monitor         | [`detector_output`]|
//! | `0x7A0` | detector status        | monitor         | [`status`]         |
//!
//! Each frame module follows smoltcp: a byte view (`…Frame<T: AsRef<[u8]>>`) over a
//! [`field::Payload`] that `new_checked` accepted (its only constructor), with the fields named
//! as constant positions in a `mod field`, so no accessor can read out of range; and a parsed
//! representation (`…Repr`) with `parse`, `emit` and `to_bytes`. [`Message`] dispatches on the id; [`StepAssembler`] gathers the six
//! frames of a step; [`Monitor`] runs the assembler, the detector, the step and silence timers
//! and the alarm-reset policy as one unit (frames in, detector frames out).

pub mod assembler;
pub mod candump;
pub mod detector_output;
pub mod field;
pub mod imu;
pub mod monitor;
pub mod raw;
pub mod status;
pub mod step_marker;
pub mod target;

use core::fmt;

pub use assembler::{
    quantize_observation, step_messages, AssembledStep, AssemblerConfig, LinkCounters,
    StepAssembler,
};
pub use detector_output::DetectorOutputRepr;
pub use imu::ImuRepr;
pub use monitor::{
    AlarmReset, Monitor, MonitorConfig, MonitorCounters, MonitorOutput, ResetOutcome, StepSource,
};
pub use raw::RawFrame;
pub use status::StatusRepr;
pub use step_marker::StepMarkerRepr;
pub use target::TargetRepr;

/// The standard ids of the link.
pub mod ids {
    /// Step marker (a CANopen-style SYNC carrying the step counter).
    pub const STEP_MARKER: u16 = 0x080;
    /// Detector output, one per step (high priority: it carries the alarm).
    pub const DETECTOR_OUTPUT: u16 = 0x090;
    /// IMU node on link 4; nodes on links 5, 6, 7 follow.
    pub const IMU_BASE: u16 = 0x181;
    /// Target tracker.
    pub const TARGET: u16 = 0x185;
    /// Detector status, periodic (low priority).
    pub const STATUS: u16 = 0x7A0;
}

/// Copies a frame's `N` bytes to the front of a classic frame's data; returns `N`.
fn put<const N: usize>(data: &mut [u8; 8], bytes: [u8; N]) -> usize {
    const { assert!(N <= 8, "a classic CAN frame carries at most 8 bytes") };
    for (d, s) in data.iter_mut().zip(bytes) {
        *d = s;
    }
    N
}

/// A buffer shorter than the frame layout it was checked against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truncated;

/// Why a frame was not understood.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// An extended-id or remote frame: this link uses classic data frames with standard ids.
    NotClassicData,
    /// A standard id this link does not define.
    UnknownId(u16),
    /// Fewer data bytes than the frame's layout needs.
    Short { id: u16, len: usize, needed: usize },
    /// A field with a value the layout does not define.
    InvalidField { id: u16, what: &'static str },
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameError::NotClassicData => write!(f, "not a classic standard-id data frame"),
            FrameError::UnknownId(id) => write!(f, "unknown CAN id {id:#05x}"),
            FrameError::Short { id, len, needed } => {
                write!(f, "frame {id:#05x} has {len} data bytes, needs {needed}")
            }
            FrameError::InvalidField { id, what } => write!(f, "frame {id:#05x}: invalid {what}"),
        }
    }
}

/// Any frame of the link, parsed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Opens a control step.
    StepMarker(StepMarkerRepr),
    /// One IMU node's reading; `node` 0–3 is the node on link 4–7.
    Imu { node: u8, repr: ImuRepr },
    /// The target's position relative to the end effector.
    Target(TargetRepr),
    /// The monitor's verdict for a step.
    DetectorOutput(DetectorOutputRepr),
    /// The monitor's periodic status.
    Status(StatusRepr),
}

impl Message {
    /// Parses the data of a standard-id frame.
    pub fn parse(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        let short = |needed: usize| FrameError::Short {
            id,
            len: data.len(),
            needed,
        };
        match id {
            ids::STEP_MARKER => {
                let f = step_marker::StepMarkerFrame::new_checked(data)
                    .map_err(|_| short(step_marker::LEN))?;
                Ok(Message::StepMarker(StepMarkerRepr::parse(&f)))
            }
            ids::TARGET => {
                let f = target::TargetFrame::new_checked(data).map_err(|_| short(target::LEN))?;
                Ok(Message::Target(TargetRepr::parse(&f)))
            }
            ids::DETECTOR_OUTPUT => {
                let f = detector_output::DetectorOutputFrame::new_checked(data)
                    .map_err(|_| short(detector_output::LEN))?;
                DetectorOutputRepr::parse(&f).map(Message::DetectorOutput)
            }
            ids::STATUS => {
                let f = status::StatusFrame::new_checked(data).map_err(|_| short(status::LEN))?;
                Ok(Message::Status(StatusRepr::parse(&f)))
            }
            _ if (ids::IMU_BASE..ids::IMU_BASE + 4).contains(&id) => {
                let f = imu::ImuFrame::new_checked(data).map_err(|_| short(imu::LEN))?;
                Ok(Message::Imu {
                    node: (id - ids::IMU_BASE) as u8,
                    repr: ImuRepr::parse(&f),
                })
            }
            _ => Err(FrameError::UnknownId(id)),
        }
    }

    /// Parses any `embedded-can` frame.
    pub fn parse_frame<F: embedded_can::Frame>(frame: &F) -> Result<Self, FrameError> {
        match (frame.id(), frame.is_data_frame()) {
            (embedded_can::Id::Standard(id), true) => Self::parse(id.as_raw(), frame.data()),
            _ => Err(FrameError::NotClassicData),
        }
    }

    /// The frame's standard id.
    pub fn id(&self) -> u16 {
        match self {
            Message::StepMarker(_) => ids::STEP_MARKER,
            Message::Imu { node, .. } => ids::IMU_BASE + u16::from((*node).min(3)),
            Message::Target(_) => ids::TARGET,
            Message::DetectorOutput(_) => ids::DETECTOR_OUTPUT,
            Message::Status(_) => ids::STATUS,
        }
    }

    /// Writes the frame's data; returns the id and the data length.
    pub fn emit(&self, data: &mut [u8; 8]) -> (u16, usize) {
        *data = [0; 8];
        let len = match self {
            Message::StepMarker(r) => put(data, r.to_bytes()),
            Message::Imu { repr, .. } => put(data, repr.to_bytes()),
            Message::Target(r) => put(data, r.to_bytes()),
            Message::DetectorOutput(r) => put(data, r.to_bytes()),
            Message::Status(r) => put(data, r.to_bytes()),
        };
        (self.id(), len)
    }

    /// The frame as a [`RawFrame`].
    pub fn to_raw(&self) -> RawFrame {
        let mut data = [0u8; 8];
        let (id, len) = self.emit(&mut data);
        RawFrame::from_parts(id, data, len)
    }

    /// Builds an `embedded-can` frame of any implementation.
    pub fn to_frame<F: embedded_can::Frame>(&self) -> Option<F> {
        let mut data = [0u8; 8];
        let (id, len) = self.emit(&mut data);
        F::new(embedded_can::StandardId::new(id)?, &data[..len])
    }
}

/// Converts a physical value to a signed raw integer of `bits` bits, saturating at the range.
pub(crate) fn to_raw(value: f32, factor: f32, bits: u32) -> i32 {
    let max = (1i32 << (bits - 1)) - 1;
    let min = -(1i32 << (bits - 1));
    let r = libm::roundf(value / factor);
    if r.is_nan() {
        0
    } else {
        (r as i32).clamp(min, max)
    }
}

/// Reads `len` bits from `start` of a little-endian word as a signed integer.
pub(crate) fn get_signed(word: u64, start: u32, len: u32) -> i32 {
    let raw = (word >> start) & ((1u64 << len) - 1);
    // Sign-extend from `len` bits.
    ((raw << (64 - len)) as i64 >> (64 - len)) as i32
}

/// Writes the low `len` bits of `value` at `start` of a little-endian word.
pub(crate) fn set_bits(word: &mut u64, start: u32, len: u32, value: i32) {
    let mask = ((1u64 << len) - 1) << start;
    *word = (*word & !mask) | (((value as i64 as u64) << start) & mask);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_helpers_sign_extend() {
        let mut w = 0u64;
        set_bits(&mut w, 8, 14, -1);
        assert_eq!(w, 0x3FFF << 8);
        assert_eq!(get_signed(w, 8, 14), -1);
        set_bits(&mut w, 22, 14, 8191);
        assert_eq!(get_signed(w, 22, 14), 8191);
        assert_eq!(get_signed(w, 8, 14), -1);
        assert_eq!(to_raw(1e9, 0.001, 14), 8191);
        assert_eq!(to_raw(-1e9, 0.001, 14), -8192);
        assert_eq!(to_raw(f32::NAN, 0.001, 14), 0);
    }

    #[test]
    fn unknown_and_short_frames_are_typed_errors() {
        assert_eq!(
            Message::parse(0x123, &[0; 8]),
            Err(FrameError::UnknownId(0x123))
        );
        assert_eq!(
            Message::parse(ids::IMU_BASE, &[0; 7]),
            Err(FrameError::Short {
                id: 0x181,
                len: 7,
                needed: 8
            })
        );
        assert_eq!(
            Message::parse(ids::STEP_MARKER, &[]),
            Err(FrameError::Short {
                id: 0x080,
                len: 0,
                needed: 2
            })
        );
    }

    #[test]
    fn extended_and_remote_frames_are_refused() {
        use embedded_can::Frame;
        let ext = RawFrame::new(embedded_can::ExtendedId::new(0x181).unwrap(), &[0; 8]).unwrap();
        assert_eq!(Message::parse_frame(&ext), Err(FrameError::NotClassicData));
        let rtr = RawFrame::new_remote(embedded_can::StandardId::new(0x181).unwrap(), 8).unwrap();
        assert_eq!(Message::parse_frame(&rtr), Err(FrameError::NotClassicData));
    }
}
