//! `can-link`: the CAN link between the sensor nodes and the monitor, on a host.
//!
//! - [`rx_queue`]: the receive path: a bounded, lock-free queue an "interrupt" side fills;
//! - [`bus`]: the transport trait and the bus names users type (`vcan0`, `socketcand://…`);
//! - [`hub`]: an in-process CAN bus that fans frames out to every attached port;
//! - [`socketcand`]: a socketcand-protocol TCP server on that hub (python-can joins it), and a
//!   client;
//! - [`socketcan_bus`]: Linux SocketCAN (`vcan0`, `can0`) through the `socketcan` crate.
//!
//! Frames are detector-core's [`detector_core::can::RawFrame`]; what they mean is the
//! monitor's business (firmware-sim) and the sensor's (sensor-stream), not the link's.

pub mod bus;
pub mod hub;
pub mod rx_queue;
pub mod socketcan_bus;
pub mod socketcand;
