//! A socketcand-protocol server over a [`Hub`]: each TCP client that completes the handshake
//! (`< hi >`, `< open BUS >`, `< rawmode >`) becomes a port of the hub, so clients see each
//! other's frames and the firmware's, as on one vcan bus.
//!
//! Per client, a reader thread parses its messages and a writer thread drains a bounded queue
//! to its socket: a slow client loses its own frames (counted), never the bus's. A client that
//! disconnects, or sends garbage, is dropped or answered with `< error … >`; the server and the
//! other clients carry on. The limits, all in [`ServerConfig`]:
//!
//! - at most [`ServerConfig::max_clients`] sessions; one more is told `< error … >` and closed;
//! - a client has [`ServerConfig::handshake_timeout`] to reach raw mode;
//! - a raw client with no traffic either way for [`ServerConfig::idle_timeout`] is closed (on a
//!   live bus the firmware's status frame is traffic: this only ends dead, quiet connections);
//! - a client that stops reading is evicted once one socket write makes no progress for
//!   [`ServerConfig::write_timeout`].
//!
//! Every session's socket is shut down when it ends (either thread) and on
//! [`SocketcandServer::shutdown`], so the peer sees the end at once.

use std::collections::HashMap;
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::protocol::{format_frame, parse_client_message, ClientMessage, Tokenizer};
use crate::hub::{Hub, PortId, PortSink};
use crate::rx_queue::Received;

/// Frames queued per client before that client starts losing frames.
pub const CLIENT_QUEUE: usize = 8192;

/// Quiet time between the `< ok >` of raw mode and the first frame.
const HANDSHAKE_GAP: Duration = Duration::from_millis(20);

/// The server's limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerConfig {
    /// Sessions served at once; a client beyond this is refused with `< error … >`.
    pub max_clients: usize,
    /// Time from connect to the `< ok >` of raw mode.
    pub handshake_timeout: Duration,
    /// A raw-mode client with nothing read from or written to it this long is closed;
    /// `None`: never.
    pub idle_timeout: Option<Duration>,
    /// A socket write that makes no progress this long evicts the client.
    pub write_timeout: Duration,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            max_clients: 16,
            handshake_timeout: Duration::from_secs(10),
            idle_timeout: Some(Duration::from_secs(300)),
            write_timeout: Duration::from_secs(5),
        }
    }
}

/// Server-wide counters.
#[derive(Debug, Default)]
pub struct ServerCounters {
    /// Clients accepted (served, not refused).
    pub clients: AtomicU64,
    /// Frames received from clients.
    pub frames_in: AtomicU64,
    /// Messages that broke the protocol (answered with `< error >`).
    pub protocol_errors: AtomicU64,
    /// Frames a slow client lost because its queue was full.
    pub client_drops: AtomicU64,
    /// Connections refused because [`ServerConfig::max_clients`] were being served.
    pub refused: AtomicU64,
    /// Clients evicted because a write to them stalled for [`ServerConfig::write_timeout`].
    pub evicted: AtomicU64,
    /// Clients closed for not finishing the handshake in time.
    pub handshake_timeouts: AtomicU64,
    /// Raw clients closed after [`ServerConfig::idle_timeout`] without traffic.
    pub idle_timeouts: AtomicU64,
}

/// A copy of the [`ServerCounters`], for summaries.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct ServerStats {
    /// Clients accepted (served, not refused).
    pub clients: u64,
    /// Frames received from clients.
    pub frames_in: u64,
    /// Messages that broke the protocol.
    pub protocol_errors: u64,
    /// Frames slow clients lost.
    pub client_drops: u64,
    /// Connections refused over the cap.
    pub refused: u64,
    /// Clients evicted for stalled writes.
    pub evicted: u64,
    /// Clients closed for a handshake timeout.
    pub handshake_timeouts: u64,
    /// Raw clients closed for an idle timeout.
    pub idle_timeouts: u64,
}

impl ServerCounters {
    /// The counters now.
    pub fn snapshot(&self) -> ServerStats {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        ServerStats {
            clients: get(&self.clients),
            frames_in: get(&self.frames_in),
            protocol_errors: get(&self.protocol_errors),
            client_drops: get(&self.client_drops),
            refused: get(&self.refused),
            evicted: get(&self.evicted),
            handshake_timeouts: get(&self.handshake_timeouts),
            idle_timeouts: get(&self.idle_timeouts),
        }
    }
}

/// The warning for a bind address other peers can reach, if it is one: the protocol has no
/// authentication, and any client that connects can put frames on the firmware's bus.
pub fn exposure_warning(addr: &SocketAddr) -> Option<String> {
    if addr.ip().is_loopback() {
        return None;
    }
    let reach = if addr.ip().is_unspecified() {
        "every network interface of this machine"
    } else {
        "the network"
    };
    Some(format!(
        "WARNING: socketcand server on {addr} is reachable from {reach}: the protocol has no \
         authentication, so anyone who can connect can read the bus and put frames on it. \
         Use 127.0.0.1 unless that is intended."
    ))
}

/// What the accept thread and every session share.
struct Shared {
    hub: Arc<Hub>,
    config: ServerConfig,
    counters: ServerCounters,
    stop: AtomicBool,
    /// A clone of each session's socket, to shut them all down on [`SocketcandServer::shutdown`].
    sessions: Mutex<HashMap<u64, TcpStream>>,
    next_session: AtomicU64,
    /// Sessions being served (for the cap).
    active: AtomicUsize,
    /// Time base of the sessions' activity stamps.
    epoch: Instant,
}

impl Shared {
    fn now_ms(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_millis()).unwrap_or(u64::MAX)
    }
}

/// A running server; stops accepting and closes every session when dropped or
/// [`SocketcandServer::shutdown`].
pub struct SocketcandServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    accept: Mutex<Option<JoinHandle<()>>>,
}

struct ClientSink {
    tx: SyncSender<Received>,
    shared: Arc<Shared>,
}

impl PortSink for ClientSink {
    fn deliver(&self, item: &Received) -> bool {
        match self.tx.try_send(*item) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.shared
                    .counters
                    .client_drops
                    .fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
}

impl SocketcandServer {
    /// Binds `addr` (port 0 picks a free one) and serves clients onto `hub` in the background,
    /// with the default [`ServerConfig`].
    pub fn start(addr: SocketAddr, hub: Arc<Hub>) -> io::Result<Self> {
        Self::start_with(addr, hub, ServerConfig::default())
    }

    /// Like [`SocketcandServer::start`], with `config`'s limits. Warns on stderr when `addr`
    /// is not a loopback address ([`exposure_warning`]).
    pub fn start_with(addr: SocketAddr, hub: Arc<Hub>, config: ServerConfig) -> io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        if let Some(w) = exposure_warning(&addr) {
            eprintln!("socketcand: {w}");
        }
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Shared {
            hub,
            config,
            counters: ServerCounters::default(),
            stop: AtomicBool::new(false),
            sessions: Mutex::new(HashMap::new()),
            next_session: AtomicU64::new(0),
            active: AtomicUsize::new(0),
            epoch: Instant::now(),
        });
        let sh = Arc::clone(&shared);
        let accept = thread::Builder::new()
            .name("socketcand-accept".into())
            .spawn(move || {
                while !sh.stop.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((stream, peer)) => accept_client(&sh, stream, peer),
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                            thread::sleep(Duration::from_millis(5))
                        }
                        Err(e) => {
                            eprintln!("socketcand: accept failed: {e}");
                            thread::sleep(Duration::from_millis(50));
                        }
                    }
                }
                // The listener closes here: no connection is accepted after a shutdown.
            })?;
        Ok(Self {
            addr,
            shared,
            accept: Mutex::new(Some(accept)),
        })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The server's counters.
    pub fn counters(&self) -> &ServerCounters {
        &self.shared.counters
    }

    /// The limits the server runs with.
    pub fn config(&self) -> &ServerConfig {
        &self.shared.config
    }

    /// Sessions being served now.
    pub fn active_clients(&self) -> usize {
        self.shared.active.load(Ordering::Relaxed)
    }

    /// Stops accepting (the listening socket is closed when this returns), shuts down every
    /// session's socket and waits briefly (≤ 1 s) for the sessions to end.
    pub fn shutdown(&self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        let accept = self.accept.lock().ok().and_then(|mut a| a.take());
        if let Some(handle) = accept {
            let _ = handle.join();
        }
        if let Ok(sessions) = self.shared.sessions.lock() {
            for stream in sessions.values() {
                let _ = stream.shutdown(Shutdown::Both);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(1);
        while self.shared.active.load(Ordering::Relaxed) > 0 && Instant::now() < deadline {
            thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for SocketcandServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Tells a client over the cap why it is refused, and closes it.
fn refuse(mut stream: TcpStream, max: usize) {
    let _ = stream.set_write_timeout(Some(Duration::from_millis(100)));
    let _ = stream.write_all(
        format!("< error too many clients: this server takes at most {max} >").as_bytes(),
    );
    let _ = stream.shutdown(Shutdown::Both);
}

fn accept_client(shared: &Arc<Shared>, stream: TcpStream, peer: SocketAddr) {
    // Accepted sockets inherit the listener's non-blocking flag on some systems (not Linux):
    // the sessions rely on blocking reads and writes with timeouts.
    if let Err(e) = stream.set_nonblocking(false) {
        eprintln!("socketcand: cannot serve {peer}: {e}");
        return;
    }
    let max = shared.config.max_clients;
    let admitted = shared
        .active
        .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
            (n < max).then_some(n + 1)
        })
        .is_ok();
    if !admitted {
        shared.counters.refused.fetch_add(1, Ordering::Relaxed);
        refuse(stream, max);
        return;
    }
    shared.counters.clients.fetch_add(1, Ordering::Relaxed);
    let key = shared.next_session.fetch_add(1, Ordering::Relaxed);
    // From here the guard undoes the admission however the session ends.
    let guard = SessionGuard {
        shared: Arc::clone(shared),
        key,
        stream: stream.try_clone().ok(),
    };
    let Some(registered) = guard.stream.as_ref().and_then(|s| s.try_clone().ok()) else {
        eprintln!("socketcand: cannot serve {peer}: socket clone failed");
        return;
    };
    if let Ok(mut sessions) = shared.sessions.lock() {
        sessions.insert(key, registered);
    }
    let sh = Arc::clone(shared);
    let spawned = thread::Builder::new()
        .name(format!("socketcand-{peer}"))
        .spawn(move || {
            let guard = guard;
            serve_client(stream, &sh, peer);
            drop(guard);
        });
    if let Err(e) = spawned {
        // The closure (and the guard in it) is dropped: the admission is undone.
        eprintln!("socketcand: cannot serve {peer}: {e}");
    }
}

/// Ends a session: shuts its socket down, unregisters it, frees its place under the cap.
struct SessionGuard {
    shared: Arc<Shared>,
    key: u64,
    stream: Option<TcpStream>,
}

impl Drop for SessionGuard {
    fn drop(&mut self) {
        if let Some(s) = &self.stream {
            let _ = s.shutdown(Shutdown::Both);
        }
        if let Ok(mut sessions) = self.shared.sessions.lock() {
            sessions.remove(&self.key);
        }
        self.shared.active.fetch_sub(1, Ordering::AcqRel);
    }
}

fn send_text(stream: &mut TcpStream, text: &str) -> io::Result<()> {
    stream.write_all(text.as_bytes())
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

/// How often a session wakes to check its deadlines and the stop flag.
fn poll_interval(config: &ServerConfig) -> Duration {
    let shortest = config.idle_timeout.map_or(config.handshake_timeout, |i| {
        i.min(config.handshake_timeout)
    });
    (shortest / 4).clamp(Duration::from_millis(5), Duration::from_millis(200))
}

fn serve_client(mut stream: TcpStream, shared: &Arc<Shared>, peer: SocketAddr) {
    let config = shared.config;
    let _ = stream.set_nodelay(true);
    // A read timeout lets the session notice a shutdown and its deadlines; a write timeout
    // (the socket's, so the writer thread's too) bounds how long a stalled client can block.
    let configured = stream
        .set_read_timeout(Some(poll_interval(&config)))
        .and_then(|()| {
            stream.set_write_timeout(Some(config.write_timeout.max(Duration::from_millis(1))))
        });
    if configured.is_err() || send_text(&mut stream, "< hi >").is_err() {
        return;
    }
    let started = Instant::now();
    let activity = Arc::new(AtomicU64::new(shared.now_ms()));
    let mut tokens = Tokenizer::new();
    let mut opened = false;
    let mut port: Option<PortId> = None;
    let mut buf = [0u8; 16 * 1024];
    let counters = &shared.counters;
    'session: while !shared.stop.load(Ordering::Relaxed) {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                activity.store(shared.now_ms(), Ordering::Relaxed);
                tokens.push(&buf[..n]);
            }
            Err(e) if is_timeout(&e) || e.kind() == io::ErrorKind::Interrupted => {}
            Err(_) => break,
        }
        while let Some(token) = tokens.next_token() {
            let reply = match (parse_client_message(&token), port.is_some()) {
                (Ok(ClientMessage::Send(frame)), true) => {
                    counters.frames_in.fetch_add(1, Ordering::Relaxed);
                    if let Some(id) = port {
                        shared.hub.broadcast(id, frame);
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
                    match start_writer(&stream, shared, peer, Arc::clone(&activity)) {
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
        if port.is_none() && started.elapsed() >= config.handshake_timeout {
            counters.handshake_timeouts.fetch_add(1, Ordering::Relaxed);
            let _ = send_text(
                &mut stream,
                &format!(
                    "< error handshake not completed within {} ms >",
                    config.handshake_timeout.as_millis()
                ),
            );
            break;
        }
        if let (Some(_), Some(idle)) = (port, config.idle_timeout) {
            let quiet = shared
                .now_ms()
                .saturating_sub(activity.load(Ordering::Relaxed));
            if u128::from(quiet) >= idle.as_millis() {
                counters.idle_timeouts.fetch_add(1, Ordering::Relaxed);
                break;
            }
        }
    }
    if let Some(id) = port {
        shared.hub.detach(id);
    }
    let _ = stream.shutdown(Shutdown::Both);
}

/// Attaches the client to the hub with its own writer thread; returns its port id.
fn start_writer(
    stream: &TcpStream,
    shared: &Arc<Shared>,
    peer: SocketAddr,
    activity: Arc<AtomicU64>,
) -> io::Result<PortId> {
    let writer = stream.try_clone()?;
    let (tx, rx) = mpsc::sync_channel(CLIENT_QUEUE);
    let id = shared.hub.attach(Arc::new(ClientSink {
        tx,
        shared: Arc::clone(shared),
    }));
    let sh = Arc::clone(shared);
    let spawned = thread::Builder::new()
        .name("socketcand-writer".into())
        .spawn(move || {
            if let Err(e) = write_frames(&writer, rx, &sh, &activity) {
                if is_timeout(&e) {
                    sh.counters.evicted.fetch_add(1, Ordering::Relaxed);
                    eprintln!(
                        "socketcand: evicted {peer}: a write made no progress for {} ms",
                        sh.config.write_timeout.as_millis()
                    );
                }
            }
            sh.hub.detach(id);
            // Ends the reader too: the session is over.
            let _ = writer.shutdown(Shutdown::Both);
        });
    if let Err(e) = spawned {
        shared.hub.detach(id);
        return Err(e);
    }
    Ok(id)
}

/// Drains the client's queue to its socket, batching whatever is queued into one write, until
/// the port is detached (`Ok`) or a write fails (its error; a timeout means the client stalled).
fn write_frames(
    mut stream: &TcpStream,
    rx: Receiver<Received>,
    shared: &Shared,
    activity: &AtomicU64,
) -> io::Result<()> {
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
        stream.write_all(text.as_bytes())?;
        activity.store(shared.now_ms(), Ordering::Relaxed);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warns_on_every_non_loopback_bind_address() {
        let addr = |s: &str| s.parse::<SocketAddr>().unwrap();
        assert_eq!(exposure_warning(&addr("127.0.0.1:29536")), None);
        assert_eq!(exposure_warning(&addr("127.8.9.10:1")), None);
        assert_eq!(exposure_warning(&addr("[::1]:29536")), None);
        let any = exposure_warning(&addr("0.0.0.0:29536")).unwrap();
        assert!(any.starts_with("WARNING") && any.contains("every network interface"));
        assert!(exposure_warning(&addr("[::]:1")).is_some());
        let lan = exposure_warning(&addr("192.168.1.20:29536")).unwrap();
        assert!(lan.contains("192.168.1.20:29536") && lan.contains("no authentication"));
    }

    #[test]
    fn sessions_wake_often_enough_for_their_deadlines() {
        let short = ServerConfig {
            handshake_timeout: Duration::from_millis(100),
            ..ServerConfig::default()
        };
        assert_eq!(poll_interval(&short), Duration::from_millis(25));
        assert_eq!(
            poll_interval(&ServerConfig::default()),
            Duration::from_millis(200)
        );
        let zero = ServerConfig {
            idle_timeout: Some(Duration::ZERO),
            ..ServerConfig::default()
        };
        assert_eq!(poll_interval(&zero), Duration::from_millis(5));
    }
}
