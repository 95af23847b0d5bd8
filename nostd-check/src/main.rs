//! A bare-metal-shaped program over detector-core: load a blob, feed CAN frames to the
//! `Monitor` (assembler, detector, step and silence timers, alarm-reset policy) on a millisecond
//! tick, emit the detector frames. It only has to build and link; see Cargo.toml.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use detector_core::can::{ImuRepr, Message, RawFrame, StepMarkerRepr, TargetRepr};
use detector_core::{AlarmReset, Monitor, MonitorConfig, RewardEncoder};

static BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.blob"));

#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    loop {}
}

/// Reads a byte the optimiser cannot predict, so nothing below is constant-folded away.
fn opaque(i: usize) -> u8 {
    // SAFETY-free: `black_box` keeps the value opaque to the optimiser.
    core::hint::black_box(BLOB.get(i).copied().unwrap_or(0))
}

fn run() -> u8 {
    let Ok(encoder) = RewardEncoder::from_bytes(core::hint::black_box(BLOB)) else { return 1 };
    let config = MonitorConfig { alarm_reset: AlarmReset::Latched, ..MonitorConfig::DEFAULT };
    let mut monitor = Monitor::new(encoder, config);
    let mut sent = 0u8;
    let mut emit = |out: detector_core::can::MonitorOutput| {
        let mut data = [0u8; 8];
        let _ = out.message().emit(&mut data);
        sent = sent.wrapping_add(core::hint::black_box(data[0]));
    };
    // The millisecond tick a SysTick handler would keep.
    let mut now_ms = u32::from(opaque(7));
    for counter in 0..8u8 {
        let mut frames = [Message::StepMarker(StepMarkerRepr { counter, episode_start: counter == 0 }); 6];
        for node in 0..4u8 {
            let p = f32::from(opaque(usize::from(node))) / 255.0;
            frames[1 + usize::from(node)] =
                Message::Imu { node, repr: ImuRepr { counter, position: [p, -p, 1.0], angular_velocity: p } };
        }
        frames[5] = Message::Target(TargetRepr { counter, relative_position: [0.1, 0.0, 0.0], tracked: true });
        for m in frames {
            let Some(frame) = m.to_frame::<RawFrame>() else { continue };
            if let Some(out) = monitor.push(&frame, now_ms) {
                emit(out);
            }
        }
        now_ms = now_ms.wrapping_add(50);
        if let Some(out) = monitor.tick(now_ms) {
            emit(out);
        }
    }
    // The sensor falls silent: the monitor keeps reporting (degraded).
    for _ in 0..4 {
        now_ms = now_ms.wrapping_add(250);
        if let Some(out) = monitor.tick(now_ms) {
            emit(out);
        }
    }
    let mut status = [0u8; 8];
    let _ = Message::Status(monitor.status()).emit(&mut status);
    sent.wrapping_add(status[2])
}

#[no_mangle]
pub extern "C" fn _start() -> ! {
    core::hint::black_box(run());
    loop {}
}
