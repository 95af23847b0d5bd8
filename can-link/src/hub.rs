//! An in-process CAN bus: every frame sent by one port reaches every other port, like vcan.
//!
//! Ports are sinks that must not block the sender: the firmware's [`RxQueue`] and the
//! socketcand server's per-client writers both drop (and count) rather than wait. The hub is
//! the socketcand server's backbone and the test suite's loopback bus.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use detector_core::can::RawFrame;

use crate::bus::{Bus, BusError};
use crate::rx_queue::{now_us, Received, RxQueue};

/// Identifies a port on the hub.
pub type PortId = u64;

/// Where the hub delivers a port's frames. Must not block.
pub trait PortSink: Send + Sync {
    /// Delivers one frame; `false` if it had to be dropped.
    fn deliver(&self, item: &Received) -> bool;
}

impl PortSink for RxQueue {
    fn deliver(&self, item: &Received) -> bool {
        self.push(*item)
    }
}

/// Counters of the whole bus.
#[derive(Debug, Default)]
pub struct HubCounters {
    /// Frames sent onto the bus.
    pub frames: AtomicU64,
    /// Deliveries to ports.
    pub delivered: AtomicU64,
    /// Deliveries a port had to drop (its queue was full).
    pub dropped: AtomicU64,
}

/// The bus.
#[derive(Default)]
pub struct Hub {
    ports: RwLock<Vec<(PortId, Arc<dyn PortSink>)>>,
    next_id: AtomicU64,
    counters: HubCounters,
}

impl Hub {
    /// An empty bus.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Attaches a sink; it receives every frame other ports send.
    pub fn attach(&self, sink: Arc<dyn PortSink>) -> PortId {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut ports) = self.ports.write() {
            ports.push((id, sink));
        }
        id
    }

    /// Removes a port (a client disconnected).
    pub fn detach(&self, id: PortId) {
        if let Ok(mut ports) = self.ports.write() {
            ports.retain(|(p, _)| *p != id);
        }
    }

    /// Number of attached ports.
    pub fn port_count(&self) -> usize {
        self.ports.read().map_or(0, |p| p.len())
    }

    /// Sends a frame from port `from` to every other port, stamped now.
    pub fn broadcast(&self, from: PortId, frame: RawFrame) {
        let item = Received {
            frame,
            timestamp_us: now_us(),
        };
        self.counters.frames.fetch_add(1, Ordering::Relaxed);
        let Ok(ports) = self.ports.read() else { return };
        for (id, sink) in ports.iter() {
            if *id == from {
                continue;
            }
            if sink.deliver(&item) {
                self.counters.delivered.fetch_add(1, Ordering::Relaxed);
            } else {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The bus counters.
    pub fn counters(&self) -> &HubCounters {
        &self.counters
    }

    /// A local endpoint with its own receive queue.
    pub fn port(self: &Arc<Self>) -> HubPort {
        let queue = Arc::new(RxQueue::new());
        let id = self.attach(queue.clone());
        HubPort {
            hub: Arc::clone(self),
            id,
            queue,
        }
    }
}

/// A local endpoint on a [`Hub`]; detaches when dropped.
pub struct HubPort {
    hub: Arc<Hub>,
    id: PortId,
    queue: Arc<RxQueue>,
}

impl HubPort {
    /// This port's id.
    pub fn id(&self) -> PortId {
        self.id
    }
}

impl Drop for HubPort {
    fn drop(&mut self) {
        self.hub.detach(self.id);
    }
}

impl Bus for HubPort {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.hub.broadcast(self.id, *frame);
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        Ok(self.queue.pop(timeout))
    }

    fn rx_overflow(&self) -> u64 {
        self.queue.overflow()
    }

    fn describe(&self) -> String {
        format!("in-process bus port {}", self.id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fans_out_to_every_other_port() {
        let hub = Hub::new();
        let (mut a, mut b, mut c) = (hub.port(), hub.port(), hub.port());
        let f = RawFrame::standard(0x181, &[1, 2, 3]).unwrap();
        a.send(&f).unwrap();
        assert_eq!(b.recv(Duration::ZERO).unwrap().unwrap().frame, f);
        assert_eq!(c.recv(Duration::ZERO).unwrap().unwrap().frame, f);
        assert!(
            a.recv(Duration::ZERO).unwrap().is_none(),
            "no echo to the sender"
        );
        drop(c);
        assert_eq!(hub.port_count(), 2);
        assert_eq!(hub.counters().delivered.load(Ordering::Relaxed), 2);
    }
}
