//! A bare-metal-shaped program over detector-core: load a blob, assemble a step from CAN frames,
//! run the detector, emit the detector frame. It only has to build and link; see Cargo.toml.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use detector_core::can::{DetectorOutputRepr, ImuRepr, Message, RawFrame, StepAssembler, StepMarkerRepr, TargetRepr};
use detector_core::{Detector, RewardEncoder};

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
    let mut detector = Detector::new(encoder);
    let mut assembler = StepAssembler::new();
    let mut sent = 0u8;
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
            let Some(step) = assembler.push(&frame) else { continue };
            if step.episode_start {
                detector.reset();
            }
            let report = detector.step(step.observation.as_ref().map(|o| &o[..]));
            let out = Message::DetectorOutput(DetectorOutputRepr {
                counter: step.counter,
                reward: report.reward,
                window_mean: report.window_mean,
                state: report.state,
                alarm_latched: report.alarm_latched,
                missing: step.missing,
            });
            let mut data = [0u8; 8];
            let _ = out.emit(&mut data);
            sent = sent.wrapping_add(core::hint::black_box(data[0]));
        }
    }
    sent
}

#[no_mangle]
pub extern "C" fn _start() -> ! {
    core::hint::black_box(run());
    loop {}
}
