//! The fixed header: a byte view ([`BlobHeader`]) over the `field` ranges, after smoltcp's wire
//! views. `new_checked` accepts only a buffer of at least [`HEADER_LEN`] bytes and every range
//! ends within it, so no accessor can panic afterwards.

use core::ops::Range;

use super::LoadError;

/// The four bytes every blob starts with.
pub const MAGIC: [u8; 4] = *b"AVRD";
/// The payload layout this build reads and writes.
pub const FORMAT_VERSION: u16 = 4;
/// Size of the fixed header.
pub const HEADER_LEN: usize = 16;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32 (ISO-HDLC, the zlib/PNG one) of a byte slice.
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC32.checksum(bytes)
}

// Where each header field lies; `new_checked` guarantees the buffer covers all of them.
mod field {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..4;
    pub const VERSION: Range<usize> = 4..6;
    pub const RESERVED: Range<usize> = 6..8;
    pub const PAYLOAD_LEN: Range<usize> = 8..12;
    pub const CRC: Range<usize> = 12..16;
}

/// A byte view of the fixed blob header; accessors cannot panic once [`BlobHeader::new_checked`]
/// has accepted the buffer.
#[derive(Debug, Clone, Copy)]
pub struct BlobHeader<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> BlobHeader<T> {
    /// Wraps a buffer without checking its length.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer that holds at least a whole header.
    pub fn new_checked(buffer: T) -> Result<Self, LoadError> {
        let available = buffer.as_ref().len();
        if available < HEADER_LEN {
            return Err(LoadError::Truncated {
                needed: HEADER_LEN,
                available,
            });
        }
        Ok(Self { buffer })
    }

    fn u16_at(&self, r: Range<usize>) -> u16 {
        let b = self.buffer.as_ref();
        u16::from_le_bytes([b[r.start], b[r.start + 1]])
    }

    fn u32_at(&self, r: Range<usize>) -> u32 {
        let b = self.buffer.as_ref();
        u32::from_le_bytes([b[r.start], b[r.start + 1], b[r.start + 2], b[r.start + 3]])
    }

    /// The magic bytes.
    pub fn magic(&self) -> [u8; 4] {
        let b = &self.buffer.as_ref()[field::MAGIC];
        [b[0], b[1], b[2], b[3]]
    }
    /// The format version.
    pub fn version(&self) -> u16 {
        self.u16_at(field::VERSION)
    }
    /// The reserved field (written as 0).
    pub fn reserved(&self) -> u16 {
        self.u16_at(field::RESERVED)
    }
    /// Declared payload length.
    pub fn payload_len(&self) -> u32 {
        self.u32_at(field::PAYLOAD_LEN)
    }
    /// Declared CRC-32 of the payload.
    pub fn crc(&self) -> u32 {
        self.u32_at(field::CRC)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> BlobHeader<T> {
    /// Writes every header field.
    pub fn set_fields(&mut self, version: u16, payload_len: u32, crc: u32) {
        let b = self.buffer.as_mut();
        b[field::MAGIC].copy_from_slice(&MAGIC);
        b[field::VERSION].copy_from_slice(&version.to_le_bytes());
        b[field::RESERVED].copy_from_slice(&0u16.to_le_bytes());
        b[field::PAYLOAD_LEN].copy_from_slice(&payload_len.to_le_bytes());
        b[field::CRC].copy_from_slice(&crc.to_le_bytes());
    }
}

/// The header of a blob of format `version` over `payload` (its length and CRC): what a
/// writer puts before the payload. A payload over 4 GiB gets a length no reader accepts.
pub fn header_for(version: u16, payload: &[u8]) -> [u8; HEADER_LEN] {
    let mut out = [0u8; HEADER_LEN];
    let len = u32::try_from(payload.len()).unwrap_or(u32::MAX);
    BlobHeader::new_unchecked(&mut out[..]).set_fields(version, len, crc32(payload));
    out
}

#[cfg(test)]
mod tests {
    use crate::blob::fixtures::*;
    use crate::blob::*;

    #[test]
    fn header_golden_bytes() {
        let bytes = model(Numeric::F32).to_bytes().unwrap();
        assert_eq!(
            &bytes[0..8],
            &[b'A', b'V', b'R', b'D', 0x04, 0x00, 0x00, 0x00]
        );
        // The payload opens with the input kind code, then the model id (varint 0xA11CE).
        assert_eq!(
            &bytes[HEADER_LEN..HEADER_LEN + 4],
            &[0x00, 0xCE, 0xA3, 0x28]
        );
        let delta = delta_model(Numeric::F32).to_bytes().unwrap();
        assert_eq!(
            &delta[HEADER_LEN..HEADER_LEN + 4],
            &[0x01, 0xCE, 0xA3, 0x28]
        );
        let h = BlobHeader::new_checked(&bytes[..]).unwrap();
        assert_eq!(h.payload_len() as usize, bytes.len() - HEADER_LEN);
        assert_eq!(h.crc(), crc32(&bytes[HEADER_LEN..]));
        // CRC-32/ISO-HDLC check value.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }
}
