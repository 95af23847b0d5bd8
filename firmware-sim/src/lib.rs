//! `firmware-sim`: the monitor's firmware, shaped as it runs on a microcontroller, on a host.
//!
//! - [`firmware`]: the main loop: assemble steps, run the detector, send detector and status frames;
//! - [`bench`]: the socketcand path under load, measured end to end.
//!
//! The CAN link it listens on (receive queue, bus names, hub, socketcand, SocketCAN) is the
//! `can-link` crate.

pub mod bench;
pub mod firmware;
