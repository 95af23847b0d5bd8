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
//! use can_link::socketcand::protocol::{parse_client_message, ClientMessage, format_frame};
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

/// `text` as an unsigned hex number of at most `max_digits` digits: ASCII hex digits only (no
/// sign, no prefix), checked byte by byte.
fn parse_hex(text: &str, max_digits: usize) -> Option<u32> {
    let bytes = text.as_bytes();
    if bytes.is_empty() || bytes.len() > max_digits {
        return None;
    }
    bytes.iter().try_fold(0u32, |acc, b| {
        let d = char::from(*b).to_digit(16)?;
        acc.checked_mul(16)?.checked_add(d)
    })
}

/// Decodes unseparated hex (`2AD0…`) into `out`, two digits a byte; returns the byte count.
/// Works on bytes, so no input (odd length, non-ASCII, too long) can make it slice a `str`
/// off a character boundary.
fn decode_hex(hex: &str, out: &mut [u8; 8]) -> Result<usize, ProtocolError> {
    let bytes = hex.as_bytes();
    let bad = || ProtocolError(format!("bad frame data {hex:?}"));
    if !bytes.len().is_multiple_of(2) || bytes.len() > 2 * out.len() {
        return Err(bad());
    }
    for (o, pair) in out.iter_mut().zip(bytes.chunks_exact(2)) {
        let hi = char::from(pair[0]).to_digit(16).ok_or_else(bad)?;
        let lo = char::from(pair[1]).to_digit(16).ok_or_else(bad)?;
        // Two hex digits: at most 0xFF.
        *o = (hi * 16 + lo) as u8;
    }
    Ok(bytes.len() / 2)
}

/// `SECS.USECS` (socketcand writes six decimals; fewer are scaled, more are truncated to µs)
/// as µs, with checked arithmetic: a timestamp past `u64::MAX` µs is an error, not a panic.
fn parse_timestamp(ts: &str) -> Result<u64, ProtocolError> {
    let bad = || ProtocolError(format!("bad timestamp {ts:?}"));
    let (secs, frac) = ts.split_once('.').unwrap_or((ts, ""));
    let digits = |t: &str| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit());
    if !digits(secs) || !(frac.is_empty() || digits(frac)) {
        return Err(bad());
    }
    let secs: u64 = secs.parse().map_err(|_| bad())?;
    let micros = frac
        .bytes()
        .chain(std::iter::repeat(b'0'))
        .take(6)
        .fold(0u64, |acc, b| acc * 10 + u64::from(b - b'0'));
    secs.checked_mul(1_000_000)
        .and_then(|us| us.checked_add(micros))
        .ok_or_else(bad)
}

fn parse_id(text: &str) -> Result<Id, ProtocolError> {
    let raw = parse_hex(text, 8).ok_or_else(|| ProtocolError(format!("bad CAN id {text:?}")))?;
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
                .and_then(|d| parse_hex(d, 1))
                .filter(|d| *d <= 8)
                .ok_or_else(|| ProtocolError("send: bad length".into()))?;
            let mut data = [0u8; 8];
            let mut n = 0;
            for b in w {
                if n == 8 {
                    return err("send: more than 8 data bytes");
                }
                // At most two hex digits: at most 0xFF.
                data[n] = parse_hex(b, 2)
                    .ok_or_else(|| ProtocolError(format!("send: bad byte {b:?}")))?
                    as u8;
                n += 1;
            }
            if n != dlc as usize {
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
            let timestamp_us = parse_timestamp(ts)?;
            let mut data = [0u8; 8];
            let n = decode_hex(w.next().unwrap_or(""), &mut data)?;
            let frame =
                RawFrame::new(id, &data[..n]).ok_or_else(|| ProtocolError("bad frame".into()))?;
            Ok(ServerMessage::Frame {
                frame,
                timestamp_us,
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

/// Where the [`Tokenizer`] is in the stream.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
enum TokenState {
    /// Between tokens: everything up to the next `<` is garbage.
    #[default]
    Outside,
    /// Inside a token (its bytes so far are in `token`).
    Inside,
    /// Inside a token already longer than [`MAX_TOKEN`]: discarded up to its `>`.
    Oversize,
}

/// Splits a byte stream into `< … >` tokens. Bytes outside a token and tokens longer than
/// [`MAX_TOKEN`] are discarded and counted.
///
/// A `<` always starts a new token: an unterminated or oversize token before it is garbage and
/// never swallows the valid token that follows (no token of the protocol contains `<`). Every
/// input byte is looked at once: draining garbage costs time linear in its length, and the
/// tokenizer holds at most the unread input plus [`MAX_TOKEN`] bytes of the current token.
#[derive(Debug, Default)]
pub struct Tokenizer {
    /// Received bytes not yet looked at, from `pos` on.
    buf: Vec<u8>,
    pos: usize,
    /// The token being assembled, `<` included; at most [`MAX_TOKEN`] bytes.
    token: Vec<u8>,
    state: TokenState,
    discarded: u64,
    /// Bytes examined so far (each input byte once): the linear-time invariant, for tests.
    examined: u64,
}

impl Tokenizer {
    /// An empty tokenizer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        // Compact once the consumed prefix is at least half the buffer: amortised linear.
        if self.pos > 0 && self.pos * 2 >= self.buf.len() {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes thrown away as garbage so far (whitespace between tokens is not garbage).
    pub fn discarded(&self) -> u64 {
        self.discarded
    }

    /// Input bytes examined so far. Each byte is looked at exactly once, so after the input is
    /// drained this equals the bytes pushed: the tokenizer's cost is linear in its input.
    pub fn examined(&self) -> u64 {
        self.examined
    }

    /// Bytes held: unread input plus the partial token.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.pos + self.token.len()
    }

    fn discard_between(&mut self, bytes_from: usize, bytes_to: usize) {
        self.discarded += self.buf[bytes_from..bytes_to]
            .iter()
            .filter(|b| !b.is_ascii_whitespace())
            .count() as u64;
    }

    /// The next complete token, if any.
    pub fn next_token(&mut self) -> Option<String> {
        loop {
            let rest = &self.buf[self.pos..];
            if rest.is_empty() {
                self.buf.clear();
                self.pos = 0;
                return None;
            }
            match self.state {
                TokenState::Outside => {
                    let skip = rest.iter().position(|b| *b == b'<');
                    let upto = skip.unwrap_or(rest.len());
                    self.examined += upto as u64;
                    self.discard_between(self.pos, self.pos + upto);
                    self.pos += upto;
                    if skip.is_some() {
                        self.examined += 1;
                        self.pos += 1;
                        self.token.clear();
                        self.token.push(b'<');
                        self.state = TokenState::Inside;
                    }
                }
                TokenState::Inside => {
                    let delim = rest.iter().position(|b| *b == b'<' || *b == b'>');
                    let take = delim.unwrap_or(rest.len());
                    self.examined += take as u64;
                    let room = MAX_TOKEN - 1 - self.token.len().min(MAX_TOKEN - 1);
                    match delim.map(|i| rest[i]) {
                        Some(b'<') => {
                            // A new token starts: the unterminated one before it is garbage.
                            self.discarded += (self.token.len() + take) as u64;
                            self.examined += 1;
                            self.pos += take + 1;
                            self.token.clear();
                            self.token.push(b'<');
                        }
                        Some(_) if take <= room => {
                            self.token.extend_from_slice(&rest[..=take]);
                            self.examined += 1;
                            self.pos += take + 1;
                            self.state = TokenState::Outside;
                            let token = std::mem::take(&mut self.token);
                            match String::from_utf8(token) {
                                Ok(t) => return Some(t),
                                Err(e) => self.discarded += e.as_bytes().len() as u64,
                            }
                        }
                        Some(_) => {
                            // Its `>` comes too late: the whole token is garbage.
                            self.discarded += (self.token.len() + take + 1) as u64;
                            self.examined += 1;
                            self.pos += take + 1;
                            self.token.clear();
                            self.state = TokenState::Outside;
                        }
                        None if take <= room => {
                            self.token.extend_from_slice(rest);
                            self.pos += take;
                        }
                        None => {
                            self.discarded += (self.token.len() + take) as u64;
                            self.pos += take;
                            self.token.clear();
                            self.state = TokenState::Oversize;
                        }
                    }
                }
                TokenState::Oversize => {
                    let delim = rest.iter().position(|b| *b == b'<' || *b == b'>');
                    let take = delim.unwrap_or(rest.len());
                    self.examined += take as u64;
                    self.discarded += take as u64;
                    self.pos += take;
                    match delim.map(|i| rest[i]) {
                        Some(b'>') => {
                            self.examined += 1;
                            self.discarded += 1;
                            self.pos += 1;
                            self.state = TokenState::Outside;
                        }
                        // A `<` ends the oversize token; it starts the next one.
                        Some(_) => self.state = TokenState::Outside,
                        None => {}
                    }
                }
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

    #[test]
    fn server_frame_hex_is_decoded_from_bytes() {
        // `é` is two bytes: an even byte length, but no byte-offset slice of it is a str.
        for bad in [
            "< frame 123 1.000000 a\u{e9}b >",
            "< frame 123 1.000000 \u{e9} >",
            "< frame 123 1.000000 \u{e9}\u{e9}\u{e9}\u{e9} >",
            "< frame 123 1.000000 0G >",
            "< frame 123 1.000000 +1 >",
            "< frame 123 1.000000 012 >",
            "< frame 123 1.000000 000102030405060708 >",
            "< frame +23 1.000000 00 >",
            "< frame 1\u{e9} 1.000000 00 >",
        ] {
            assert!(parse_server_message(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_server_message("< frame 123 1.000000 >").unwrap(),
            ServerMessage::Frame {
                frame: RawFrame::standard(0x123, &[]).unwrap(),
                timestamp_us: 1_000_000
            }
        );
    }

    #[test]
    fn no_mutation_of_a_frame_line_panics() {
        let good = "< frame 7A0 1700000000.000123 EFBE000001000200 >";
        let weird = [
            "\u{e9}",
            "\u{1F600}",
            "+",
            "-",
            ".",
            " ",
            "<",
            ">",
            "9",
            "\u{0}",
        ];
        for i in 0..=good.len() {
            for w in weird {
                let mut line = good.to_string();
                line.insert_str(i, w);
                let _ = parse_server_message(&line);
                let _ = parse_client_message(&line);
                let mut cut = good.as_bytes()[..i].to_vec();
                cut.extend_from_slice(w.as_bytes());
                let _ = parse_server_message(&String::from_utf8_lossy(&cut));
            }
        }
    }

    #[test]
    fn timestamps_use_checked_arithmetic() {
        let ts = |t: &str| match parse_server_message(&format!("< frame 123 {t} 00 >")) {
            Ok(ServerMessage::Frame { timestamp_us, .. }) => Some(timestamp_us),
            _ => None,
        };
        assert_eq!(ts("18446744073709551615.999999"), None, "would overflow");
        assert_eq!(ts("18446744073709.551615"), Some(u64::MAX));
        assert_eq!(ts("18446744073709.551616"), None);
        assert_eq!(ts("99999999999999999999999.0"), None);
        assert_eq!(ts("1.5"), Some(1_500_000));
        assert_eq!(ts("2"), Some(2_000_000));
        assert_eq!(ts("1.1234567"), Some(1_123_456), "truncated to µs");
        for bad in [
            "1.+5",
            "+1.0",
            "-1.0",
            "1.-5",
            ".5",
            "1.5.6",
            "1.5e3",
            "1\u{e9}.5",
        ] {
            assert_eq!(ts(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn send_bytes_are_strict_hex() {
        for bad in [
            "< send 181 1 +f >",
            "< send 181 +1 00 >",
            "< send 181 1 \u{e9} >",
            "< send +81 1 00 >",
        ] {
            assert!(parse_client_message(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn oversize_token_does_not_swallow_the_next_one() {
        let mut wire = b"< send 181 ".to_vec();
        wire.extend(std::iter::repeat_n(b'a', 300));
        wire.extend_from_slice(b"< send 182 1 2a >< ok >");
        // In one read, and split at every byte boundary of the oversize token's end.
        let mut t = Tokenizer::new();
        t.push(&wire);
        assert_eq!(t.next_token().as_deref(), Some("< send 182 1 2a >"));
        assert_eq!(t.next_token().as_deref(), Some("< ok >"));
        assert_eq!(t.next_token(), None);
        assert_eq!(t.discarded(), 311);
        for cut in 250..320 {
            let mut t = Tokenizer::new();
            t.push(&wire[..cut]);
            assert_eq!(t.next_token(), None);
            t.push(&wire[cut..]);
            assert_eq!(
                t.next_token().as_deref(),
                Some("< send 182 1 2a >"),
                "cut {cut}"
            );
        }
        // An oversize token that does end with `>` is dropped whole, up to that `>`.
        let mut t = Tokenizer::new();
        t.push(b"<");
        t.push(&[b'y'; 300]);
        t.push(b"yy>zz>< ok >");
        assert_eq!(t.next_token().as_deref(), Some("< ok >"));
        assert_eq!(t.discarded(), 1 + 302 + 1 + 3);
        // The longest token accepted is exactly MAX_TOKEN bytes.
        let mut t = Tokenizer::new();
        let mut longest = b"<".to_vec();
        longest.extend(std::iter::repeat_n(b' ', MAX_TOKEN - 2));
        longest.push(b'>');
        t.push(&longest);
        t.push(b"<");
        t.push(&[b' '; MAX_TOKEN - 1]);
        t.push(b">< ok >");
        assert_eq!(t.next_token().map(|s| s.len()), Some(MAX_TOKEN));
        assert_eq!(t.next_token().as_deref(), Some("< ok >"));
    }

    #[test]
    fn garbage_is_drained_in_linear_time() {
        // Megabytes of oversize tokens, unterminated tokens and stray bytes, in one read and
        // in small reads: every byte is examined once, memory stays bounded, and the valid
        // tokens among the garbage all come out.
        let mut wire = Vec::new();
        let mut valid = 0;
        for i in 0..4000 {
            match i % 4 {
                0 => {
                    wire.push(b'<');
                    wire.extend(std::iter::repeat_n(b'x', 300 + i % 97));
                    wire.push(b'>');
                }
                1 => {
                    wire.push(b'<');
                    wire.extend(std::iter::repeat_n(b'z', 1000));
                }
                2 => wire.extend(std::iter::repeat_n(b'>', 200)),
                _ => {}
            }
            wire.extend_from_slice(b"< echo >");
            valid += 1;
        }
        for chunk in [wire.len(), 4096, 7, 1] {
            let mut t = Tokenizer::new();
            let mut got = 0;
            let mut held = 0;
            for c in wire.chunks(chunk) {
                t.push(c);
                while let Some(tok) = t.next_token() {
                    assert_eq!(tok, "< echo >");
                    got += 1;
                }
                held = held.max(t.buffered());
            }
            assert_eq!(got, valid, "chunk {chunk}");
            assert_eq!(t.examined(), wire.len() as u64, "each byte examined once");
            assert!(held < MAX_TOKEN, "chunk {chunk}: held {held} bytes");
        }
    }
}
