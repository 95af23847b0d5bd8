//! A plain classic CAN frame: id, length and up to 8 data bytes, implementing
//! [`embedded_can::Frame`] so the codec and the assembler run without any driver crate.

use embedded_can::{Frame, Id};

/// A classic CAN frame held by value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFrame {
    id: Id,
    remote: bool,
    dlc: u8,
    data: [u8; 8],
}

impl RawFrame {
    /// A standard-id data frame, or `None` for an id over 11 bits or more than 8 bytes.
    pub fn standard(id: u16, data: &[u8]) -> Option<Self> {
        Self::new(embedded_can::StandardId::new(id)?, data)
    }

    /// A standard-id data frame from parts already known to be valid (id ≤ 0x7FF, len ≤ 8;
    /// out-of-range values are masked, never a panic).
    pub(crate) fn from_parts(id: u16, data: [u8; 8], len: usize) -> Self {
        let id =
            embedded_can::StandardId::new(id & 0x7FF).unwrap_or(embedded_can::StandardId::ZERO);
        Self {
            id: Id::Standard(id),
            remote: false,
            dlc: len.min(8) as u8,
            data,
        }
    }

    /// The 11-bit id of a standard-id data frame.
    pub fn standard_id(&self) -> Option<u16> {
        match (self.id, self.remote) {
            (Id::Standard(id), false) => Some(id.as_raw()),
            _ => None,
        }
    }
}

impl Frame for RawFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            remote: false,
            dlc: data.len() as u8,
            data: buf,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Self {
            id: id.into(),
            remote: true,
            dlc: dlc as u8,
            data: [0; 8],
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.dlc)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.dlc.min(8))]
        }
    }
}
