//! socketcand's ASCII messages. Every message is one `< … >` token:
//!
//! ```text
//! server → client   < hi >                              greeting
//! client → server   < open vcan0 >        → < ok >      select the bus
//! client → server   < rawmode >           → < ok >      start raw frame exchange
//! client → server   < send 181 8 2a d0 7 6 f fa 18 fc > a frame: id, dlc, bytes (hex)
//! server → client   < frame 181 1700000000.000123 2AD007060FFA18FC >
//! server → client   < error text >
//! ```
//! Standard ids are 3 hex digits and extended ids 8, as socketcand writes them.
//!
//! ```
//! use firmware_sim::socketcand::protocol::{parse_client_message, ClientMessage, format_frame};
//! use detector_core::can::RawFrame;
//! let m = parse_client_message("< send 181 2 2a d0 >").unwrap();
//! assert_eq!(m, ClientMessage::Send(RawFrame::standard(0x181, &[0x2A, 0xD0]).unwrap()));
//! let mut s = String::new();
//! format_frame(&RawFrame::standard(0x90, &[1, 2]).unwrap(), 1_500_000, &mut s);
//! assert_eq!(s, "< frame 090 1.500000 0102 >");
//! ```

use std::fmt::{self, Write};

use detector_core::can::RawFrame;
use embedded_can::{ExtendedId, Frame, Id, StandardId};

/// Longest token accepted; anything longer is garbage and is discarded.
pub const MAX_TOKEN: usize = 256;

/// What a client may say.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientMessage {
    /// `< open BUS >`.
    Open(String),
    /// `< rawmode >`.
    RawMode,
    /// `< send ID DLC BYTES… >`.
    Send(RawFrame),
    /// `< echo >`: answered with `< echo >`.
    Echo,
    /// A command of socketcand's other modes (BCM, control), which this server does not offer.
    Unsupported(String),
}

/// What a server may say (as the client side parses it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServerMessage {
    /// `< hi >`.
    Hi,
    /// `< ok >`.
    Ok,
    /// `< frame ID SECS.USECS DATA >`.
    Frame { frame: RawFrame, timestamp_us: u64 },
    /// `< echo >`.
    Echo,
    /// `< error … >`.
    Error(String),
}

/// A message that breaks the protocol.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProtocolError(pub String);

impl fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ProtocolError {}

fn err<T>(what: impl Into<String>) -> Result<T, ProtocolError> {
    Err(ProtocolError(what.into()))
}

/// The words between `<` and `>`.
fn words(token: &str) -> Result<std::str::SplitAsciiWhitespace<'_>, ProtocolError> {
    let inner = token
        .trim()
        .strip_prefix('<')
        .and_then(|t| t.strip_suffix('>'));
    match inner {
        Some(inner) => Ok(inner.split_ascii_whitespace()),
        None => err(format!("not a < … > message: {token:?}")),
    }
}

fn parse_id(text: &str) -> Result<Id, ProtocolError> {
    let raw =
        u32::from_str_radix(text, 16).map_err(|_| ProtocolError(format!("bad CAN id {text:?}")))?;
    let id: Option<Id> = if text.len() <= 3 {
        u16::try_from(raw)
            .ok()
            .and_then(StandardId::new)
            .map(Id::from)
    } else {
        ExtendedId::new(raw).map(Id::from)
    };
    id.ok_or_else(|| ProtocolError(format!("CAN id {text:?} out of range")))
}

/// Parses one client token.
pub fn parse_client_message(token: &str) -> Result<ClientMessage, ProtocolError> {
    let mut w = words(token)?;
    match w.next() {
        Some("open") => match w.next() {
            Some(bus) => Ok(ClientMessage::Open(bus.to_string())),
            None => err("open without a bus name"),
        },
        Some("rawmode") => Ok(ClientMessage::RawMode),
        Some("echo") => Ok(ClientMessage::Echo),
        Some("send") => {
            let id = parse_id(w.next().unwrap_or(""))?;
            let dlc = w
                .next()
                .and_then(|d| usize::from_str_radix(d, 16).ok())
                .filter(|d| *d <= 8)
                .ok_or_else(|| ProtocolError("send: bad length".into()))?;
            let mut data = [0u8; 8];
            let mut n = 0;
            for b in w {
                if n == 8 {
                    return err("send: more than 8 data bytes");
                }
                data[n] = u8::from_str_radix(b, 16)
                    .map_err(|_| ProtocolError(format!("send: bad byte {b:?}")))?;
                n += 1;
            }
            if n != dlc {
                return err(format!("send: length {dlc} but {n} bytes"));
            }
            RawFrame::new(id, &data[..n])
                .map(ClientMessage::Send)
                .ok_or_else(|| ProtocolError("send: bad frame".into()))
        }
        Some(cmd) => Ok(ClientMessage::Unsupported(cmd.to_string())),
        None => err("empty message"),
    }
}

/// Parses one server token.
pub fn parse_server_message(token: &str) -> Result<ServerMessage, ProtocolError> {
    let mut w = words(token)?;
    match w.next() {
        Some("hi") => Ok(ServerMessage::Hi),
        Some("ok") => Ok(ServerMessage::Ok),
        Some("echo") => Ok(ServerMessage::Echo),
        Some("error") => Ok(ServerMessage::Error(w.collect::<Vec<_>>().join(" "))),
        Some("frame") => {
            let id = parse_id(w.next().unwrap_or(""))?;
            let ts = w
                .next()
                .ok_or_else(|| ProtocolError("frame without timestamp".into()))?;
            let (secs, frac) = ts.split_once('.').unwrap_or((ts, "0"));
            let secs: u64 = secs
                .parse()
                .map_err(|_| ProtocolError(format!("bad timestamp {ts:?}")))?;
            let mut micros: u64 = frac
                .parse()
                .map_err(|_| ProtocolError(format!("bad timestamp {ts:?}")))?;
            for _ in frac.len()..6 {
                micros *= 10;
            }
            let hex = w.next().unwrap_or("");
            if hex.len() % 2 != 0 || hex.len() > 16 {
                return err(format!("bad frame data {hex:?}"));
            }
            let mut data = [0u8; 8];
            for (i, d) in data.iter_mut().enumerate().take(hex.len() / 2) {
                *d = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
                    .map_err(|_| ProtocolError(format!("bad frame data {hex:?}")))?;
            }
            let frame = RawFrame::new(id, &data[..hex.len() / 2])
                .ok_or_else(|| ProtocolError("bad frame".into()))?;
            Ok(ServerMessage::Frame {
                frame,
                timestamp_us: secs * 1_000_000 + micros,
            })
        }
        Some(other) => err(format!("unexpected server message {other:?}")),
        None => err("empty message"),
    }
}

fn write_id(out: &mut String, id: Id) {
    let _ = match id {
        Id::Standard(s) => write!(out, "{:03X}", s.as_raw()),
        Id::Extended(e) => write!(out, "{:08X}", e.as_raw()),
    };
}

/// Appends `< frame ID SECS.USECS DATA >`.
pub fn format_frame(frame: &RawFrame, timestamp_us: u64, out: &mut String) {
    out.push_str("< frame ");
    write_id(out, frame.id());
    let _ = write!(
        out,
        " {}.{:06} ",
        timestamp_us / 1_000_000,
        timestamp_us % 1_000_000
    );
    for b in frame.data() {
        let _ = write!(out, "{b:02X}");
    }
    // python-can splits the body on spaces and needs the (possibly empty) data field.
    out.push_str(" >");
}

/// Appends `< send ID DLC BYTES… >`.
pub fn format_send(frame: &RawFrame, out: &mut String) {
    out.push_str("< send ");
    write_id(out, frame.id());
    let _ = write!(out, " {:X}", frame.data().len());
    for b in frame.data() {
        let _ = write!(out, " {b:02X}");
    }
    out.push_str(" >");
}

/// Splits a byte stream into `< … >` tokens. Bytes outside a token and tokens longer than
/// [`MAX_TOKEN`] are discarded and counted.
#[derive(Debug, Default)]
pub struct Tokenizer {
    buf: Vec<u8>,
    discarded: u64,
}

impl Tokenizer {
    /// An empty tokenizer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes thrown away as garbage so far.
    pub fn discarded(&self) -> u64 {
        self.discarded
    }

    /// The next complete token, if any.
    pub fn next_token(&mut self) -> Option<String> {
        loop {
            let start = match self.buf.iter().position(|b| *b == b'<') {
                Some(s) => s,
                None => {
                    self.discarded +=
                        self.buf.iter().filter(|b| !b.is_ascii_whitespace()).count() as u64;
                    self.buf.clear();
                    return None;
                }
            };
            if start > 0 {
                self.discarded += self.buf[..start]
                    .iter()
                    .filter(|b| !b.is_ascii_whitespace())
                    .count() as u64;
                self.buf.drain(..start);
            }
            match self.buf.iter().position(|b| *b == b'>') {
                Some(end) if end < MAX_TOKEN => {
                    let token: Vec<u8> = self.buf.drain(..=end).collect();
                    match String::from_utf8(token) {
                        Ok(t) => return Some(t),
                        Err(e) => self.discarded += e.as_bytes().len() as u64,
                    }
                }
                Some(end) => {
                    self.discarded += end as u64 + 1;
                    self.buf.drain(..=end);
                }
                None if self.buf.len() > MAX_TOKEN => {
                    self.discarded += self.buf.len() as u64;
                    self.buf.clear();
                    return None;
                }
                None => return None,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_python_can_send() {
        // Exactly what python-can 4.6 writes: lowercase, unpadded bytes, hex DLC.
        let m = parse_client_message("< send 181 8 2a d0 7 6 f fa 18 fc >").unwrap();
        let f =
            RawFrame::standard(0x181, &[0x2A, 0xD0, 0x07, 0x06, 0x0F, 0xFA, 0x18, 0xFC]).unwrap();
        assert_eq!(m, ClientMessage::Send(f));
        let ext = parse_client_message("< send 1ABCDEF0 0 >").unwrap();
        match ext {
            ClientMessage::Send(f) => assert!(f.is_extended() && f.data().is_empty()),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn refuses_malformed_sends() {
        for bad in [
            "< send 181 2 2a >",
            "< send 181 9 0 0 0 0 0 0 0 0 0 >",
            "< send zz 1 00 >",
            "< send 800 1 00 >",
            "< send 181 1 100 >",
            "send 181 1 00",
            "< >",
        ] {
            assert!(parse_client_message(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_client_message("< bcmmode >").unwrap(),
            ClientMessage::Unsupported("bcmmode".into())
        );
        assert_eq!(
            parse_client_message("< open vcan0 >").unwrap(),
            ClientMessage::Open("vcan0".into())
        );
    }

    #[test]
    fn frame_round_trip() {
        let f = RawFrame::standard(0x7A0, &[0xEF, 0xBE, 0, 0, 1, 0, 2, 0]).unwrap();
        let mut s = String::new();
        format_frame(&f, 1_700_000_000_000_123, &mut s);
        assert_eq!(s, "< frame 7A0 1700000000.000123 EFBE000001000200 >");
        assert_eq!(
            parse_server_message(&s).unwrap(),
            ServerMessage::Frame {
                frame: f,
                timestamp_us: 1_700_000_000_000_123
            }
        );
        let mut s = String::new();
        format_send(&f, &mut s);
        assert_eq!(parse_client_message(&s).unwrap(), ClientMessage::Send(f));
    }

    #[test]
    fn tokenizer_splits_merged_and_partial_reads() {
        let mut t = Tokenizer::new();
        t.push(b"< hi >< ok ><fr");
        assert_eq!(t.next_token().as_deref(), Some("< hi >"));
        assert_eq!(t.next_token().as_deref(), Some("< ok >"));
        assert_eq!(t.next_token(), None);
        t.push(b"ame 090 1.0 00 >junk< echo >");
        assert_eq!(t.next_token().as_deref(), Some("<frame 090 1.0 00 >"));
        assert_eq!(t.next_token().as_deref(), Some("< echo >"));
        assert_eq!(t.discarded(), 4);
        t.push(&[b'x'; 1000]);
        t.push(b"<");
        t.push(&[b'y'; 300]);
        assert_eq!(t.next_token(), None);
        t.push(b"< ok >");
        assert_eq!(t.next_token().as_deref(), Some("< ok >"));
    }
}
