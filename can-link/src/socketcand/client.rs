//! A socketcand client as a [`Bus`]: connects, does the handshake, then a reader thread fills
//! a bounded [`RxQueue`] while sends go straight to the socket.
//!
//! When the reader thread ends (the server hung up, a read failed) it closes the queue with the
//! reason: the frames already received are still delivered, then every `recv` and `send`
//! returns [`BusError::Disconnected`] naming it. Malformed server messages are counted and
//! skipped; none can end the reader.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use detector_core::can::RawFrame;

use super::protocol::{format_send, parse_server_message, ServerMessage, Tokenizer};
use crate::bus::{Bus, BusError};
use crate::rx_queue::{Received, RxQueue};

/// Frames a client buffers: a host tool reading a whole bus, not a microcontroller.
pub const CLIENT_RX_CAPACITY: usize = 8192;

type ClientQueue = RxQueue<CLIENT_RX_CAPACITY>;

/// What the reader thread shares with the client.
#[derive(Default)]
struct Shared {
    queue: ClientQueue,
    /// Server messages that broke the protocol (skipped).
    protocol_errors: AtomicU64,
}

/// A connected client.
pub struct SocketcandClient {
    addr: SocketAddr,
    stream: TcpStream,
    shared: Arc<Shared>,
    out: String,
}

fn expect(
    stream: &mut TcpStream,
    tokens: &mut Tokenizer,
    want: ServerMessage,
) -> Result<(), BusError> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut buf = [0u8; 256];
    loop {
        if let Some(t) = tokens.next_token() {
            let got = parse_server_message(&t).map_err(|e| BusError::Protocol(e.to_string()))?;
            return match got {
                got if got == want => Ok(()),
                ServerMessage::Error(why) => Err(BusError::Protocol(format!(
                    "the server refused (waiting for {want:?}): {why}"
                ))),
                _ => Err(BusError::Protocol(format!("expected {want:?}, got {t}"))),
            };
        }
        if Instant::now() > deadline {
            return Err(BusError::Protocol(format!(
                "timed out waiting for {want:?}"
            )));
        }
        match stream.read(&mut buf) {
            Ok(0) => {
                return Err(BusError::Disconnected(format!(
                    "the server hung up during the handshake (waiting for {want:?})"
                )))
            }
            Ok(n) => tokens.push(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) => {}
            Err(e) => return Err(e.into()),
        }
    }
}

impl SocketcandClient {
    /// Connects to `addr` and opens `channel` in raw mode.
    pub fn connect(addr: SocketAddr, channel: &str) -> Result<Self, BusError> {
        let mut stream = TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(Duration::from_millis(200)))?;
        let mut tokens = Tokenizer::new();
        expect(&mut stream, &mut tokens, ServerMessage::Hi)?;
        stream.write_all(format!("< open {channel} >").as_bytes())?;
        expect(&mut stream, &mut tokens, ServerMessage::Ok)?;
        stream.write_all(b"< rawmode >")?;
        expect(&mut stream, &mut tokens, ServerMessage::Ok)?;
        let shared = Arc::new(Shared::default());
        let (reader, sh) = (stream.try_clone()?, Arc::clone(&shared));
        thread::Builder::new()
            .name("socketcand-client".into())
            .spawn(move || {
                // Closes the queue however the reader ends, even by a panic.
                let guard = CloseOnDrop(Arc::clone(&sh), "the reader thread ended");
                let why = read_frames(reader, tokens, &sh);
                sh.queue.close(why);
                drop(guard);
            })?;
        Ok(Self {
            addr,
            stream,
            shared,
            out: String::with_capacity(64),
        })
    }

    /// Server messages that broke the protocol, skipped so far.
    pub fn protocol_errors(&self) -> u64 {
        self.shared.protocol_errors.load(Ordering::Relaxed)
    }

    /// `Err` once the reader thread has ended: the connection is gone.
    fn check_open(&self) -> Result<(), BusError> {
        match self.shared.queue.closed_reason() {
            Some(why) => Err(BusError::Disconnected(format!("{}: {why}", self.addr))),
            None => Ok(()),
        }
    }

    /// Sends many frames in one write (for replay and benchmarks).
    pub fn send_batch(&mut self, frames: &[RawFrame]) -> Result<(), BusError> {
        self.check_open()?;
        self.out.clear();
        for f in frames {
            format_send(f, &mut self.out);
        }
        self.stream.write_all(self.out.as_bytes())?;
        Ok(())
    }
}

struct CloseOnDrop(Arc<Shared>, &'static str);

impl Drop for CloseOnDrop {
    fn drop(&mut self) {
        // A no-op after the reader's own close (the first reason is kept).
        self.0.queue.close(self.1);
    }
}

/// Moves the server's frames into the queue until the connection ends; returns why it ended.
fn read_frames(mut stream: TcpStream, mut tokens: Tokenizer, shared: &Shared) -> String {
    let mut buf = [0u8; 16 * 1024];
    loop {
        while let Some(t) = tokens.next_token() {
            match parse_server_message(&t) {
                Ok(ServerMessage::Frame {
                    frame,
                    timestamp_us,
                }) => {
                    shared.queue.push(Received {
                        frame,
                        timestamp_us,
                    });
                }
                Ok(_) => {}
                Err(_) => {
                    shared.protocol_errors.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        match stream.read(&mut buf) {
            Ok(0) => return "the server closed the connection".to_string(),
            Ok(n) => tokens.push(&buf[..n]),
            Err(e) if crate::bus::is_transient(&e) => {}
            Err(e) => return format!("read failed, the reader thread stopped: {e}"),
        }
    }
}

impl Bus for SocketcandClient {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.send_batch(std::slice::from_ref(frame))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        self.shared
            .queue
            .pop_or_closed(timeout)
            .map_err(|why| BusError::Disconnected(format!("{}: {why}", self.addr)))
    }

    fn rx_overflow(&self) -> u64 {
        self.shared.queue.overflow()
    }

    fn describe(&self) -> String {
        format!("socketcand client of {}", self.addr)
    }
}

impl Drop for SocketcandClient {
    fn drop(&mut self) {
        let _ = self.stream.shutdown(std::net::Shutdown::Both);
    }
}
