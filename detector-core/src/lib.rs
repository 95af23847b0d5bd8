//! `detector-core`: the part of the AVRIL fault monitor that ships to a microcontroller.
//!
//! `#![no_std]`, no heap, no panics on any input. It holds:
//! - [`blob`]: the versioned, CRC-checked model blob (postcard payload, weights borrowed in place);
//! - [`encoder`]: the reward encoder's forward pass in f32, int8 and int16x8 ([`kernels`],
//!   [`quant`]) over the state the blob's [`InputKind`] names (the observation, or the
//!   observation and its difference to the previous one);
//! - [`window`] and [`detector`]: R_AVRIL, the 3-step window of Eq. 6, the alarm state machine;
//! - [`can`]: the CAN frames of the sensor link, the per-step [`can::StepAssembler`] and the
//!   [`Monitor`] (assembler + detector + timers + alarm-reset policy, frames in, frames out);
//! - [`observation`]: the layout of the exogenous observation they carry.
//!
//! Memory is bounded by the constants of [`capacity`]. The `std` feature adds [`owned`]: host-side
//! model construction and int8 quantization for the trainer and the tests.
#![cfg_attr(not(test), no_std)]
// `unsafe` is forbidden except in the Cortex-M DSP kernels' inline assembly (`kernels::dsp`)
// and the x86-64 kernels' calls into SSE2 functions (`kernels::x86`).
#![cfg_attr(
    not(any(
        all(
            target_arch = "arm",
            any(target_feature = "dsp", feature = "cortex-m-dsp")
        ),
        all(target_arch = "x86_64", target_feature = "sse2")
    )),
    forbid(unsafe_code)
)]
#![cfg_attr(
    any(
        all(
            target_arch = "arm",
            any(target_feature = "dsp", feature = "cortex-m-dsp")
        ),
        all(target_arch = "x86_64", target_feature = "sse2")
    ),
    deny(unsafe_code)
)]

pub mod blob;
pub mod can;
pub mod capacity;
pub mod detector;
pub mod encoder;
pub mod int8_weights;
pub mod kernels;
pub mod observation;
#[cfg(feature = "std")]
pub mod owned;
pub mod quant;
pub mod window;

pub use blob::{InputKind, LoadError, ModelBlob};
pub use can::monitor::{AlarmReset, Monitor, MonitorConfig};
pub use detector::{DegradedReason, Detector, DetectorState, StepReport};
pub use encoder::{EncoderInput, Posterior, RewardEncoder};
pub use observation::{Observation, OBS_DIM};
