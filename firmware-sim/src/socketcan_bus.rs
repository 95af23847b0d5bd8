//! Linux SocketCAN (`vcan0`, `can0`) through the `socketcan` crate.
//!
//! Two raw sockets on the interface: a reader thread moves frames from one into the bounded
//! [`RxQueue`] (the receive path only enqueues), and sends go out on the other. Where the kernel
//! has no CAN (`socket(AF_CAN)` fails with EAFNOSUPPORT, or the interface is missing: ENODEV),
//! [`SocketCanBus::open`] returns [`BusError::NoSocketCan`], which names the socketcand bus.

use std::time::Duration;

use detector_core::can::RawFrame;

use crate::bus::{Bus, BusError};
use crate::rx_queue::Received;
#[cfg(target_os = "linux")]
use crate::rx_queue::{now_us, RxQueue};

/// A SocketCAN interface as a [`Bus`].
pub struct SocketCanBus {
    interface: String,
    #[cfg(target_os = "linux")]
    tx: socketcan::CanSocket,
    #[cfg(target_os = "linux")]
    queue: std::sync::Arc<RxQueue>,
}

#[cfg(target_os = "linux")]
fn no_socketcan(interface: &str, e: &std::io::Error) -> BusError {
    let reason = match e.raw_os_error() {
        Some(97) => {
            "the kernel has no CAN support: socket(AF_CAN) failed with EAFNOSUPPORT".to_string()
        }
        Some(19) => "no such network interface (ENODEV)".to_string(),
        _ => e.to_string(),
    };
    BusError::NoSocketCan {
        interface: interface.to_string(),
        reason,
    }
}

impl SocketCanBus {
    /// Opens `interface`.
    #[cfg(target_os = "linux")]
    pub fn open(interface: &str) -> Result<Self, BusError> {
        use socketcan::Socket;
        let rx = socketcan::CanSocket::open(interface).map_err(|e| no_socketcan(interface, &e))?;
        let tx = socketcan::CanSocket::open(interface).map_err(|e| no_socketcan(interface, &e))?;
        rx.set_read_timeout(Duration::from_millis(200))?;
        let queue = std::sync::Arc::new(RxQueue::new());
        let q = std::sync::Arc::clone(&queue);
        std::thread::Builder::new()
            .name(format!("socketcan-{interface}"))
            .spawn(move || loop {
                match rx.read_frame() {
                    Ok(frame) => {
                        use embedded_can::Frame;
                        if let Some(raw) = (!frame.is_remote_frame())
                            .then(|| RawFrame::new(frame.id(), frame.data()))
                            .flatten()
                        {
                            q.push(Received {
                                frame: raw,
                                timestamp_us: now_us(),
                            });
                        }
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => {
                        eprintln!("socketcan: read failed, receive path stopped: {e}");
                        return;
                    }
                }
            })?;
        Ok(Self {
            interface: interface.to_string(),
            tx,
            queue,
        })
    }

    /// SocketCAN exists only on Linux.
    #[cfg(not(target_os = "linux"))]
    pub fn open(interface: &str) -> Result<Self, BusError> {
        Err(BusError::NoSocketCan {
            interface: interface.to_string(),
            reason: "SocketCAN is Linux-only".into(),
        })
    }
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        #[cfg(target_os = "linux")]
        {
            use embedded_can::Frame;
            use socketcan::Socket;
            let f = socketcan::CanFrame::new(frame.id(), frame.data())
                .ok_or_else(|| BusError::Protocol("frame does not fit classic CAN".into()))?;
            self.tx.write_frame(&f)?;
            Ok(())
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = frame;
            Err(BusError::Closed)
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        #[cfg(target_os = "linux")]
        return Ok(self.queue.pop(timeout));
        #[cfg(not(target_os = "linux"))]
        {
            let _ = timeout;
            Err(BusError::Closed)
        }
    }

    fn rx_overflow(&self) -> u64 {
        #[cfg(target_os = "linux")]
        return self.queue.overflow();
        #[cfg(not(target_os = "linux"))]
        0
    }

    fn describe(&self) -> String {
        format!("SocketCAN {}", self.interface)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where vcan0 exists this opens it; here (no kernel CAN) it must fail with the message
    /// that names the socketcand alternative.
    #[test]
    fn opens_vcan0_or_names_the_alternative() {
        match SocketCanBus::open("vcan0") {
            Ok(bus) => assert_eq!(bus.describe(), "SocketCAN vcan0"),
            Err(e @ BusError::NoSocketCan { .. }) => {
                eprintln!("skipped: {e}");
                assert!(e.to_string().contains("socketcand://"));
            }
            Err(e) => panic!("unexpected error: {e}"),
        }
    }
}
