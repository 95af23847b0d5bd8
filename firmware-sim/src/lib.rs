//! `firmware-sim`: the monitor's firmware, shaped as it runs on a microcontroller, on a host.
//!
//! - [`rx_queue`]: the receive path: a bounded, lock-free queue an "interrupt" side fills;
//! - [`bus`]: the transport trait and the bus names users type (`vcan0`, `socketcand://…`);
//! - [`hub`]: an in-process CAN bus that fans frames out to every attached port;
//! - [`socketcand`]: a socketcand-protocol TCP server on that hub (python-can joins it);
//! - [`socketcan_bus`]: Linux SocketCAN (`vcan0`, `can0`) through the `socketcan` crate;
//! - [`firmware`]: the main loop: assemble steps, run the detector, send detector and status frames.

pub mod bench;
pub mod bus;
pub mod firmware;
pub mod hub;
pub mod rx_queue;
pub mod socketcan_bus;
pub mod socketcand;
