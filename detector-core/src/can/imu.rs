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
//! repr.emit(&mut ImuFrame::new_unchecked(&mut bytes[..]));
//! assert_eq!(ImuRepr::parse(&ImuFrame::new_checked(&bytes[..]).unwrap()), repr);
//! ```

use super::{get_signed, set_bits, to_raw, Truncated};

/// Data length.
pub const LEN: usize = 8;
/// Metres per position step.
pub const POSITION_FACTOR: f32 = 0.00025;
/// rad/s per angular-velocity step.
pub const ANGULAR_VELOCITY_FACTOR: f32 = 0.002;
const FIELD_BITS: u32 = 14;
const POSITION_START: [u32; 3] = [8, 22, 36];
const VELOCITY_START: u32 = 50;

/// Byte view of an IMU frame.
#[derive(Debug, Clone, Copy)]
pub struct ImuFrame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> ImuFrame<T> {
    /// Wraps a buffer without checking it (emit into a buffer of at least [`LEN`] bytes).
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer of at least [`LEN`] bytes.
    pub fn new_checked(buffer: T) -> Result<Self, Truncated> {
        if buffer.as_ref().len() < LEN {
            return Err(Truncated);
        }
        Ok(Self { buffer })
    }

    fn word(&self) -> u64 {
        let b = self.buffer.as_ref();
        let mut w = [0u8; 8];
        let n = b.len().min(8);
        w[..n].copy_from_slice(&b[..n]);
        u64::from_le_bytes(w)
    }

    /// Step counter.
    pub fn counter(&self) -> u8 {
        self.word() as u8
    }
    /// Raw position component (`axis` 0..3; others read 0).
    pub fn position_raw(&self, axis: usize) -> i32 {
        POSITION_START
            .get(axis)
            .map_or(0, |s| get_signed(self.word(), *s, FIELD_BITS))
    }
    /// Raw angular velocity.
    pub fn angular_velocity_raw(&self) -> i32 {
        get_signed(self.word(), VELOCITY_START, FIELD_BITS)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> ImuFrame<T> {
    fn set_word(&mut self, w: u64) {
        let b = self.buffer.as_mut();
        let n = b.len().min(8);
        b[..n].copy_from_slice(&w.to_le_bytes()[..n]);
    }
    /// Writes every field from raw values.
    pub fn set_raw(&mut self, counter: u8, position: [i32; 3], angular_velocity: i32) {
        let mut w = u64::from(counter);
        for (s, v) in POSITION_START.iter().zip(position) {
            set_bits(&mut w, *s, FIELD_BITS, v);
        }
        set_bits(&mut w, VELOCITY_START, FIELD_BITS, angular_velocity);
        self.set_word(w);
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
            position: [0, 1, 2].map(|a| frame.position_raw(a) as f32 * POSITION_FACTOR),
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
        let mut b = [0u8; LEN];
        self.emit(&mut ImuFrame::new_unchecked(&mut b[..]));
        Self::parse(&ImuFrame::new_unchecked(&b[..]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        repr.emit(&mut ImuFrame::new_unchecked(&mut b[..]));
        assert_eq!(b, GOLDEN, "{b:02X?}");
    }

    #[test]
    fn parses_golden_bytes() {
        let f = ImuFrame::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!(f.counter(), 0x2A);
        assert_eq!(
            [f.position_raw(0), f.position_raw(1), f.position_raw(2)],
            [2000, -1000, 4000]
        );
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
