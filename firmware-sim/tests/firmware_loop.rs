//! The firmware loop end to end over the socketcand server (TCP, the Rust client), and under
//! link faults on the in-process bus.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use can_link::bus::Bus;
use can_link::hub::Hub;
use can_link::socketcand::client::SocketcandClient;
use can_link::socketcand::server::SocketcandServer;
use common::*;
use detector_core::can::{ids, Message, RawFrame};
use detector_core::RewardEncoder;
use embedded_can::Frame;
use firmware_sim::firmware::{run, settle, Firmware, FirmwareConfig, FirmwareCounters, RunLimits};

fn detector_frames(bus: &mut dyn Bus, want: usize, timeout: Duration) -> Vec<RawFrame> {
    let deadline = Instant::now() + timeout;
    let mut out = Vec::new();
    while out.len() < want && Instant::now() < deadline {
        if let Ok(Some(r)) = bus.recv(Duration::from_millis(20)) {
            if r.frame.standard_id() == Some(ids::DETECTOR_OUTPUT) {
                out.push(r.frame);
            }
        }
    }
    out
}

/// Runs the firmware on `port` until `stop`; returns its counters and link counters.
fn spawn_firmware<'s>(
    scope: &'s std::thread::Scope<'s, '_>,
    blob: &'s [u8],
    mut port: impl Bus + 's,
    stop: &'s AtomicBool,
) -> std::thread::ScopedJoinHandle<'s, (FirmwareCounters, detector_core::can::LinkCounters)> {
    scope.spawn(move || {
        let mut fw = Firmware::new(
            RewardEncoder::from_bytes(blob).expect("valid blob"),
            FirmwareConfig::default(),
        );
        run(&mut fw, &mut port, stop, RunLimits::default()).expect("loop runs");
        (fw.counters(), fw.link_counters())
    })
}

#[test]
fn socketcand_replay_matches_offline_detector_exactly() {
    let blob = int8_blob();
    let obs = episode(60, 0.3);
    let expected = offline_detector_frames(&blob, &obs, 250); // counters wrap past 255
    let hub = Hub::new();
    let server = SocketcandServer::start("127.0.0.1:0".parse().unwrap(), Arc::clone(&hub)).unwrap();
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let fw = spawn_firmware(s, &blob, hub.port(), &stop);
        let mut sensor = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
        let mut monitor = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
        for step in episode_frames(&obs, 250) {
            sensor.send_batch(&step).unwrap();
        }
        let got = detector_frames(&mut monitor, expected.len(), Duration::from_secs(20));
        stop.store(true, Ordering::Relaxed);
        let (counters, link) = fw.join().unwrap();
        assert_eq!(got.len(), expected.len(), "one detector frame per step");
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(
                g.data(),
                e.data(),
                "step {i}: firmware frame differs from detector-core offline"
            );
        }
        assert_eq!(counters.steps_complete, 60);
        assert_eq!(link.accepted, 360);
        // The monitor's own detector frames also pass the firmware's port: none here (no echo),
        // but the second client's presence must not disturb anything.
        assert_eq!(link.ignored, 0);
    });
    // Some states must have been exercised for the comparison to mean something.
    let states: std::collections::BTreeSet<u8> = expected
        .iter()
        .filter_map(|f| match Message::parse(ids::DETECTOR_OUTPUT, f.data()) {
            Ok(Message::DetectorOutput(o)) => Some(o.state as u8),
            _ => None,
        })
        .collect();
    assert!(
        states.len() >= 2,
        "synthetic episode exercises several states: {states:?}"
    );
}

#[test]
fn link_faults_keep_the_loop_running_and_every_frame_is_counted() {
    let blob = int8_blob();
    let obs = episode(200, 1.1);
    let hub = Hub::new();
    let stop = AtomicBool::new(false);
    let mut rng = Rng(7);
    let mut sent = 0u64;
    let steps = episode_frames(&obs, 0);
    std::thread::scope(|s| {
        let fw = spawn_firmware(s, &blob, hub.port(), &stop);
        let mut sensor = hub.port();
        let mut monitor = hub.port();
        // The monitor listens while the sensor sends, as a real one would.
        let monitor = s.spawn(move || detector_frames(&mut monitor, 200, Duration::from_secs(15)));
        for (t, mut frames) in steps.into_iter().enumerate() {
            // Reorder within the step.
            if rng.chance(0.3) {
                frames.reverse();
            }
            let mut wire = Vec::new();
            for f in frames {
                if rng.chance(0.10) {
                    continue; // dropped
                }
                wire.push(f);
                if rng.chance(0.05) {
                    wire.push(f); // duplicated
                }
                if rng.chance(0.05) {
                    // Corrupted: a truncated copy, or an id no node uses.
                    let bad = if rng.chance(0.5) {
                        RawFrame::standard(
                            f.standard_id().unwrap_or(0),
                            &f.data()[..f.data().len() / 2],
                        )
                        .unwrap()
                    } else {
                        RawFrame::standard(0x3FF, f.data()).unwrap()
                    };
                    wire.push(bad);
                }
            }
            for f in &wire {
                sensor.send(f).unwrap();
            }
            sent += wire.len() as u64;
            // A real sensor sends at 20 Hz; pace a little so no queue overflows by design.
            if t % 5 == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        // Let the step timer close the last step.
        std::thread::sleep(Duration::from_millis(150));
        let reports = monitor.join().unwrap();
        stop.store(true, Ordering::Relaxed);
        let (counters, link) = fw.join().unwrap();
        assert_eq!(
            counters.frames_received, sent,
            "every frame on the wire reached the firmware"
        );
        assert_eq!(
            link.accounted(),
            sent,
            "and each landed in exactly one counter: {link:?}"
        );
        assert!(
            link.duplicate > 0 && link.malformed > 0 && link.unknown_id > 0 && link.early > 0,
            "{link:?}"
        );
        assert!(
            counters.steps_degraded > 0 && counters.steps_complete > 0,
            "{counters:?}"
        );
        assert_eq!(
            counters.steps_complete + counters.steps_degraded + u64::from(link.steps_lost),
            200,
            "every step is reported (complete or degraded) or counted lost"
        );
        assert_eq!(counters.rx_overflow, 0);
        assert_eq!(reports.len() as u64, counters.detector_frames_sent);
        for r in &reports {
            if let Ok(Message::DetectorOutput(o)) = Message::parse(ids::DETECTOR_OUTPUT, r.data()) {
                if o.missing != 0 {
                    assert_eq!(
                        o.state,
                        detector_core::DetectorState::Degraded,
                        "a step with missing frames is never normal"
                    );
                }
            }
        }
    });
}

#[test]
fn dropped_client_does_not_stop_the_server() {
    let hub = Hub::new();
    let server = SocketcandServer::start("127.0.0.1:0".parse().unwrap(), Arc::clone(&hub)).unwrap();
    {
        let mut c = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
        c.send(&RawFrame::standard(0x181, &[0; 8]).unwrap())
            .unwrap();
    } // dropped mid-session
      // A raw client that sends garbage and hangs up before the handshake ends.
    {
        use std::io::Write;
        let mut raw = std::net::TcpStream::connect(server.local_addr()).unwrap();
        let _ = raw.write_all(b"garbage < open >< send zz >");
    }
    let mut listener = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let mut c2 = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let f = RawFrame::standard(0x185, &[1, 2, 3, 4, 5, 6, 7, 1]).unwrap();
    c2.send(&f).unwrap();
    let got = listener
        .recv(Duration::from_secs(5))
        .unwrap()
        .expect("frame relayed");
    assert_eq!(got.frame, f);
    assert!(server.counters().protocol_errors.load(Ordering::Relaxed) >= 1);
}

/// Frames still queued when the loop stops are counted by `settle`, not lost from the summary:
/// sent = processed (link counters) + rx_overflow + rx_unread_at_stop.
#[test]
fn settle_counts_the_frames_left_unread_at_the_stop() {
    let blob = int8_blob();
    let hub = Hub::new();
    let mut port = hub.port();
    let mut sensor = hub.port();
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(&blob).unwrap(),
        FirmwareConfig::default(),
    );
    let unknown = RawFrame::standard(0x7F0, &[1]).unwrap();
    for _ in 0..5 {
        sensor.send(&unknown).unwrap();
    }
    run(
        &mut fw,
        &mut port,
        &AtomicBool::new(false),
        RunLimits {
            max_steps: None,
            idle_exit: Some(Duration::from_millis(1)),
        },
    )
    .unwrap();
    let processed = fw.link_counters().accounted();
    // Stopped before reading anything: all of them are left.
    for _ in 0..7 {
        sensor.send(&unknown).unwrap();
    }
    let stop = AtomicBool::new(true);
    run(&mut fw, &mut port, &stop, RunLimits::default()).unwrap();
    let n = settle(
        &mut fw,
        &mut port,
        Duration::from_millis(20),
        Duration::from_secs(5),
    );
    assert_eq!(n, 7);
    let c = fw.counters();
    assert_eq!(c.rx_unread_at_stop, 7);
    assert_eq!(
        c.kernel_dropped, 0,
        "no kernel socket on the in-process bus"
    );
    assert_eq!(processed + c.rx_overflow + c.rx_unread_at_stop, 12);
    assert_eq!(fw.link_counters().unknown_id, 5);
}
