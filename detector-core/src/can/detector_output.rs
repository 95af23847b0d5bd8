//! Detector output frame (`0x090`): the monitor's verdict for one control step.
//!
//! ```text
//! byte  signal        type  factor     meaning
//!    0  counter       u8    1          the step's counter
//!  1–2  reward        i16   1/8192     R_AVRIL (valid if flag bit 3)
//!  3–4  window_mean   i16   1/8192     r_a over the window (valid if flag bit 4)
//!    5  flags         u8               bits 0–1 state (0 warming up, 1 normal, 2 alarm,
//!                                      3 degraded); bit 2 alarm latched; bit 3 reward valid;
//!                                      bit 4 window valid
//!    6  missing       u8               frames missing in a degraded step: bits 0–3 IMU
//!                                      nodes 4–7, bit 4 target, bit 5 step marker
//!    7  reserved      u8               0
//! ```
//! 1/8192 gives ±4 with 1.2e-4 resolution: the Beta reward's [0, 1] and the Normal ablation's
//! usual range both fit.

use super::field::{frame_view, le_u16, set_le_u16};
use super::{to_raw, FrameError};
use crate::detector::DetectorState;

/// Data length.
pub const LEN: usize = 8;
/// Reward units per raw step.
pub const REWARD_FACTOR: f32 = 1.0 / 8192.0;
const STATE_MASK: u8 = 0x03;
const FLAG_LATCHED: u8 = 1 << 2;
const FLAG_REWARD_VALID: u8 = 1 << 3;
const FLAG_WINDOW_VALID: u8 = 1 << 4;

/// Byte positions of the fields (the u16s little-endian from there; byte 7 is reserved, 0).
mod field {
    pub const COUNTER: usize = 0;
    pub const REWARD: usize = 1;
    pub const WINDOW_MEAN: usize = 3;
    pub const FLAGS: usize = 5;
    pub const MISSING: usize = 6;
}

frame_view!(
    /// Byte view of a detector output frame.
    DetectorOutputFrame,
    DetectorOutputRepr
);

impl<T: AsRef<[u8]>> DetectorOutputFrame<T> {
    /// Step counter.
    pub fn counter(&self) -> u8 {
        self.payload.bytes()[field::COUNTER]
    }
    /// Raw reward.
    pub fn reward_raw(&self) -> i16 {
        le_u16(&self.payload.bytes(), field::REWARD) as i16
    }
    /// Raw window mean.
    pub fn window_mean_raw(&self) -> i16 {
        le_u16(&self.payload.bytes(), field::WINDOW_MEAN) as i16
    }
    /// Flag byte.
    pub fn flags(&self) -> u8 {
        self.payload.bytes()[field::FLAGS]
    }
    /// Missing-frame mask.
    pub fn missing(&self) -> u8 {
        self.payload.bytes()[field::MISSING]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> DetectorOutputFrame<T> {
    /// Writes every field from raw values.
    pub fn set_raw(&mut self, counter: u8, reward: i16, window_mean: i16, flags: u8, missing: u8) {
        let mut b = [0u8; LEN];
        b[field::COUNTER] = counter;
        set_le_u16(&mut b, field::REWARD, reward as u16);
        set_le_u16(&mut b, field::WINDOW_MEAN, window_mean as u16);
        b[field::FLAGS] = flags;
        b[field::MISSING] = missing;
        self.payload.set_bytes(b);
    }
}

/// A parsed detector output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorOutputRepr {
    /// The step's counter.
    pub counter: u8,
    /// R_AVRIL, quantized to the frame's resolution.
    pub reward: Option<f32>,
    /// r_a, quantized to the frame's resolution.
    pub window_mean: Option<f32>,
    /// The step's state.
    pub state: DetectorState,
    /// Alarm raised since the last reset.
    pub alarm_latched: bool,
    /// Missing-frame mask of a degraded step.
    pub missing: u8,
}

/// `x` as the frame carries it: the nearest multiple of [`REWARD_FACTOR`] within ±4.
pub fn quantize_reward(x: f32) -> f32 {
    to_raw(x, REWARD_FACTOR, 16) as f32 * REWARD_FACTOR
}

impl DetectorOutputRepr {
    /// Reads the fields; an undefined state code is an error.
    pub fn parse<T: AsRef<[u8]>>(frame: &DetectorOutputFrame<T>) -> Result<Self, FrameError> {
        let flags = frame.flags();
        let state =
            DetectorState::from_code(flags & STATE_MASK).ok_or(FrameError::InvalidField {
                id: super::ids::DETECTOR_OUTPUT,
                what: "state",
            })?;
        Ok(Self {
            counter: frame.counter(),
            reward: (flags & FLAG_REWARD_VALID != 0)
                .then(|| f32::from(frame.reward_raw()) * REWARD_FACTOR),
            window_mean: (flags & FLAG_WINDOW_VALID != 0)
                .then(|| f32::from(frame.window_mean_raw()) * REWARD_FACTOR),
            state,
            alarm_latched: flags & FLAG_LATCHED != 0,
            missing: frame.missing(),
        })
    }

    /// Writes the frame; rewards beyond ±4 saturate.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut DetectorOutputFrame<T>) {
        let raw = |v: Option<f32>| v.map_or(0, |x| to_raw(x, REWARD_FACTOR, 16) as i16);
        let mut flags = self.state as u8 & STATE_MASK;
        if self.alarm_latched {
            flags |= FLAG_LATCHED;
        }
        if self.reward.is_some() {
            flags |= FLAG_REWARD_VALID;
        }
        if self.window_mean.is_some() {
            flags |= FLAG_WINDOW_VALID;
        }
        frame.set_raw(
            self.counter,
            raw(self.reward),
            raw(self.window_mean),
            flags,
            self.missing,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// counter 5, reward 0.75, window 0.5, alarm, latched.
    const GOLDEN: [u8; 8] = [0x05, 0x00, 0x18, 0x00, 0x10, 0x1E, 0x00, 0x00];

    #[test]
    fn golden_bytes_both_ways() {
        let repr = DetectorOutputRepr {
            counter: 5,
            reward: Some(0.75),
            window_mean: Some(0.5),
            state: DetectorState::Alarm,
            alarm_latched: true,
            missing: 0,
        };
        let mut b = [0u8; 8];
        repr.emit(&mut DetectorOutputFrame::new_checked(&mut b[..]).unwrap());
        assert_eq!(b, GOLDEN);
        assert_eq!(
            DetectorOutputRepr::parse(&DetectorOutputFrame::new_checked(&GOLDEN[..]).unwrap()),
            Ok(repr)
        );
        assert_eq!(repr.to_bytes(), GOLDEN);
        assert!(DetectorOutputFrame::new_checked(&GOLDEN[..7]).is_err());
    }

    #[test]
    fn degraded_has_no_values() {
        let repr = DetectorOutputRepr {
            counter: 9,
            reward: None,
            window_mean: None,
            state: DetectorState::Degraded,
            alarm_latched: false,
            missing: 0b10_0001,
        };
        let mut b = [0u8; 8];
        repr.emit(&mut DetectorOutputFrame::new_checked(&mut b[..]).unwrap());
        assert_eq!(b, [0x09, 0, 0, 0, 0, 0x03, 0x21, 0]);
        assert_eq!(
            DetectorOutputRepr::parse(&DetectorOutputFrame::new_checked(&b[..]).unwrap()),
            Ok(repr)
        );
    }

    #[test]
    fn reward_quantization() {
        assert_eq!(quantize_reward(0.75), 0.75);
        assert_eq!(quantize_reward(10.0), 32767.0 / 8192.0);
        assert!((quantize_reward(0.123456) - 0.123456).abs() <= REWARD_FACTOR / 2.0);
    }
}
