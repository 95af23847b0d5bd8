//! Target tracker frame (`0x185`): the target's position relative to the end effector.
//!
//! ```text
//! byte  signal        type  factor     range
//!    0  counter       u8    1
//!  1–2  dx            i16   0.0001 m   ±3.2768 m
//!  3–4  dy            i16   0.0001 m
//!  5–6  dz            i16   0.0001 m
//!    7  flags         u8    bit 0: target tracked (0 = lost; the step is then degraded)
//! ```

use super::field::{frame_view, le_u16, set_le_u16};
use super::to_raw;

/// Data length.
pub const LEN: usize = 8;
/// Metres per step.
pub const POSITION_FACTOR: f32 = 0.0001;
const FLAG_TRACKED: u8 = 0x01;

/// Byte positions of the fields (dx, dy, dz little-endian i16s from `POSITION[axis]`).
mod field {
    pub const COUNTER: usize = 0;
    pub const POSITION: [usize; 3] = [1, 3, 5];
    pub const FLAGS: usize = 7;
}

frame_view!(
    /// Byte view of a target frame.
    TargetFrame,
    TargetRepr
);

impl<T: AsRef<[u8]>> TargetFrame<T> {
    /// Step counter.
    pub fn counter(&self) -> u8 {
        self.payload.bytes()[field::COUNTER]
    }
    /// Raw relative position (dx, dy, dz).
    pub fn position_raw(&self) -> [i16; 3] {
        let b = self.payload.bytes();
        field::POSITION.map(|at| le_u16(&b, at) as i16)
    }
    /// Whether the tracker sees the target.
    pub fn tracked(&self) -> bool {
        self.payload.bytes()[field::FLAGS] & FLAG_TRACKED != 0
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> TargetFrame<T> {
    /// Writes every field from raw values.
    pub fn set_raw(&mut self, counter: u8, position: [i16; 3], tracked: bool) {
        let mut b = [0u8; LEN];
        b[field::COUNTER] = counter;
        for (at, v) in field::POSITION.into_iter().zip(position) {
            set_le_u16(&mut b, at, v as u16);
        }
        b[field::FLAGS] = if tracked { FLAG_TRACKED } else { 0 };
        self.payload.set_bytes(b);
    }
}

/// A parsed target reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetRepr {
    /// Step counter.
    pub counter: u8,
    /// Target position minus end-effector position, world frame, m.
    pub relative_position: [f32; 3],
    /// Whether the tracker sees the target.
    pub tracked: bool,
}

impl TargetRepr {
    /// Reads the physical values.
    pub fn parse<T: AsRef<[u8]>>(frame: &TargetFrame<T>) -> Self {
        Self {
            counter: frame.counter(),
            relative_position: frame.position_raw().map(|p| f32::from(p) * POSITION_FACTOR),
            tracked: frame.tracked(),
        }
    }
    /// Writes the frame; values beyond the range saturate.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut TargetFrame<T>) {
        let raw = self
            .relative_position
            .map(|p| to_raw(p, POSITION_FACTOR, 16) as i16);
        frame.set_raw(self.counter, raw, self.tracked);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// counter 0x11, (0.1234, −0.5, 0.0001) m, tracked.
    const GOLDEN: [u8; 8] = [0x11, 0xD2, 0x04, 0x78, 0xEC, 0x01, 0x00, 0x01];

    #[test]
    fn golden_bytes_both_ways() {
        let repr = TargetRepr {
            counter: 0x11,
            relative_position: [0.1234, -0.5, 0.0001],
            tracked: true,
        };
        let mut b = [0u8; 8];
        repr.emit(&mut TargetFrame::new_checked(&mut b[..]).unwrap());
        assert_eq!(b, GOLDEN);
        let back = TargetRepr::parse(&TargetFrame::new_checked(&GOLDEN[..]).unwrap());
        assert_eq!(back.counter, 0x11);
        assert!(back.tracked);
        for (a, b) in back.relative_position.iter().zip(&repr.relative_position) {
            assert!((a - b).abs() < 0.5 * POSITION_FACTOR);
        }
    }

    #[test]
    fn lost_target_and_short_buffer() {
        let mut g = GOLDEN;
        g[7] = 0;
        assert!(!TargetFrame::new_checked(&g[..]).unwrap().tracked());
        assert!(TargetFrame::new_checked(&g[..7]).is_err());
    }
}
