//! The socketcand protocol (the ASCII protocol of linux-can's socketcand daemon, raw mode), so
//! python-can's `socketcand` interface and any socketcand client can join the firmware's bus.
//!
//! - [`protocol`]: the wire format, parse and emit, no I/O;
//! - [`server`]: a TCP server that turns each client into a port of a [`crate::hub::Hub`];
//! - [`client`]: a client [`crate::bus::Bus`] (sensor replay, tests, benchmarks).

pub mod client;
pub mod protocol;
pub mod server;

/// The port socketcand listens on by default.
pub const DEFAULT_PORT: u16 = 29536;
