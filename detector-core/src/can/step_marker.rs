//! Step marker (`0x080`): a CANopen-style SYNC that opens control step `counter`.
//!
//! ```text
//! byte  signal   type  meaning
//!    0  counter  u8    control-step counter, wraps at 256
//!    1  flags    u8    bit 0: first step of an episode (the monitor resets its window)
//! ```

use super::Truncated;

/// Data length.
pub const LEN: usize = 2;
const FLAG_EPISODE_START: u8 = 0x01;

/// Byte view of a step marker.
#[derive(Debug, Clone, Copy)]
pub struct StepMarkerFrame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> StepMarkerFrame<T> {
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
    /// Step counter.
    pub fn counter(&self) -> u8 {
        self.buffer.as_ref().first().copied().unwrap_or(0)
    }
    /// Whether this step starts an episode.
    pub fn episode_start(&self) -> bool {
        self.buffer
            .as_ref()
            .get(1)
            .is_some_and(|f| f & FLAG_EPISODE_START != 0)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> StepMarkerFrame<T> {
    /// Writes both fields.
    pub fn set(&mut self, counter: u8, episode_start: bool) {
        if let [c, f, ..] = self.buffer.as_mut() {
            *c = counter;
            *f = if episode_start { FLAG_EPISODE_START } else { 0 };
        }
    }
}

/// A parsed step marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepMarkerRepr {
    /// Step counter.
    pub counter: u8,
    /// First step of an episode.
    pub episode_start: bool,
}

impl StepMarkerRepr {
    /// Reads the fields.
    pub fn parse<T: AsRef<[u8]>>(frame: &StepMarkerFrame<T>) -> Self {
        Self {
            counter: frame.counter(),
            episode_start: frame.episode_start(),
        }
    }
    /// Writes the frame.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut StepMarkerFrame<T>) {
        frame.set(self.counter, self.episode_start);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_bytes_both_ways() {
        let golden = [0xFF, 0x01];
        let mut b = [0u8; 2];
        StepMarkerRepr {
            counter: 255,
            episode_start: true,
        }
        .emit(&mut StepMarkerFrame::new_unchecked(&mut b[..]));
        assert_eq!(b, golden);
        let r = StepMarkerRepr::parse(&StepMarkerFrame::new_checked(&[0x07, 0x00][..]).unwrap());
        assert_eq!(
            r,
            StepMarkerRepr {
                counter: 7,
                episode_start: false
            }
        );
        assert!(StepMarkerFrame::new_checked(&[0x07][..]).is_err());
    }
}
