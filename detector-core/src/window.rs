//! The alarm window: the mean reward over the last `len` valid steps (Eq. 6 of the paper).
//!
//! Eq. 6 scores step t with the mean of R over t, t+1, t+2; online, that mean is known at step
//! t+2, so the window reports the mean of the most recent `len` rewards once it holds that many.
//! Storage is a fixed [`heapless::HistoryBuf`] of [`MAX_WINDOW`] entries.
//!
//! ```
//! use detector_core::window::RewardWindow;
//! let mut w = RewardWindow::new(3);
//! w.push(0.9);
//! w.push(0.6);
//! assert_eq!(w.mean(), None); // not full yet
//! w.push(0.3);
//! assert!((w.mean().unwrap() - 0.6).abs() < 1e-6);
//! ```

use heapless::HistoryBuf;

use crate::capacity::MAX_WINDOW;

/// Ring buffer of the latest rewards with a configurable length ≤ [`MAX_WINDOW`].
#[derive(Debug, Clone)]
pub struct RewardWindow {
    rewards: HistoryBuf<f32, MAX_WINDOW>,
    len: usize,
}

impl RewardWindow {
    /// A window over `len` steps; `len` is clamped to `1..=MAX_WINDOW` (the blob loader
    /// refuses other values before they get here).
    pub fn new(len: usize) -> Self {
        Self {
            rewards: HistoryBuf::new(),
            len: len.clamp(1, MAX_WINDOW),
        }
    }

    /// Steps averaged.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the window holds fewer rewards than its length.
    pub fn is_warming_up(&self) -> bool {
        self.rewards.len() < self.len
    }

    /// Whether no reward is held.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Adds the newest reward, dropping the oldest beyond the capacity.
    pub fn push(&mut self, reward: f32) {
        self.rewards.write(reward);
    }

    /// Mean of the newest `len` rewards, once there are that many.
    pub fn mean(&self) -> Option<f32> {
        if self.is_warming_up() {
            return None;
        }
        let sum: f32 = self.rewards.oldest_ordered().rev().take(self.len).sum();
        Some(sum / self.len as f32)
    }

    /// Forgets every reward (a new episode, or a link outage longer than the window).
    pub fn clear(&mut self) {
        self.rewards.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slides_over_the_newest_rewards() {
        let mut w = RewardWindow::new(3);
        for r in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0] {
            w.push(r);
        }
        assert_eq!(w.mean(), Some(9.0));
    }

    #[test]
    fn length_is_clamped() {
        assert_eq!(RewardWindow::new(0).len(), 1);
        assert_eq!(RewardWindow::new(100).len(), MAX_WINDOW);
    }

    #[test]
    fn clear_restarts_warm_up() {
        let mut w = RewardWindow::new(2);
        w.push(1.0);
        w.push(1.0);
        assert!(w.mean().is_some());
        w.clear();
        assert!(w.is_warming_up());
        assert_eq!(w.mean(), None);
    }
}
