//! A receive path that dies ends the firmware loop with an error that names it, instead of a
//! loop that keeps sending status frames with no detector frames.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

mod common;

use can_link::bus::BusError;
use can_link::hub::Hub;
use can_link::socketcan_bus::{FrameSink, FrameSource, SocketCanBus};
use can_link::socketcand::client::SocketcandClient;
use can_link::socketcand::server::SocketcandServer;
use detector_core::can::RawFrame;
use detector_core::RewardEncoder;
use firmware_sim::firmware::{run, Firmware, FirmwareConfig, RunLimits};

/// Some frames, then a read error, as a CAN socket whose interface went down.
struct FailingSocket {
    left: u32,
}

impl FrameSource for FailingSocket {
    fn read_frame(&mut self) -> io::Result<Option<RawFrame>> {
        std::thread::sleep(Duration::from_millis(2));
        if self.left == 0 {
            return Err(io::Error::from_raw_os_error(100)); // ENETDOWN
        }
        self.left -= 1;
        Ok(RawFrame::standard(0x181, &[0; 8]))
    }
}

struct Discard;

impl FrameSink for Discard {
    fn write_frame(&mut self, _: &RawFrame) -> Result<(), BusError> {
        Ok(())
    }
}

/// Runs the firmware on `bus`; a watchdog stops it after 10 s so the test always ends.
fn run_bounded(bus: &mut dyn can_link::bus::Bus) -> Result<(), BusError> {
    let blob = common::int8_blob();
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(&blob).unwrap(),
        FirmwareConfig::default(),
    );
    let stop = Arc::new(AtomicBool::new(false));
    let watchdog = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let deadline = std::time::Instant::now() + Duration::from_secs(10);
            while !stop.load(Ordering::Relaxed) && std::time::Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            stop.store(true, Ordering::Relaxed);
        })
    };
    let result = run(&mut fw, bus, &stop, RunLimits::default());
    let stopped_by_watchdog = stop.swap(true, Ordering::Relaxed);
    watchdog.join().unwrap();
    assert!(!stopped_by_watchdog, "the loop ran on after its bus died");
    result
}

#[test]
fn a_socketcan_read_error_ends_the_run_with_that_error() {
    let mut bus = SocketCanBus::from_parts("vcan0", FailingSocket { left: 5 }, Discard).unwrap();
    let err = run_bounded(&mut bus).expect_err("the run ends with an error");
    let text = err.to_string();
    assert!(
        text.contains("SocketCAN vcan0") && text.contains("read failed"),
        "{text}"
    );
}

#[test]
fn a_socketcand_client_run_ends_when_the_server_goes_away() {
    let hub = Hub::new();
    let server = SocketcandServer::start("127.0.0.1:0".parse().unwrap(), Arc::clone(&hub)).unwrap();
    let mut bus = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    let stopper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(200));
        drop(server);
    });
    let err = run_bounded(&mut bus).expect_err("the run ends with an error");
    stopper.join().unwrap();
    assert!(err.to_string().contains("closed"), "{err}");
}
