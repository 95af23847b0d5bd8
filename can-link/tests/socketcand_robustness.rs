//! The socketcand transport under hostile or broken peers: malformed server frames, oversize
//! tokens, a server that goes away, too many clients, silent, idle and stalled clients.
//! Everything on 127.0.0.1, every wait bounded.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use can_link::bus::Bus;
use can_link::hub::Hub;
use can_link::socketcand::client::SocketcandClient;
use can_link::socketcand::protocol::Tokenizer;
use can_link::socketcand::server::{ServerConfig, SocketcandServer};
use detector_core::can::RawFrame;
use embedded_can::Frame;

/// A raw TCP peer that speaks the handshake by hand.
struct RawClient {
    stream: TcpStream,
    tokens: Tokenizer,
}

impl RawClient {
    fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(2)).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        Self {
            stream,
            tokens: Tokenizer::new(),
        }
    }

    /// The next token, or `None` once the server closed the connection or `timeout` passed.
    fn token(&mut self, timeout: Duration) -> Option<String> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 4096];
        loop {
            if let Some(t) = self.tokens.next_token() {
                return Some(t);
            }
            if Instant::now() > deadline {
                return None;
            }
            match self.stream.read(&mut buf) {
                Ok(0) => return None,
                Ok(n) => self.tokens.push(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => return None,
            }
        }
    }

    fn handshake(&mut self) {
        assert_eq!(
            self.token(Duration::from_secs(2)).as_deref(),
            Some("< hi >")
        );
        self.stream.write_all(b"< open vcan0 >").unwrap();
        assert_eq!(
            self.token(Duration::from_secs(2)).as_deref(),
            Some("< ok >")
        );
        self.stream.write_all(b"< rawmode >").unwrap();
        assert_eq!(
            self.token(Duration::from_secs(2)).as_deref(),
            Some("< ok >")
        );
    }
}

/// A one-client fake socketcand server: the handshake, then `after` verbatim; it keeps the
/// connection open until the client hangs up (or 10 s).
fn fake_server(after: Vec<u8>, close_after: bool) -> (SocketAddr, std::thread::JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let t = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        let mut tokens = Tokenizer::new();
        let mut buf = [0u8; 1024];
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut next = |s: &mut TcpStream, tokens: &mut Tokenizer| -> Option<String> {
            while Instant::now() < deadline {
                if let Some(t) = tokens.next_token() {
                    return Some(t);
                }
                match s.read(&mut buf) {
                    Ok(0) => return None,
                    Ok(n) => tokens.push(&buf[..n]),
                    Err(_) => {}
                }
            }
            None
        };
        s.write_all(b"< hi >").unwrap();
        assert!(next(&mut s, &mut tokens).is_some_and(|t| t.contains("open")));
        s.write_all(b"< ok >").unwrap();
        assert!(next(&mut s, &mut tokens).is_some_and(|t| t.contains("rawmode")));
        s.write_all(b"< ok >").unwrap();
        std::thread::sleep(Duration::from_millis(30));
        s.write_all(&after).unwrap();
        if close_after {
            return;
        }
        while next(&mut s, &mut tokens).is_some() {}
    });
    (addr, t)
}

/// The first frame `bus` receives within `timeout`.
fn first_frame(bus: &mut dyn Bus, timeout: Duration) -> Option<RawFrame> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Ok(Some(r)) = bus.recv(Duration::from_millis(20)) {
            return Some(r.frame);
        }
    }
    None
}

#[test]
fn client_survives_malformed_server_frames() {
    // Non-ASCII hex (a panic on a str slice at a byte offset), an overflowing timestamp,
    // then a good frame, which must arrive.
    let wire = "< frame 123 1.000000 a\u{e9}b >< frame 124 18446744073709551615.999999 00 >\
                < frame 126 1.+5 00 >< frame 125 1.000000 0102 >";
    let (addr, server) = fake_server(wire.as_bytes().to_vec(), false);
    let mut client = SocketcandClient::connect(addr, "vcan0").unwrap();
    let got = first_frame(&mut client, Duration::from_secs(3)).expect("the good frame arrives");
    assert_eq!(got, RawFrame::standard(0x125, &[1, 2]).unwrap());
    drop(client);
    server.join().unwrap();
}

#[test]
fn client_sees_a_closed_bus_when_the_server_hangs_up() {
    let (addr, server) = fake_server(b"< frame 125 1.000000 0102 >".to_vec(), true);
    let mut client = SocketcandClient::connect(addr, "vcan0").unwrap();
    server.join().unwrap();
    // Frames already received are still delivered, then the bus reports it closed.
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut frames = 0;
    let err = loop {
        assert!(
            Instant::now() < deadline,
            "recv never reported the closed connection"
        );
        match client.recv(Duration::from_millis(20)) {
            Ok(Some(_)) => frames += 1,
            Ok(None) => {}
            Err(e) => break e,
        }
    };
    assert_eq!(frames, 1);
    assert!(err.to_string().contains("closed"), "{err}");
    let send = client.send(&RawFrame::standard(0x181, &[1]).unwrap());
    assert!(send.is_err(), "send on a dead connection fails");
}

#[test]
fn client_sees_a_closed_bus_when_the_server_shuts_down() {
    let hub = Hub::new();
    let server = SocketcandServer::start("127.0.0.1:0".parse().unwrap(), Arc::clone(&hub)).unwrap();
    let mut client = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    drop(server);
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        assert!(
            Instant::now() < deadline,
            "recv never reported the closed connection"
        );
        if let Err(e) = client.recv(Duration::from_millis(20)) {
            assert!(e.to_string().contains("closed"), "{e}");
            break;
        }
    }
}

#[test]
fn oversize_token_does_not_swallow_the_next_frame() {
    let hub = Hub::new();
    let server = SocketcandServer::start("127.0.0.1:0".parse().unwrap(), Arc::clone(&hub)).unwrap();
    let mut port = hub.port();
    let mut raw = RawClient::connect(server.local_addr());
    raw.handshake();
    let mut wire = b"< send 181 ".to_vec();
    wire.extend(std::iter::repeat_n(b'a', 300));
    wire.extend_from_slice(b"< send 182 1 2a >");
    raw.stream.write_all(&wire).unwrap();
    let got = first_frame(&mut port, Duration::from_secs(3)).expect("the valid frame is parsed");
    assert_eq!(got.standard_id(), Some(0x182));
    assert_eq!(got.data(), &[0x2A]);
}

fn server_with(config: ServerConfig) -> (Arc<Hub>, SocketcandServer) {
    let hub = Hub::new();
    let server =
        SocketcandServer::start_with("127.0.0.1:0".parse().unwrap(), Arc::clone(&hub), config)
            .unwrap();
    (hub, server)
}

/// Waits up to `timeout` for `cond`.
fn eventually(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    cond()
}

/// Receives on `bus` until it reports an error (the connection closed), or `timeout`.
fn closed_within(bus: &mut dyn Bus, timeout: Duration) -> Option<String> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Err(e) = bus.recv(Duration::from_millis(20)) {
            return Some(e.to_string());
        }
    }
    None
}

#[test]
fn connections_over_the_cap_are_refused_with_an_error() {
    let (_hub, server) = server_with(ServerConfig {
        max_clients: 2,
        ..ServerConfig::default()
    });
    let a = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let _b = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let mut extra = RawClient::connect(server.local_addr());
    let refusal = extra.token(Duration::from_secs(2)).unwrap_or_default();
    assert!(refusal.starts_with("< error too many clients"), "{refusal}");
    assert_eq!(extra.token(Duration::from_secs(2)), None, "then closed");
    match SocketcandClient::connect(server.local_addr(), "vcan0") {
        Err(e) => assert!(e.to_string().contains("too many clients"), "{e}"),
        Ok(_) => panic!("a third client was served"),
    }
    assert_eq!(server.counters().refused.load(Ordering::Relaxed), 2);
    assert_eq!(server.counters().clients.load(Ordering::Relaxed), 2);
    // A place frees when a client leaves.
    drop(a);
    assert!(eventually(Duration::from_secs(3), || server
        .active_clients()
        == 1));
    SocketcandClient::connect(server.local_addr(), "vcan0").expect("served again");
}

#[test]
fn a_client_that_does_not_finish_the_handshake_is_closed() {
    let (hub, server) = server_with(ServerConfig {
        handshake_timeout: Duration::from_millis(200),
        ..ServerConfig::default()
    });
    // Silent after the greeting, and stuck after `open`.
    let mut silent = RawClient::connect(server.local_addr());
    assert_eq!(
        silent.token(Duration::from_secs(2)).as_deref(),
        Some("< hi >")
    );
    let mut half = RawClient::connect(server.local_addr());
    assert_eq!(
        half.token(Duration::from_secs(2)).as_deref(),
        Some("< hi >")
    );
    half.stream.write_all(b"< open vcan0 >").unwrap();
    assert_eq!(
        half.token(Duration::from_secs(2)).as_deref(),
        Some("< ok >")
    );
    // A client that completes it in time is unaffected by the deadline.
    let mut good = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    for raw in [&mut silent, &mut half] {
        let t = raw.token(Duration::from_secs(3)).unwrap_or_default();
        assert_eq!(t, "< error handshake not completed within 200 ms >");
        assert_eq!(raw.token(Duration::from_secs(2)), None, "then closed");
    }
    assert_eq!(
        server.counters().handshake_timeouts.load(Ordering::Relaxed),
        2
    );
    std::thread::sleep(Duration::from_millis(250));
    let mut port = hub.port();
    good.send(&RawFrame::standard(0x181, &[7]).unwrap())
        .unwrap();
    assert!(first_frame(&mut port, Duration::from_secs(3)).is_some());
}

#[test]
fn an_idle_raw_client_is_closed_and_traffic_keeps_one_open() {
    let (hub, server) = server_with(ServerConfig {
        idle_timeout: Some(Duration::from_millis(300)),
        ..ServerConfig::default()
    });
    let mut quiet = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let e = closed_within(&mut quiet, Duration::from_secs(5)).expect("closed when idle");
    assert!(e.contains("closed"), "{e}");
    assert_eq!(server.counters().idle_timeouts.load(Ordering::Relaxed), 1);
    // A listener that is sent frames is not idle, though it never sends.
    let mut listener = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let mut port = hub.port();
    let mut frames = 0;
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(900) {
        port.send(&RawFrame::standard(0x100, &[1]).unwrap())
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
        while let Ok(Some(_)) = listener.recv(Duration::ZERO) {
            frames += 1;
        }
    }
    assert!(listener.recv(Duration::ZERO).is_ok(), "still open");
    assert!(frames >= 10, "{frames}");
    assert_eq!(server.counters().idle_timeouts.load(Ordering::Relaxed), 1);
}

#[test]
fn a_client_that_stops_reading_is_evicted() {
    let (hub, server) = server_with(ServerConfig {
        write_timeout: Duration::from_millis(200),
        idle_timeout: None,
        ..ServerConfig::default()
    });
    let mut stalled = RawClient::connect(server.local_addr());
    stalled.handshake();
    let mut healthy = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let mut port = hub.port();
    assert!(eventually(Duration::from_secs(3), || hub.port_count() == 3));
    // Flood until the stalled client's socket buffers are full and a write times out.
    let f = RawFrame::standard(0x123, &[0xAA; 8]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while server.counters().evicted.load(Ordering::Relaxed) == 0 {
        assert!(
            Instant::now() < deadline,
            "the stalled client was never evicted"
        );
        for _ in 0..500 {
            port.send(&f).unwrap();
        }
        std::thread::sleep(Duration::from_millis(1));
        while let Ok(Some(_)) = healthy.recv(Duration::ZERO) {}
    }
    assert_eq!(server.counters().evicted.load(Ordering::Relaxed), 1);
    assert!(eventually(Duration::from_secs(3), || hub.port_count() == 2));
    // The evicted client's socket is closed: its backlog, then end of stream.
    let mut buf = vec![0u8; 1 << 16];
    let eof = eventually(Duration::from_secs(10), || {
        matches!(stalled.stream.read(&mut buf), Ok(0) | Err(_))
            && matches!(stalled.stream.read(&mut buf), Ok(0))
    });
    assert!(eof, "the evicted socket is closed");
    // The healthy client is still served. It read nothing while the eviction was awaited, so
    // its bounded queue may still be full of the flood, and a full queue drops what comes (by
    // design): the marker is offered again until one gets through.
    let marker = RawFrame::standard(0x7FF, &[1]).unwrap();
    let found = eventually(Duration::from_secs(5), || {
        port.send(&marker).unwrap();
        let until = Instant::now() + Duration::from_millis(20);
        while Instant::now() < until {
            match healthy.recv(Duration::from_millis(5)) {
                Ok(Some(r)) if r.frame == marker => return true,
                Ok(_) => {}
                Err(_) => return false,
            }
        }
        false
    });
    assert!(found, "the healthy client still gets frames");
}

#[test]
fn shutdown_closes_every_session_and_the_listener() {
    let (hub, server) = server_with(ServerConfig::default());
    let addr = server.local_addr();
    let mut raw = RawClient::connect(addr);
    raw.handshake();
    let mut greeted = RawClient::connect(addr);
    assert_eq!(
        greeted.token(Duration::from_secs(2)).as_deref(),
        Some("< hi >")
    );
    assert!(eventually(Duration::from_secs(3), || server
        .active_clients()
        == 2));
    server.shutdown();
    assert_eq!(
        server.active_clients(),
        0,
        "sessions ended before shutdown returned"
    );
    assert_eq!(hub.port_count(), 0, "raw client detached");
    for c in [&mut raw, &mut greeted] {
        assert_eq!(c.token(Duration::from_secs(2)), None, "socket closed");
    }
    assert!(
        TcpStream::connect_timeout(&addr, Duration::from_secs(1)).is_err(),
        "nothing listens after shutdown"
    );
}
