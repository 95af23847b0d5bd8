//! `firmware-sim`: the monitor's firmware, shaped as it runs on a microcontroller, on a host.
//!
//! - [`firmware`]: the main loop: assemble steps, run the detector, send detector and status frames;
//! - [`args`]: the command line's number parsers and their [`args::ArgError`];
//! - [`bench`]: the socketcand path under load, measured end to end.
//!
//! The CAN link it listens on (receive queue, bus names, hub, socketcand, SocketCAN) is the
//! `can-link` crate.

pub mod args;
pub mod bench;
pub mod firmware;
