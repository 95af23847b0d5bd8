//! The checked payload every frame view of the link is built on.
//!
//! Invariant: a [`Payload<T, LEN>`] exists only over a buffer of at least `LEN` bytes
//! ([`Payload::new_checked`] is its one constructor), and it hands out exactly those `LEN` bytes
//! as an array. Each frame module names its fields as constant positions in that array
//! (smoltcp's `mod field`), so an accessor indexes a `[u8; LEN]` with a constant: out of range
//! is a compile error, not a runtime panic and not a made-up 0.
//!
//! ```
//! use detector_core::can::field::Payload;
//! let p = Payload::<_, 2>::new_checked(&[7u8, 1, 99][..]).unwrap();
//! assert_eq!(p.bytes(), [7, 1]);
//! assert!(Payload::<_, 2>::new_checked(&[7u8][..]).is_err());
//! ```

use super::Truncated;

/// A buffer checked to hold at least `LEN` bytes: the layout of one frame.
#[derive(Debug, Clone, Copy)]
pub struct Payload<T, const LEN: usize> {
    buffer: T,
}

impl<T: AsRef<[u8]>, const LEN: usize> Payload<T, LEN> {
    /// Wraps a buffer of at least `LEN` bytes.
    pub fn new_checked(buffer: T) -> Result<Self, Truncated> {
        if buffer.as_ref().len() < LEN {
            return Err(Truncated);
        }
        Ok(Self { buffer })
    }

    /// The layout's `LEN` bytes (a buffer may be longer: the rest is not the frame's).
    pub fn bytes(&self) -> [u8; LEN] {
        let mut out = [0u8; LEN];
        // Checked at construction; `get` keeps a buffer whose `as_ref` changed length
        // (no `AsRef` in this crate does) from panicking.
        if let Some(b) = self.buffer.as_ref().get(..LEN) {
            out.copy_from_slice(b);
        }
        out
    }

    /// The bytes as the little-endian 64-bit word the DBC's bit positions count in (`LEN` ≤ 8;
    /// the bytes past `LEN` read 0, as they do on the bus).
    pub fn word(&self) -> u64 {
        let mut w = [0u8; 8];
        for (d, s) in w.iter_mut().zip(self.bytes()) {
            *d = s;
        }
        u64::from_le_bytes(w)
    }
}

impl<'a, const LEN: usize> Payload<&'a mut [u8; LEN], LEN> {
    /// Over an array of exactly the layout's size: nothing to check.
    pub fn over_array(buffer: &'a mut [u8; LEN]) -> Self {
        Self { buffer }
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>, const LEN: usize> Payload<T, LEN> {
    /// Writes the layout's `LEN` bytes.
    pub fn set_bytes(&mut self, bytes: [u8; LEN]) {
        if let Some(b) = self.buffer.as_mut().get_mut(..LEN) {
            b.copy_from_slice(&bytes);
        }
    }
}

/// The parts every frame module shares, for a module with a `LEN` constant: the byte view
/// `$frame<T>` over a [`Payload`] (its one constructor `new_checked`), and `$repr::to_bytes`
/// through the repr's own `emit`.
macro_rules! frame_view {
    ($(#[$doc:meta])* $frame:ident, $repr:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy)]
        pub struct $frame<T: AsRef<[u8]>> {
            payload: $crate::can::field::Payload<T, LEN>,
        }

        impl<T: AsRef<[u8]>> $frame<T> {
            /// Wraps a buffer of at least [`LEN`] bytes.
            pub fn new_checked(buffer: T) -> Result<Self, $crate::can::Truncated> {
                $crate::can::field::Payload::new_checked(buffer).map(|payload| Self { payload })
            }
        }

        impl $repr {
            /// The frame's [`LEN`] data bytes.
            pub fn to_bytes(&self) -> [u8; LEN] {
                let mut b = [0u8; LEN];
                self.emit(&mut $frame {
                    payload: $crate::can::field::Payload::over_array(&mut b),
                });
                b
            }
        }
    };
}
pub(crate) use frame_view;

/// The little-endian `u16` at bytes `at`, `at + 1` of `b` (`at` a field constant).
pub(crate) const fn le_u16<const LEN: usize>(b: &[u8; LEN], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

/// Writes `v` little-endian at bytes `at`, `at + 1` of `b` (`at` a field constant).
pub(crate) fn set_le_u16<const LEN: usize>(b: &mut [u8; LEN], at: usize, v: u16) {
    [b[at], b[at + 1]] = v.to_le_bytes();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_once_then_reads_exactly_the_layout() {
        let buf = [1u8, 2, 3, 4, 5, 6, 7, 8, 9];
        let p = Payload::<_, 8>::new_checked(&buf[..]).unwrap();
        assert_eq!(p.bytes(), [1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(p.word(), 0x0807_0605_0403_0201);
        assert_eq!(
            Payload::<_, 8>::new_checked(&buf[..7]).err(),
            Some(Truncated)
        );
        let short = Payload::<_, 2>::new_checked(&buf[..]).unwrap();
        assert_eq!(short.word(), 0x0201);
    }

    #[test]
    fn writes_only_the_layout() {
        let mut buf = [0xAAu8; 4];
        Payload::<_, 2>::new_checked(&mut buf[..])
            .unwrap()
            .set_bytes([1, 2]);
        assert_eq!(buf, [1, 2, 0xAA, 0xAA]);
        assert_eq!(le_u16(&[0x34, 0x12], 0), 0x1234);
        let mut b = [0u8; 3];
        set_le_u16(&mut b, 1, 0x1234);
        assert_eq!(b, [0, 0x34, 0x12]);
    }
}
