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
//!
//! **Kernel drops.** A frame the kernel could not queue on the receive socket (its receive
//! buffer, `SO_RCVBUF`, was full because the reader fell behind) never reaches
//! the receive queue. The receive socket asks for the kernel's count of those with
//! `SO_RXQ_OVFL` (each `recvmsg` then carries the socket's drop count so far as a control
//! message), and [`Bus::kernel_dropped`] also reads it directly (`getsockopt(SO_MEMINFO)`,
//! `SK_MEMINFO_DROPS`: the same counter, including drops after the last frame read), so the
//! run summary accounts for them (`kernel_dropped`). The `socketcan` crate reads neither, so
//! the receive socket is read with `recvmsg` on its descriptor ([`decode_can_frame`] turns
//! the kernel's `struct can_frame` into a [`RawFrame`]; a remote frame is passed on, for the
//! monitor to count as malformed, not skipped).

use std::io;
use std::sync::atomic::{AtomicU64, Ordering};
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

    /// Frames the kernel dropped on this receive socket since it was opened (its receive
    /// buffer was full), as far as the reads so far have told; 0 where the source cannot know.
    fn kernel_dropped(&self) -> u64 {
        0
    }
}

/// The transmit side of a CAN interface.
pub trait FrameSink: Send + 'static {
    /// Writes one frame.
    fn write_frame(&mut self, frame: &RawFrame) -> Result<(), BusError>;
}

/// Asks the kernel for the receive socket's drop count now.
type DropProbe = Box<dyn Fn() -> Option<u64> + Send>;

/// A SocketCAN interface as a [`Bus`].
pub struct SocketCanBus {
    interface: String,
    tx: Box<dyn FrameSink>,
    queue: Arc<RxQueue>,
    /// The highest kernel drop count seen (the receive thread's reads, the probe).
    kernel_dropped: Arc<AtomicU64>,
    probe: Option<DropProbe>,
}

/// `struct can_frame` flags in `can_id` (linux/can.h).
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// The kernel's `struct can_frame` (CAN_MTU bytes: `can_id` in host byte order, the length,
/// three bytes the receive side ignores, eight data bytes) as a [`RawFrame`]. `None` for an
/// error frame (the receive socket's error filter is off: the kernel delivers none) or an id
/// out of range; a length above 8 is read as 8, as the kernel caps it.
pub fn decode_can_frame(bytes: &[u8; 16]) -> Option<RawFrame> {
    use embedded_can::{ExtendedId, Frame, Id, StandardId};
    let can_id = u32::from_ne_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    if can_id & CAN_ERR_FLAG != 0 {
        return None;
    }
    let id: Id = if can_id & CAN_EFF_FLAG != 0 {
        ExtendedId::new(can_id & ExtendedId::MAX.as_raw())?.into()
    } else {
        StandardId::new((can_id & u32::from(StandardId::MAX.as_raw())) as u16)?.into()
    };
    let len = usize::from(bytes[4].min(8));
    if can_id & CAN_RTR_FLAG != 0 {
        RawFrame::new_remote(id, len)
    } else {
        RawFrame::new(id, &bytes[8..8 + len])
    }
}

/// The two socket calls the `socketcan` crate does not make on the receive socket.
#[cfg(target_os = "linux")]
mod kernel {
    use std::io;
    use std::os::fd::RawFd;

    /// Bytes of a classic `struct can_frame` (CAN_MTU).
    pub const CAN_MTU: usize = 16;

    #[repr(C, align(8))]
    struct Aligned<const N: usize>([u8; N]);

    /// One `recvmsg`: the bytes read, the frame buffer, and the socket's drop count if the
    /// kernel attached one (`SO_RXQ_OVFL`: only once it is non-zero).
    pub struct Read {
        pub bytes: usize,
        pub frame: [u8; CAN_MTU],
        pub dropcount: Option<u32>,
    }

    pub fn recv(fd: RawFd) -> io::Result<Read> {
        let mut frame = Aligned([0u8; CAN_MTU]);
        // Room for a few control messages; SO_RXQ_OVFL's takes CMSG_SPACE(4) = 24 bytes.
        let mut control = Aligned([0u8; 128]);
        let mut iov = libc::iovec {
            iov_base: frame.0.as_mut_ptr().cast(),
            iov_len: CAN_MTU,
        };
        // SAFETY: `msghdr` is plain data, all-zero is an empty header; the pointers set below
        // stay valid for the call and the kernel writes at most the lengths given.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.0.as_mut_ptr().cast();
        msg.msg_controllen = control.0.len() as _;
        // SAFETY: as above.
        let n = unsafe { libc::recvmsg(fd, &mut msg, 0) };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        let mut dropcount = None;
        // SAFETY: CMSG_LEN is arithmetic only.
        let want = unsafe { libc::CMSG_LEN(4) } as usize;
        // SAFETY: the CMSG_* functions walk the control buffer the kernel filled, bounded by
        // `msg_controllen`; each header and its payload are read unaligned, after checking
        // the header's length covers the payload.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                let h: libc::cmsghdr = std::ptr::read_unaligned(c);
                if h.cmsg_level == libc::SOL_SOCKET
                    && h.cmsg_type == libc::SO_RXQ_OVFL
                    && h.cmsg_len as usize >= want
                {
                    dropcount = Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        Ok(Read {
            bytes: n as usize,
            frame: frame.0,
            dropcount,
        })
    }

    /// The socket's drop count now: `getsockopt(SOL_SOCKET, SO_MEMINFO)`, `SK_MEMINFO_DROPS`.
    pub fn meminfo_drops(fd: RawFd) -> Option<u32> {
        let mut info = [0u32; 16];
        let mut len = std::mem::size_of_val(&info) as libc::socklen_t;
        // SAFETY: the kernel writes at most `len` bytes into `info` and updates `len`.
        let r = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_MEMINFO,
                info.as_mut_ptr().cast(),
                &mut len,
            )
        };
        let k = libc::SK_MEMINFO_DROPS as usize;
        (r == 0 && len as usize >= (k + 1) * 4).then(|| info[k])
    }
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

/// The receive socket, read with `recvmsg` for the kernel's drop count.
#[cfg(target_os = "linux")]
struct CanRx {
    socket: Arc<socketcan::CanSocket>,
    /// Drops so far, from the control messages (the kernel's count is a wrapping u32).
    dropped: u64,
    last_count: u32,
}

#[cfg(target_os = "linux")]
impl FrameSource for CanRx {
    fn read_frame(&mut self) -> io::Result<Option<RawFrame>> {
        use std::os::fd::AsRawFd;
        let read = kernel::recv(self.socket.as_raw_fd())?;
        if let Some(count) = read.dropcount {
            self.dropped += u64::from(count.wrapping_sub(self.last_count));
            self.last_count = count;
        }
        // Without CAN_RAW_FD_FRAMES the kernel delivers classic frames only, CAN_MTU bytes.
        if read.bytes != kernel::CAN_MTU {
            return Ok(None);
        }
        Ok(decode_can_frame(&read.frame))
    }

    fn kernel_dropped(&self) -> u64 {
        self.dropped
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
/// error (also if the thread ends any other way). Keeps `dropped` at the source's kernel drop
/// count.
fn receive_loop(
    interface: &str,
    mut source: impl FrameSource,
    queue: &RxQueue,
    dropped: &AtomicU64,
) {
    struct CloseOnDrop<'a>(&'a RxQueue);
    impl Drop for CloseOnDrop<'_> {
        fn drop(&mut self) {
            self.0.close("the receive thread ended");
        }
    }
    let _guard = CloseOnDrop(queue);
    loop {
        let read = source.read_frame();
        dropped.fetch_max(source.kernel_dropped(), Ordering::Relaxed);
        match read {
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
        use socketcan::{Socket, SocketOptions};
        use std::os::fd::AsRawFd;
        let rx = socketcan::CanSocket::open(interface).map_err(|e| no_socketcan(interface, &e))?;
        let tx = socketcan::CanSocket::open(interface).map_err(|e| no_socketcan(interface, &e))?;
        rx.set_read_timeout(Duration::from_millis(200))?;
        rx.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1)?;
        let rx = Arc::new(rx);
        let probe = Arc::clone(&rx);
        let source = CanRx {
            socket: rx,
            dropped: 0,
            last_count: 0,
        };
        let mut bus = Self::from_parts(interface, source, CanTx(tx))?;
        bus.probe = Some(Box::new(move || {
            kernel::meminfo_drops(probe.as_raw_fd()).map(u64::from)
        }));
        Ok(bus)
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
        let kernel_dropped = Arc::new(AtomicU64::new(0));
        let (q, d, name) = (
            Arc::clone(&queue),
            Arc::clone(&kernel_dropped),
            interface.to_string(),
        );
        std::thread::Builder::new()
            .name(format!("socketcan-{interface}"))
            .spawn(move || receive_loop(&name, source, &q, &d))?;
        Ok(Self {
            interface: interface.to_string(),
            tx: Box::new(sink),
            queue,
            kernel_dropped,
            probe: None,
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
            .map_err(|closed| BusError::Disconnected(closed.0))
    }

    fn rx_overflow(&self) -> u64 {
        self.queue.overflow()
    }

    /// The kernel's drop count on the receive socket: the highest of what the reads carried
    /// and, on a real socket, what `getsockopt(SO_MEMINFO)` says now (one system call).
    fn kernel_dropped(&self) -> u64 {
        if let Some(now) = self.probe.as_ref().and_then(|p| p()) {
            self.kernel_dropped.fetch_max(now, Ordering::Relaxed);
        }
        self.kernel_dropped.load(Ordering::Relaxed)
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

    /// `struct can_frame` bytes as the kernel writes them.
    fn kernel_frame(can_id: u32, len: u8, data: &[u8]) -> [u8; 16] {
        let mut b = [0u8; 16];
        b[..4].copy_from_slice(&can_id.to_ne_bytes());
        b[4] = len;
        b[8..8 + data.len()].copy_from_slice(data);
        b
    }

    #[test]
    fn decodes_the_kernels_can_frame() {
        use embedded_can::{ExtendedId, Frame, Id};
        let f = decode_can_frame(&kernel_frame(0x181, 3, &[1, 2, 3])).unwrap();
        assert_eq!(f, RawFrame::standard(0x181, &[1, 2, 3]).unwrap());
        let f = decode_can_frame(&kernel_frame(CAN_EFF_FLAG | 0x1234_5678, 1, &[9])).unwrap();
        assert_eq!(f.id(), Id::Extended(ExtendedId::new(0x1234_5678).unwrap()));
        assert_eq!(f.data(), &[9]);
        // A remote frame is passed on (the monitor counts it), not skipped.
        let f = decode_can_frame(&kernel_frame(CAN_RTR_FLAG | 0x185, 8, &[])).unwrap();
        assert!(f.is_remote_frame() && f.dlc() == 8);
        // An over-long length reads as 8; an error frame is none.
        assert_eq!(
            decode_can_frame(&kernel_frame(0x80, 15, &[7; 8]))
                .unwrap()
                .data(),
            &[7; 8]
        );
        assert!(decode_can_frame(&kernel_frame(CAN_ERR_FLAG | 0x4, 8, &[0; 8])).is_none());
        // Every byte pattern decodes without a panic.
        for id in [0u32, 0x7FF, 0x800, u32::MAX, 0x9FFF_FFFF, 0x5FFF_FFFF] {
            for len in [0u8, 8, 9, 255] {
                let _ = decode_can_frame(&kernel_frame(id, len, &[0xAA; 8]));
            }
        }
    }

    /// Frames, with the kernel drop count the source reports rising by one per read.
    struct Dropping {
        left: u32,
        reads: u64,
    }

    impl FrameSource for Dropping {
        fn read_frame(&mut self) -> io::Result<Option<RawFrame>> {
            if self.left == 0 {
                std::thread::sleep(Duration::from_millis(5));
                return Err(io::ErrorKind::WouldBlock.into());
            }
            self.left -= 1;
            self.reads += 1;
            Ok(RawFrame::standard(0x7F0, &[0]))
        }

        fn kernel_dropped(&self) -> u64 {
            self.reads
        }
    }

    #[test]
    fn reports_the_sources_kernel_drops() {
        let source = Dropping { left: 5, reads: 0 };
        let sent = Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut bus = SocketCanBus::from_parts("vcan9", source, Collect(sent)).unwrap();
        let mut got = 0;
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while got < 5 && std::time::Instant::now() < deadline {
            if bus.recv(Duration::from_millis(50)).unwrap().is_some() {
                got += 1;
            }
        }
        assert_eq!(got, 5);
        assert_eq!(bus.kernel_dropped(), 5);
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
