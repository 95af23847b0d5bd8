//! Detector status frame (`0x7A0`), sent periodically: which model runs and the link's health.
//!
//! ```text
//! byte  signal    type  meaning
//!  0–1  model_id  u16   low 16 bits of the blob's model id
//!  2–3  bad       u16   malformed, unknown-id and non-classic frames (saturating)
//!  4–5  missing   u16   frames missing from degraded steps (saturating)
//!  6–7  late      u16   frames that arrived after their step closed (saturating)
//! ```

use super::Truncated;

/// Data length.
pub const LEN: usize = 8;

/// Byte view of a status frame.
#[derive(Debug, Clone, Copy)]
pub struct StatusFrame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> StatusFrame<T> {
    /// Wraps a buffer without checking it.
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
    /// The `i`-th little-endian u16 (0..4).
    pub fn field(&self, i: usize) -> u16 {
        let b = self.buffer.as_ref();
        match b.get(2 * i..2 * i + 2) {
            Some(&[lo, hi]) => u16::from_le_bytes([lo, hi]),
            _ => 0,
        }
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> StatusFrame<T> {
    /// Writes the four fields.
    pub fn set_fields(&mut self, fields: [u16; 4]) {
        let b = self.buffer.as_mut();
        for (i, v) in fields.iter().enumerate() {
            if let Some(dst) = b.get_mut(2 * i..2 * i + 2) {
                dst.copy_from_slice(&v.to_le_bytes());
            }
        }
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
            model_id: frame.field(0),
            bad: frame.field(1),
            missing: frame.field(2),
            late: frame.field(3),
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
        repr.emit(&mut StatusFrame::new_unchecked(&mut b[..]));
        assert_eq!(b, golden);
        assert_eq!(
            StatusRepr::parse(&StatusFrame::new_checked(&golden[..]).unwrap()),
            repr
        );
        assert!(StatusFrame::new_checked(&golden[..4]).is_err());
    }
}
