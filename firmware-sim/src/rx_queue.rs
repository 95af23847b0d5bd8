//! The firmware's receive queue: bounded and allocation-free (`heapless::Deque`), as an MCU's
//! CAN interrupt would fill it. The lock stands for the interrupt-masking critical section;
//! it is held only to push or pop one frame. Producers never wait for space: a full queue
//! drops the frame and counts it, so a flood cannot stall a sender or grow memory.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use detector_core::can::RawFrame;

/// Frames the firmware's queue holds (host-side tools may size theirs larger).
pub const RX_CAPACITY: usize = 1024;

/// A received frame and when it arrived (µs since the Unix epoch).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// The frame.
    pub frame: RawFrame,
    /// Arrival time, µs since the epoch.
    pub timestamp_us: u64,
}

/// The bounded receive queue with a wake-up for the consuming thread.
pub struct RxQueue<const N: usize = RX_CAPACITY> {
    queue: Mutex<heapless::Deque<Received, N>>,
    ready: Condvar,
    enqueued: AtomicU64,
    overflow: AtomicU64,
}

impl<const N: usize> Default for RxQueue<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> RxQueue<N> {
    /// An empty queue.
    pub fn new() -> Self {
        Self {
            queue: Mutex::new(heapless::Deque::new()),
            ready: Condvar::new(),
            enqueued: AtomicU64::new(0),
            overflow: AtomicU64::new(0),
        }
    }

    /// Producer side: enqueue, or count an overflow; wakes the consumer. Never waits for space.
    pub fn push(&self, item: Received) -> bool {
        let ok = match self.queue.lock() {
            Ok(mut q) => q.push_back(item).is_ok(),
            Err(_) => false,
        };
        let counter = if ok { &self.enqueued } else { &self.overflow };
        counter.fetch_add(1, Ordering::Relaxed);
        self.ready.notify_one();
        ok
    }

    /// Consumer side: the next frame, waiting up to `timeout`.
    pub fn pop(&self, timeout: Duration) -> Option<Received> {
        let deadline = Instant::now() + timeout;
        let mut q = self.queue.lock().ok()?;
        loop {
            if let Some(r) = q.pop_front() {
                return Some(r);
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            q = self.ready.wait_timeout(q, deadline - now).ok()?.0;
        }
    }

    /// Frames accepted since creation.
    pub fn enqueued(&self) -> u64 {
        self.enqueued.load(Ordering::Relaxed)
    }

    /// Frames dropped because the queue was full.
    pub fn overflow(&self) -> u64 {
        self.overflow.load(Ordering::Relaxed)
    }
}

/// Microseconds since the Unix epoch.
pub fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn frame(i: u8) -> Received {
        Received {
            frame: RawFrame::standard(0x100, &[i]).unwrap(),
            timestamp_us: u64::from(i),
        }
    }

    #[test]
    fn bounded_and_counts_overflow() {
        let q: RxQueue = RxQueue::new();
        for i in 0..RX_CAPACITY + 5 {
            q.push(frame(i as u8));
        }
        assert_eq!(q.enqueued(), RX_CAPACITY as u64);
        assert_eq!(q.overflow(), 5);
        assert_eq!(q.pop(Duration::ZERO).unwrap().timestamp_us, 0);
    }

    #[test]
    fn wakes_a_waiting_consumer() {
        let q: Arc<RxQueue> = Arc::new(RxQueue::new());
        assert!(q.pop(Duration::from_millis(1)).is_none());
        let p = Arc::clone(&q);
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            p.push(frame(7));
        });
        let got = q.pop(Duration::from_secs(5)).unwrap();
        assert_eq!(got.timestamp_us, 7);
        t.join().unwrap();
    }
}
