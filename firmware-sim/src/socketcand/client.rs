//! A socketcand client as a [`Bus`]: connects, does the handshake, then a reader thread fills
//! a bounded [`RxQueue`] while sends go straight to the socket.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream};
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

/// A connected client.
pub struct SocketcandClient {
    addr: SocketAddr,
    stream: TcpStream,
    queue: Arc<ClientQueue>,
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
            return if got == want {
                Ok(())
            } else {
                Err(BusError::Protocol(format!("expected {want:?}, got {t}")))
            };
        }
        if Instant::now() > deadline {
            return Err(BusError::Protocol(format!(
                "timed out waiting for {want:?}"
            )));
        }
        match stream.read(&mut buf) {
            Ok(0) => return Err(BusError::Closed),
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
        let queue = Arc::new(ClientQueue::new());
        let (reader, q) = (stream.try_clone()?, Arc::clone(&queue));
        thread::Builder::new()
            .name("socketcand-client".into())
            .spawn(move || read_frames(reader, tokens, q))?;
        Ok(Self {
            addr,
            stream,
            queue,
            out: String::with_capacity(64),
        })
    }

    /// Sends many frames in one write (for replay and benchmarks).
    pub fn send_batch(&mut self, frames: &[RawFrame]) -> Result<(), BusError> {
        self.out.clear();
        for f in frames {
            format_send(f, &mut self.out);
        }
        self.stream.write_all(self.out.as_bytes())?;
        Ok(())
    }
}

fn read_frames(mut stream: TcpStream, mut tokens: Tokenizer, queue: Arc<ClientQueue>) {
    let mut buf = [0u8; 16 * 1024];
    loop {
        while let Some(t) = tokens.next_token() {
            if let Ok(ServerMessage::Frame {
                frame,
                timestamp_us,
            }) = parse_server_message(&t)
            {
                queue.push(Received {
                    frame,
                    timestamp_us,
                });
            }
        }
        match stream.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => tokens.push(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(_) => return,
        }
    }
}

impl Bus for SocketcandClient {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.send_batch(std::slice::from_ref(frame))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        Ok(self.queue.pop(timeout))
    }

    fn rx_overflow(&self) -> u64 {
        self.queue.overflow()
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
