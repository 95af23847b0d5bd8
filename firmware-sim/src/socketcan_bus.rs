//! Linux SocketCAN (`vcan0`, `can0`) through the `socketcan` crate.
//!
//! Two raw sockets on the interface: a reader thread moves frames from one into the bounded
//! [`RxQueue`] (the receive path only enqueues), and sends go out on the other. Where the kernel
//! has no CAN (`socket(AF_CAN)` fails with EAFNOSUPPORT, or the interface is missing: ENODEV),
//! [`SocketCanBus::open`] returns [`BusError::NoSocketCan`], which names the socketcand bus.
//!
//! If a read fails (the interface went down, the socket broke), the receive thread closes the
//! queue with the error: the next [`Bus::recv`] (after the frames already queued) and every
//! [`Bus::send`] return [`BusError::Disconnected`] naming it, so the firmware loop ends with that
//! error instead of running on deaf. The thread works over [`FrameSource`] and the bus over
//! [`FrameSink`], so [`SocketCanBus::from_parts`] builds the same bus over fakes where the
//! kernel has no CAN.

use std::io;
use std::sync::Arc;
use std::time::Duration;

use detector_core::can::RawFrame;

use crate::bus::{Bus, BusError};
use crate::rx_queue::{now_us, Received, RxQueue};

/// The receive side of a CAN interface, as the receive thread reads it.
pub trait FrameSource: Send + 'static {
    /// The next frame; `Ok(None)` after a read timeout or for a frame to skip (remote, FD).
    /// `WouldBlock`, `TimedOut` and `Interrupted` errors are retried; any other error ends
    /// the receive path.
    fn read_frame(&mut self) -> io::Result<Option<RawFrame>>;
}

/// The transmit side of a CAN interface.
pub trait FrameSink: Send + 'static {
    /// Writes one frame.
    fn write_frame(&mut self, frame: &RawFrame) -> Result<(), BusError>;
}

/// A SocketCAN interface as a [`Bus`].
pub struct SocketCanBus {
    interface: String,
    tx: Box<dyn FrameSink>,
    queue: Arc<RxQueue>,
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

#[cfg(target_os = "linux")]
struct CanRx(socketcan::CanSocket);

#[cfg(target_os = "linux")]
impl FrameSource for CanRx {
    fn read_frame(&mut self) -> io::Result<Option<RawFrame>> {
        use embedded_can::Frame;
        use socketcan::Socket;
        let frame = self.0.read_frame()?;
        Ok((!frame.is_remote_frame())
            .then(|| RawFrame::new(frame.id(), frame.data()))
            .flatten())
    }
}

#[cfg(target_os = "linux")]
struct CanTx(socketcan::CanSocket);

#[cfg(target_os = "linux")]
impl FrameSink for CanTx {
    fn write_frame(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        use embedded_can::Frame;
        use socketcan::Socket;
        let f = socketcan::CanFrame::new(frame.id(), frame.data())
            .ok_or_else(|| BusError::Protocol("frame does not fit classic CAN".into()))?;
        self.0.write_frame(&f)?;
        Ok(())
    }
}

/// Moves frames from `source` into `queue` until a read fails; then closes the queue with the
/// error (also if the thread ends any other way).
fn receive_loop(interface: &str, mut source: impl FrameSource, queue: &RxQueue) {
    struct CloseOnDrop<'a>(&'a RxQueue);
    impl Drop for CloseOnDrop<'_> {
        fn drop(&mut self) {
            self.0.close("the receive thread ended");
        }
    }
    let _guard = CloseOnDrop(queue);
    loop {
        match source.read_frame() {
            Ok(Some(frame)) => {
                queue.push(Received {
                    frame,
                    timestamp_us: now_us(),
                });
            }
            Ok(None) => {}
            Err(e) if crate::bus::is_transient(&e) => {}
            Err(e) => {
                let why = format!("SocketCAN {interface}: read failed, receive path stopped: {e}");
                eprintln!("socketcan: {why}");
                queue.close(why);
                return;
            }
        }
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
        Self::from_parts(interface, CanRx(rx), CanTx(tx))
    }

    /// SocketCAN exists only on Linux.
    #[cfg(not(target_os = "linux"))]
    pub fn open(interface: &str) -> Result<Self, BusError> {
        Err(BusError::NoSocketCan {
            interface: interface.to_string(),
            reason: "SocketCAN is Linux-only".into(),
        })
    }

    /// The bus over any receive and transmit side: the raw sockets in [`SocketCanBus::open`],
    /// fakes in tests. Starts the receive thread.
    pub fn from_parts(
        interface: &str,
        source: impl FrameSource,
        sink: impl FrameSink,
    ) -> Result<Self, BusError> {
        let queue = Arc::new(RxQueue::new());
        let (q, name) = (Arc::clone(&queue), interface.to_string());
        std::thread::Builder::new()
            .name(format!("socketcan-{interface}"))
            .spawn(move || receive_loop(&name, source, &q))?;
        Ok(Self {
            interface: interface.to_string(),
            tx: Box::new(sink),
            queue,
        })
    }
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        if let Some(why) = self.queue.closed_reason() {
            return Err(BusError::Disconnected(why));
        }
        self.tx.write_frame(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        self.queue
            .pop_or_closed(timeout)
            .map_err(BusError::Disconnected)
    }

    fn rx_overflow(&self) -> u64 {
        self.queue.overflow()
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

    /// Frames from a script, then an error (or nothing, forever).
    struct Scripted {
        frames: std::vec::IntoIter<RawFrame>,
        then: Option<io::Error>,
    }

    impl FrameSource for Scripted {
        fn read_frame(&mut self) -> io::Result<Option<RawFrame>> {
            if let Some(f) = self.frames.next() {
                return Ok(Some(f));
            }
            match self.then.take() {
                Some(e) => Err(e),
                None => {
                    std::thread::sleep(Duration::from_millis(5));
                    Err(io::ErrorKind::WouldBlock.into())
                }
            }
        }
    }

    struct Collect(Arc<std::sync::Mutex<Vec<RawFrame>>>);

    impl FrameSink for Collect {
        fn write_frame(&mut self, frame: &RawFrame) -> Result<(), BusError> {
            if let Ok(mut v) = self.0.lock() {
                v.push(*frame);
            }
            Ok(())
        }
    }

    #[test]
    fn a_read_error_closes_the_bus_with_that_error() {
        let f = RawFrame::standard(0x181, &[1, 2]).unwrap();
        let source = Scripted {
            frames: vec![f, f].into_iter(),
            then: Some(io::Error::from_raw_os_error(100)), // ENETDOWN
        };
        let sent = Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut bus =
            SocketCanBus::from_parts("vcan9", source, Collect(Arc::clone(&sent))).unwrap();
        // Sends pass while the receive path lives (the error may come any time after the
        // two frames, so only the frames are checked in order here).
        let mut got = 0;
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        let err = loop {
            assert!(std::time::Instant::now() < deadline, "no error reported");
            match bus.recv(Duration::from_millis(50)) {
                Ok(Some(r)) => {
                    assert_eq!(r.frame, f);
                    got += 1;
                }
                Ok(None) => {}
                Err(e) => break e,
            }
        };
        assert_eq!(got, 2, "queued frames come first");
        let text = err.to_string();
        assert!(
            text.contains("vcan9") && text.contains("read failed"),
            "{text}"
        );
        assert!(matches!(bus.send(&f), Err(BusError::Disconnected(_))));
        assert!(
            bus.recv(Duration::from_secs(10)).is_err(),
            "stays closed, no wait"
        );
    }

    #[test]
    fn timeouts_keep_the_receive_path_alive() {
        let source = Scripted {
            frames: Vec::new().into_iter(),
            then: None,
        };
        let sent = Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut bus =
            SocketCanBus::from_parts("vcan9", source, Collect(Arc::clone(&sent))).unwrap();
        assert!(bus.recv(Duration::from_millis(50)).unwrap().is_none());
        let f = RawFrame::standard(0x90, &[0; 8]).unwrap();
        bus.send(&f).unwrap();
        assert_eq!(sent.lock().unwrap().as_slice(), &[f]);
    }
}
