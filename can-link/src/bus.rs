//! The transport every part of the firmware talks to, and the bus names users type.
//!
//! | `--bus`                      | transport                                                   |
//! |------------------------------|-------------------------------------------------------------|
//! | `vcan0`, `can0`, …           | Linux SocketCAN ([`crate::socketcan_bus`])                  |
//! | `socketcand://HOST:PORT`     | socketcand protocol over TCP ([`crate::socketcand`])        |
//!
//! For the firmware a socketcand address is one to *serve* (it hosts the bus, python-can and the
//! sensor replay join it); for a sensor or a test it is one to *connect* to.

use std::fmt;
use std::net::{SocketAddr, ToSocketAddrs};
use std::str::FromStr;
use std::time::Duration;

use detector_core::can::RawFrame;

use crate::rx_queue::Received;

/// A CAN bus endpoint: send frames, receive what others sent.
pub trait Bus: Send {
    /// Sends one frame to every other node.
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError>;
    /// The next received frame, waiting up to `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, BusError>;
    /// Frames dropped because the receive queue was full.
    fn rx_overflow(&self) -> u64;
    /// Frames the kernel dropped on this endpoint's receive socket before they were read (its
    /// receive buffer was full): SocketCAN's count; 0 for transports without one.
    fn kernel_dropped(&self) -> u64 {
        0
    }
    /// What this endpoint is, for logs.
    fn describe(&self) -> String;
}

/// A parsed `--bus` value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// A SocketCAN interface name.
    SocketCan(String),
    /// A socketcand TCP address.
    Socketcand(SocketAddr),
}

/// Why a bus could not be opened or used.
#[derive(Debug)]
pub enum BusError {
    /// The `--bus` value is not understood.
    BadSpec(String),
    /// This machine has no SocketCAN for that interface.
    NoSocketCan { interface: String, reason: String },
    /// The peer broke the protocol (handshake, framing).
    Protocol(String),
    /// The connection or socket failed.
    Io(std::io::Error),
    /// The bus was closed (all peers gone, or shut down).
    Closed,
    /// The connection under the bus is gone: the peer hung up, or the receive path failed
    /// (its reader thread ended); the text says which.
    Disconnected(String),
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::BadSpec(s) => write!(
                f,
                "bus {s:?} not understood: use an interface name (vcan0) or socketcand://HOST:PORT"
            ),
            BusError::NoSocketCan { interface, reason } => write!(
                f,
                "no SocketCAN interface {interface:?} here ({reason}); on a machine without kernel CAN \
                 use the userspace bus instead: --bus socketcand://127.0.0.1:29536 \
                 (with kernel CAN: modprobe vcan; ip link add dev {interface} type vcan; ip link set up {interface})"
            ),
            BusError::Protocol(s) => write!(f, "socketcand protocol error: {s}"),
            BusError::Io(e) => write!(f, "bus I/O error: {e}"),
            BusError::Closed => write!(f, "bus closed"),
            BusError::Disconnected(why) => write!(f, "bus connection closed: {why}"),
        }
    }
}

impl std::error::Error for BusError {}

impl From<std::io::Error> for BusError {
    fn from(e: std::io::Error) -> Self {
        BusError::Io(e)
    }
}

impl FromStr for BusSpec {
    type Err = BusError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(rest) = s.strip_prefix("socketcand://") {
            let rest = rest.trim_end_matches('/');
            let with_port = if rest
                .rsplit_once(':')
                .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
            {
                rest.to_string()
            } else {
                format!("{rest}:29536")
            };
            let addr = with_port
                .to_socket_addrs()
                .map_err(|e| BusError::BadSpec(format!("{s} ({e})")))?
                .next()
                .ok_or_else(|| BusError::BadSpec(s.to_string()))?;
            return Ok(BusSpec::Socketcand(addr));
        }
        let valid = !s.is_empty()
            && s.len() < 16
            && s.bytes()
                .all(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b'-');
        if valid {
            Ok(BusSpec::SocketCan(s.to_string()))
        } else {
            Err(BusError::BadSpec(s.to_string()))
        }
    }
}

/// A read error that only means "nothing yet" (a timeout, a signal): the receive path
/// keeps reading; any other error ends it.
pub fn is_transient(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_bus_names() {
        assert_eq!(
            "vcan0".parse::<BusSpec>().unwrap(),
            BusSpec::SocketCan("vcan0".into())
        );
        assert_eq!(
            "socketcand://127.0.0.1:29536".parse::<BusSpec>().unwrap(),
            BusSpec::Socketcand("127.0.0.1:29536".parse().unwrap())
        );
        assert_eq!(
            "socketcand://127.0.0.1".parse::<BusSpec>().unwrap(),
            BusSpec::Socketcand("127.0.0.1:29536".parse().unwrap())
        );
        assert!("tcp://x".parse::<BusSpec>().is_err());
        assert!("".parse::<BusSpec>().is_err());
        assert!("socketcand://no such host:1".parse::<BusSpec>().is_err());
    }

    #[test]
    fn no_socketcan_error_names_the_alternative() {
        let e = BusError::NoSocketCan {
            interface: "vcan0".into(),
            reason: "ENODEV".into(),
        };
        assert!(e.to_string().contains("socketcand://127.0.0.1:29536"));
    }
}
