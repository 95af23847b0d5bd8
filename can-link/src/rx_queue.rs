//! The firmware's receive queue: bounded and allocation-free (`heapless::Deque`), as an MCU's
//! CAN interrupt would fill it. The lock stands for the interrupt-masking critical section;
//! it is held only to push or pop one frame. Producers never wait for space: a full queue
//! drops the frame and counts it, so a flood cannot stall a sender or grow memory.
//!
//! A producer that dies (a socket read failed, the peer hung up) [`RxQueue::close`]s the queue
//! with its reason: the consumer gets the frames still queued, then that reason, instead of
//! waiting forever on a receive path that no longer exists.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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
    closed: AtomicBool,
    /// Why the producer stopped; set once, host-side only (the MCU's receive path never dies).
    reason: Mutex<Option<String>>,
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
            closed: AtomicBool::new(false),
            reason: Mutex::new(None),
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

    /// Consumer side: the next frame, waiting up to `timeout` (not at all once closed).
    pub fn pop(&self, timeout: Duration) -> Option<Received> {
        let deadline = Instant::now().checked_add(timeout);
        let mut q = self.queue.lock().ok()?;
        loop {
            if let Some(r) = q.pop_front() {
                return Some(r);
            }
            if self.closed.load(Ordering::Acquire) {
                return None;
            }
            let now = Instant::now();
            // An unrepresentable deadline (a huge timeout) waits in bounded slices.
            let wait = match deadline {
                Some(d) if now >= d => return None,
                Some(d) => d - now,
                None => Duration::from_secs(3600),
            };
            q = self.ready.wait_timeout(q, wait).ok()?.0;
        }
    }

    /// Consumer side: like [`RxQueue::pop`], but once the queue is closed and drained, the
    /// producer's reason as the error.
    pub fn pop_or_closed(&self, timeout: Duration) -> Result<Option<Received>, Closed> {
        match self.pop(timeout) {
            Some(r) => Ok(Some(r)),
            None => match self.closed_reason() {
                Some(reason) => Err(Closed(reason)),
                None => Ok(None),
            },
        }
    }

    /// Producer side, once: no more frames will come, because of `reason`. Wakes the consumer;
    /// frames already queued are still delivered. A second close keeps the first reason.
    pub fn close(&self, reason: impl Into<String>) {
        if let Ok(mut r) = self.reason.lock() {
            if r.is_none() {
                *r = Some(reason.into());
            }
        }
        // Set under the queue lock, so a consumer between its check and its wait cannot miss
        // the wake-up.
        let _q = self.queue.lock();
        self.closed.store(true, Ordering::Release);
        self.ready.notify_all();
    }

    /// Why the producer stopped, once it has.
    pub fn closed_reason(&self) -> Option<String> {
        if !self.closed.load(Ordering::Acquire) {
            return None;
        }
        let reason = self.reason.lock().ok().and_then(|r| r.clone());
        Some(reason.unwrap_or_else(|| "receive path stopped".to_string()))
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

/// The queue is closed and drained: no frame will come. Holds the producer's reason (what
/// its reader saw: a hang-up, a read error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Closed(pub String);

impl std::fmt::Display for Closed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Closed {}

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

    #[test]
    fn close_wakes_the_consumer_and_keeps_queued_frames() {
        let q: Arc<RxQueue> = Arc::new(RxQueue::new());
        q.push(frame(1));
        let p = Arc::clone(&q);
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            p.close("read failed: EIO");
            p.close("second reason is ignored");
        });
        assert_eq!(
            q.pop_or_closed(Duration::ZERO)
                .unwrap()
                .unwrap()
                .timestamp_us,
            1
        );
        // Blocks until the close, not for the whole timeout.
        let start = Instant::now();
        assert_eq!(
            q.pop_or_closed(Duration::from_secs(30)).unwrap_err(),
            Closed("read failed: EIO".into())
        );
        assert!(start.elapsed() < Duration::from_secs(10));
        t.join().unwrap();
        assert!(
            q.pop(Duration::from_secs(30)).is_none(),
            "no wait once closed"
        );
        assert!(
            q.pop(Duration::MAX).is_none(),
            "a huge timeout does not overflow"
        );
    }
}
