//! Detector status frame (`0x7A0`), sent periodically: which model runs and the link's health.
//!
//! ```text
//! byte  signal    type  meaning
//!  0–1  model_id  u16   low 16 bits of the blob's model id
//!  2–3  bad       u16   malformed, unknown-id and non-classic frames (saturating)
//!  4–5  missing   u16   frames missing from degraded steps (saturating)
//!  6–7  late      u16   frames that arrived after their step closed (saturating)
//! ```

use super::field::{frame_view, le_u16, set_le_u16};

/// Data length.
pub const LEN: usize = 8;

/// Byte positions of the fields (each a little-endian u16 from there).
mod field {
    pub const MODEL_ID: usize = 0;
    pub const BAD: usize = 2;
    pub const MISSING: usize = 4;
    pub const LATE: usize = 6;
}

frame_view!(
    /// Byte view of a status frame.
    StatusFrame,
    StatusRepr
);

impl<T: AsRef<[u8]>> StatusFrame<T> {
    /// Low 16 bits of the model id.
    pub fn model_id(&self) -> u16 {
        le_u16(&self.payload.bytes(), field::MODEL_ID)
    }
    /// Bad frames.
    pub fn bad(&self) -> u16 {
        le_u16(&self.payload.bytes(), field::BAD)
    }
    /// Missing frames.
    pub fn missing(&self) -> u16 {
        le_u16(&self.payload.bytes(), field::MISSING)
    }
    /// Late frames.
    pub fn late(&self) -> u16 {
        le_u16(&self.payload.bytes(), field::LATE)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> StatusFrame<T> {
    /// Writes the four fields: model id, bad, missing, late.
    pub fn set_fields(&mut self, [model_id, bad, missing, late]: [u16; 4]) {
        let mut b = [0u8; LEN];
        for (at, v) in [
            (field::MODEL_ID, model_id),
            (field::BAD, bad),
            (field::MISSING, missing),
            (field::LATE, late),
        ] {
            set_le_u16(&mut b, at, v);
        }
        self.payload.set_bytes(b);
    }
}

/// A parsed status frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusRepr {
    /// Low 16 bits of the model id.
    pub model_id: u16,
    /// Bad frames.
    pub bad: u16,
    /// Missing frames.
    pub missing: u16,
    /// Late frames.
    pub late: u16,
}

impl StatusRepr {
    /// Reads the fields.
    pub fn parse<T: AsRef<[u8]>>(frame: &StatusFrame<T>) -> Self {
        Self {
            model_id: frame.model_id(),
            bad: frame.bad(),
            missing: frame.missing(),
            late: frame.late(),
        }
    }
    /// Writes the frame.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut StatusFrame<T>) {
        frame.set_fields([self.model_id, self.bad, self.missing, self.late]);
    }
    /// From wide counters, saturating each at `u16::MAX`.
    pub fn saturating(model_id: u32, bad: u32, missing: u32, late: u32) -> Self {
        let s = |v: u32| v.min(u32::from(u16::MAX)) as u16;
        Self {
            model_id: model_id as u16,
            bad: s(bad),
            missing: s(missing),
            late: s(late),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_bytes_both_ways() {
        let golden = [0xEF, 0xBE, 0x03, 0x00, 0x46, 0x00, 0xFF, 0xFF];
        let repr = StatusRepr::saturating(0x1234_BEEF, 3, 70, 1_000_000);
        assert_eq!(
            repr,
            StatusRepr {
                model_id: 0xBEEF,
                bad: 3,
                missing: 70,
                late: 0xFFFF
            }
        );
        let mut b = [0u8; 8];
        repr.emit(&mut StatusFrame::new_checked(&mut b[..]).unwrap());
        assert_eq!(b, golden);
        assert_eq!(
            StatusRepr::parse(&StatusFrame::new_checked(&golden[..]).unwrap()),
            repr
        );
        assert!(StatusFrame::new_checked(&golden[..4]).is_err());
    }
}
