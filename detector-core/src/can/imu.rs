//! IMU node frame (`0x181`–`0x184`, one per distal link): joint position and joint rate.
//!
//! ```text
//! bits   signal              type  factor        range
//!  0–7   counter             u8    1             step counter of the step marker
//!  8–21  position x          i14   0.00025 m     ±2.048 m
//! 22–35  position y          i14   0.00025 m
//! 36–49  position z          i14   0.00025 m
//! 50–63  angular velocity    i14   0.002 rad/s   ±16.384 rad/s
//! ```
//! Bits count from the least significant bit of the little-endian 64-bit word (DBC Intel order).
//!
//! ```
//! use detector_core::can::imu::{ImuFrame, ImuRepr};
//! let repr = ImuRepr { counter: 7, position: [0.5, -0.25, 1.0], angular_velocity: -0.5 };
//! let mut bytes = [0u8; 8];
//! repr.emit(&mut ImuFrame::new_checked(&mut bytes[..]).unwrap());
//! assert_eq!(ImuRepr::parse(&ImuFrame::new_checked(&bytes[..]).unwrap()), repr);
//! ```

use super::field::{frame_view, Payload};
use super::{get_signed, set_bits, to_raw};

/// Data length.
pub const LEN: usize = 8;
/// Metres per position step.
pub const POSITION_FACTOR: f32 = 0.00025;
/// rad/s per angular-velocity step.
pub const ANGULAR_VELOCITY_FACTOR: f32 = 0.002;
const FIELD_BITS: u32 = 14;
const POSITION_START: [u32; 3] = [8, 22, 36];
const VELOCITY_START: u32 = 50;

frame_view!(
    /// Byte view of an IMU frame.
    ImuFrame,
    ImuRepr
);

impl<T: AsRef<[u8]>> ImuFrame<T> {
    /// Step counter.
    pub fn counter(&self) -> u8 {
        self.payload.word() as u8
    }
    /// Raw position (x, y, z).
    pub fn position_raw(&self) -> [i32; 3] {
        let w = self.payload.word();
        POSITION_START.map(|s| get_signed(w, s, FIELD_BITS))
    }
    /// Raw angular velocity.
    pub fn angular_velocity_raw(&self) -> i32 {
        get_signed(self.payload.word(), VELOCITY_START, FIELD_BITS)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> ImuFrame<T> {
    /// Writes every field from raw values.
    pub fn set_raw(&mut self, counter: u8, position: [i32; 3], angular_velocity: i32) {
        let mut w = u64::from(counter);
        for (s, v) in POSITION_START.iter().zip(position) {
            set_bits(&mut w, *s, FIELD_BITS, v);
        }
        set_bits(&mut w, VELOCITY_START, FIELD_BITS, angular_velocity);
        self.payload.set_bytes(w.to_le_bytes());
    }
}

/// A parsed IMU reading, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuRepr {
    /// Step counter.
    pub counter: u8,
    /// Joint position in the world frame, m.
    pub position: [f32; 3],
    /// Joint rate relative to the parent link, rad/s.
    pub angular_velocity: f32,
}

impl ImuRepr {
    /// Reads the physical values.
    pub fn parse<T: AsRef<[u8]>>(frame: &ImuFrame<T>) -> Self {
        Self {
            counter: frame.counter(),
            position: frame.position_raw().map(|p| p as f32 * POSITION_FACTOR),
            angular_velocity: frame.angular_velocity_raw() as f32 * ANGULAR_VELOCITY_FACTOR,
        }
    }

    /// Writes the frame; values beyond the range saturate.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut ImuFrame<T>) {
        frame.set_raw(
            self.counter,
            self.position
                .map(|p| to_raw(p, POSITION_FACTOR, FIELD_BITS)),
            to_raw(self.angular_velocity, ANGULAR_VELOCITY_FACTOR, FIELD_BITS),
        );
    }

    /// The reading as the receiver will see it (after the frame's quantization).
    pub fn quantized(&self) -> Self {
        let mut b = self.to_bytes();
        Self::parse(&ImuFrame {
            payload: Payload::over_array(&mut b),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::Truncated;

    /// Golden bytes: counter 0x2A, x = 0.5 m (raw 2000), y = −0.25 m (raw −1000),
    /// z = 1.0 m (raw 4000), ω = −0.5 rad/s (raw −250).
    const GOLDEN: [u8; 8] = [0x2A, 0xD0, 0x07, 0x06, 0x0F, 0xFA, 0x18, 0xFC];

    #[test]
    fn emits_golden_bytes() {
        let repr = ImuRepr {
            counter: 0x2A,
            position: [0.5, -0.25, 1.0],
            angular_velocity: -0.5,
        };
        let mut b = [0u8; 8];
        repr.emit(&mut ImuFrame::new_checked(&mut b[..]).unwrap());
        assert_eq!(b, GOLDEN, "{b:02X?}");
    }

    #[test]
    fn parses_golden_bytes() {
        let f = ImuFrame::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!(f.counter(), 0x2A);
        assert_eq!(f.position_raw(), [2000, -1000, 4000]);
        assert_eq!(f.angular_velocity_raw(), -250);
        let r = ImuRepr::parse(&f);
        assert_eq!(r.position, [0.5, -0.25, 1.0]);
        assert_eq!(r.angular_velocity, -0.5);
    }

    #[test]
    fn saturates_out_of_range() {
        let repr = ImuRepr {
            counter: 0,
            position: [5.0, -5.0, 0.0],
            angular_velocity: 100.0,
        };
        let q = repr.quantized();
        assert_eq!(q.position[0], 8191.0 * POSITION_FACTOR);
        assert_eq!(q.position[1], -8192.0 * POSITION_FACTOR);
        assert_eq!(q.angular_velocity, 8191.0 * ANGULAR_VELOCITY_FACTOR);
    }

    #[test]
    fn short_buffer_is_refused() {
        assert_eq!(ImuFrame::new_checked(&[0u8; 7][..]).err(), Some(Truncated));
    }
}
