//! Step marker (`0x080`): a CANopen-style SYNC that opens control step `counter`.
//!
//! ```text
//! byte  signal   type  meaning
//!    0  counter  u8    control-step counter, wraps at 256
//!    1  flags    u8    bit 0: first step of an episode (the monitor resets its window)
//! ```

use super::field::frame_view;

/// Data length.
pub const LEN: usize = 2;
const FLAG_EPISODE_START: u8 = 0x01;

/// Byte positions of the fields.
mod field {
    pub const COUNTER: usize = 0;
    pub const FLAGS: usize = 1;
}

frame_view!(
    /// Byte view of a step marker.
    StepMarkerFrame,
    StepMarkerRepr
);

impl<T: AsRef<[u8]>> StepMarkerFrame<T> {
    /// Step counter.
    pub fn counter(&self) -> u8 {
        self.payload.bytes()[field::COUNTER]
    }
    /// Whether this step starts an episode.
    pub fn episode_start(&self) -> bool {
        self.payload.bytes()[field::FLAGS] & FLAG_EPISODE_START != 0
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> StepMarkerFrame<T> {
    /// Writes both fields.
    pub fn set(&mut self, counter: u8, episode_start: bool) {
        let mut b = [0u8; LEN];
        b[field::COUNTER] = counter;
        b[field::FLAGS] = if episode_start { FLAG_EPISODE_START } else { 0 };
        self.payload.set_bytes(b);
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
        .emit(&mut StepMarkerFrame::new_checked(&mut b[..]).unwrap());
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
