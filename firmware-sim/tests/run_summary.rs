//! The `firmware-sim run` binary over socketcand: the server's limits are flags, and its
//! counters are in the run summary.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::int8_blob;

#[test]
fn run_summary_counts_refused_clients_and_protocol_errors() {
    let blob = std::env::temp_dir().join(format!("fw-summary-{}.blob", std::process::id()));
    std::fs::write(&blob, int8_blob()).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(["run", "--blob"])
        .arg(&blob)
        .args([
            "--bus",
            "socketcand://127.0.0.1:0",
            "--json",
            "--max-clients",
            "1",
            "--idle-exit-ms",
            "300",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let listening: serde_json::Value = serde_json::from_str(&line).unwrap();
    let addr: std::net::SocketAddr = listening["addr"].as_str().unwrap().parse().unwrap();

    let mut client = TcpStream::connect_timeout(&addr, Duration::from_secs(2)).unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut buf = [0u8; 256];
    let mut read_until = |c: &mut TcpStream, want: &str| {
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut text = String::new();
        while !text.contains(want) && Instant::now() < deadline {
            if let Ok(n @ 1..) = c.read(&mut buf) {
                text.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
        assert!(text.contains(want), "{text:?}");
    };
    read_until(&mut client, "< hi >");
    client.write_all(b"< open vcan0 >").unwrap();
    read_until(&mut client, "< ok >");
    client.write_all(b"< rawmode >").unwrap();
    read_until(&mut client, "< ok >");
    // Over the cap of one: refused.
    let mut extra = TcpStream::connect_timeout(&addr, Duration::from_secs(2)).unwrap();
    extra
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    read_until(&mut extra, "< error too many clients");
    // A malformed frame, then a good one (which starts the idle-exit clock).
    client
        .write_all(b"< send 1zz 1 00 >< send 181 1 2a >")
        .unwrap();

    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("firmware-sim did not stop by itself");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let _ = std::fs::remove_file(&blob);
    let mut rest = String::new();
    out.read_to_string(&mut rest).unwrap();
    assert!(status.success(), "{rest}");
    let stopped: serde_json::Value = serde_json::from_str(rest.lines().last().unwrap()).unwrap();
    assert_eq!(stopped["event"], "stopped");
    let server = &stopped["server"];
    assert_eq!(server["refused"], 1, "{stopped}");
    assert_eq!(server["clients"], 1);
    assert_eq!(server["protocol_errors"], 1);
    assert_eq!(server["frames_in"], 1);
    assert_eq!(server["evicted"], 0);
    assert!(stopped["bus"]["dropped"].is_u64());
    assert!(server["client_drops"].is_u64());
}
