//! A socketcand-protocol server over a [`Hub`]: each TCP client that completes the handshake
//! (`< hi >`, `< open BUS >`, `< rawmode >`) becomes a port of the hub, so clients see each
//! other's frames and the firmware's, as on one vcan bus.
//!
//! Per client, a reader thread parses its messages and a writer thread drains a bounded queue
//! to its socket: a slow or stalled client loses its own frames (counted), never the bus's.
//! A client that disconnects, or sends garbage, is dropped or answered with `< error … >`;
//! the server and the other clients carry on.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread;
use std::time::Duration;

use super::protocol::{format_frame, parse_client_message, ClientMessage, Tokenizer};
use crate::hub::{Hub, PortSink};
use crate::rx_queue::Received;

/// Frames queued per client before that client starts losing frames.
pub const CLIENT_QUEUE: usize = 8192;

/// Quiet time between the `< ok >` of raw mode and the first frame.
const HANDSHAKE_GAP: Duration = Duration::from_millis(20);

/// Server-wide counters.
#[derive(Debug, Default)]
pub struct ServerCounters {
    /// Clients accepted.
    pub clients: AtomicU64,
    /// Frames received from clients.
    pub frames_in: AtomicU64,
    /// Messages that broke the protocol (answered with `< error >`).
    pub protocol_errors: AtomicU64,
    /// Frames a slow client lost because its queue was full.
    pub client_drops: AtomicU64,
}

/// A running server; stops accepting when dropped or [`SocketcandServer::shutdown`].
pub struct SocketcandServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    counters: Arc<ServerCounters>,
}

struct ClientSink {
    tx: SyncSender<Received>,
    counters: Arc<ServerCounters>,
}

impl PortSink for ClientSink {
    fn deliver(&self, item: &Received) -> bool {
        match self.tx.try_send(*item) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.counters.client_drops.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
}

impl SocketcandServer {
    /// Binds `addr` (port 0 picks a free one) and serves clients onto `hub` in the background.
    pub fn start(addr: SocketAddr, hub: Arc<Hub>) -> io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(ServerCounters::default());
        let (stop2, counters2) = (Arc::clone(&stop), Arc::clone(&counters));
        thread::Builder::new()
            .name("socketcand-accept".into())
            .spawn(move || {
                while !stop2.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((stream, peer)) => {
                            counters2.clients.fetch_add(1, Ordering::Relaxed);
                            let (hub, counters, stop) =
                                (Arc::clone(&hub), Arc::clone(&counters2), Arc::clone(&stop2));
                            let spawned = thread::Builder::new()
                                .name(format!("socketcand-{peer}"))
                                .spawn(move || serve_client(stream, hub, counters, stop));
                            if let Err(e) = spawned {
                                eprintln!("socketcand: cannot serve {peer}: {e}");
                            }
                        }
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                            thread::sleep(Duration::from_millis(5))
                        }
                        Err(e) => {
                            eprintln!("socketcand: accept failed: {e}");
                            thread::sleep(Duration::from_millis(50));
                        }
                    }
                }
            })?;
        Ok(Self {
            addr,
            stop,
            counters,
        })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The server's counters.
    pub fn counters(&self) -> &ServerCounters {
        &self.counters
    }

    /// Stops accepting and ends every client session.
    pub fn shutdown(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Drop for SocketcandServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn send_text(stream: &mut TcpStream, text: &str) -> io::Result<()> {
    stream.write_all(text.as_bytes())
}

fn serve_client(
    mut stream: TcpStream,
    hub: Arc<Hub>,
    counters: Arc<ServerCounters>,
    stop: Arc<AtomicBool>,
) {
    let _ = stream.set_nodelay(true);
    // A read timeout lets the session notice a shutdown.
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    if send_text(&mut stream, "< hi >").is_err() {
        return;
    }
    let mut tokens = Tokenizer::new();
    let mut opened = false;
    let mut port = None;
    let mut buf = [0u8; 16 * 1024];
    'session: while !stop.load(Ordering::Relaxed) {
        let n = match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(_) => break,
        };
        tokens.push(&buf[..n]);
        while let Some(token) = tokens.next_token() {
            let reply = match (parse_client_message(&token), port.is_some()) {
                (Ok(ClientMessage::Send(frame)), true) => {
                    counters.frames_in.fetch_add(1, Ordering::Relaxed);
                    if let Some(id) = port {
                        hub.broadcast(id, frame);
                    }
                    None
                }
                (Ok(ClientMessage::Open(_)), false) if !opened => {
                    opened = true;
                    Some("< ok >".to_string())
                }
                (Ok(ClientMessage::RawMode), false) if opened => {
                    // Join the bus before answering, so a client that starts listening the
                    // moment it reads `< ok >` misses nothing; frames wait in its queue.
                    match start_writer(&stream, &hub, &counters) {
                        Ok(id) => port = Some(id),
                        Err(_) => break 'session,
                    }
                    if send_text(&mut stream, "< ok >").is_err() {
                        break 'session;
                    }
                    None
                }
                (Ok(ClientMessage::Echo), _) => Some("< echo >".to_string()),
                (Ok(ClientMessage::Unsupported(cmd)), _) => {
                    counters.protocol_errors.fetch_add(1, Ordering::Relaxed);
                    Some(format!("< error {cmd} is not supported (raw mode only) >"))
                }
                (Ok(other), _) => {
                    counters.protocol_errors.fetch_add(1, Ordering::Relaxed);
                    Some(format!("< error unexpected {other:?} in this state >"))
                }
                (Err(e), _) => {
                    counters.protocol_errors.fetch_add(1, Ordering::Relaxed);
                    Some(format!("< error {} >", e.0.replace(['<', '>'], "")))
                }
            };
            if let Some(text) = reply {
                // After rawmode the writer thread owns the outgoing stream; errors are sent
                // only during the handshake, where they cannot interleave with frames.
                if port.is_none() && send_text(&mut stream, &text).is_err() {
                    break 'session;
                }
            }
        }
    }
    if let Some(id) = port {
        hub.detach(id);
    }
}

/// Attaches the client to the hub with its own writer thread; returns its port id.
fn start_writer(
    stream: &TcpStream,
    hub: &Arc<Hub>,
    counters: &Arc<ServerCounters>,
) -> io::Result<u64> {
    let writer = stream.try_clone()?;
    let (tx, rx) = mpsc::sync_channel(CLIENT_QUEUE);
    let id = hub.attach(Arc::new(ClientSink {
        tx,
        counters: Arc::clone(counters),
    }));
    let hub2 = Arc::clone(hub);
    thread::Builder::new()
        .name("socketcand-writer".into())
        .spawn(move || {
            write_frames(writer, rx);
            hub2.detach(id);
        })?;
    Ok(id)
}

/// Drains the client's queue to its socket, batching whatever is queued into one write.
fn write_frames(mut stream: TcpStream, rx: Receiver<Received>) {
    // python-can reads each handshake reply with one recv and compares it exactly: let the
    // `< ok >` go out alone before the first frame.
    thread::sleep(HANDSHAKE_GAP);
    let mut text = String::with_capacity(64 * 1024);
    while let Ok(first) = rx.recv() {
        text.clear();
        format_frame(&first.frame, first.timestamp_us, &mut text);
        while text.len() < 60 * 1024 {
            match rx.try_recv() {
                Ok(r) => format_frame(&r.frame, r.timestamp_us, &mut text),
                Err(_) => break,
            }
        }
        if stream.write_all(text.as_bytes()).is_err() {
            return;
        }
    }
}
