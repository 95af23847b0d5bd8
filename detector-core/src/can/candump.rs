//! candump log lines: `(1700000000.000000) vcan0 181#2AD007060FFA18FC`.
//!
//! The text form candump/canplayer, python-can's `.log` player and logger, and cantools read.
//! Standard ids are written with 3 hex digits, extended ones with 8; data in uppercase hex.
//! Remote frames (`R`) and CAN FD lines (`##`) are refused: this link carries neither.
//!
//! ```
//! use detector_core::can::candump::{parse_line, write_line};
//! use detector_core::can::RawFrame;
//! let frame = RawFrame::standard(0x181, &[0x2A, 0xD0]).unwrap();
//! let mut line = heapless::String::<64>::new();
//! write_line(&mut line, 1_700_000_000_123_456, "vcan0", &frame).unwrap();
//! assert_eq!(line.as_str(), "(1700000000.123456) vcan0 181#2AD0");
//! let parsed = parse_line(&line).unwrap();
//! assert_eq!((parsed.timestamp_us, parsed.interface, parsed.frame), (1_700_000_000_123_456, "vcan0", frame));
//! ```

use core::fmt::{self, Write};

use embedded_can::{ExtendedId, Frame, Id, StandardId};

use super::RawFrame;

/// One parsed log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogLine<'a> {
    /// Microseconds since the epoch (or since the log's start).
    pub timestamp_us: u64,
    /// Interface name as written.
    pub interface: &'a str,
    /// The frame.
    pub frame: RawFrame,
}

/// Why a line is not a classic candump frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineError {
    /// No `(seconds.micros)` timestamp.
    Timestamp,
    /// No interface or no `ID#DATA` field.
    Fields,
    /// The id is not 3 (standard) or 8 (extended) hex digits in range.
    Id,
    /// Odd-length, non-hex or more than 8 data bytes.
    Data,
    /// A remote or CAN FD frame.
    Unsupported,
}

impl fmt::Display for LineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            LineError::Timestamp => "missing or malformed (seconds.micros) timestamp",
            LineError::Fields => "expected `(timestamp) interface ID#DATA`",
            LineError::Id => "CAN id must be 3 (standard) or 8 (extended) hex digits",
            LineError::Data => "data must be up to 8 bytes of hex",
            LineError::Unsupported => "remote and CAN FD frames are not supported",
        })
    }
}

fn hex_digit(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

fn parse_hex_u32(s: &str) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    s.bytes()
        .try_fold(0u32, |acc, c| Some(acc << 4 | u32::from(hex_digit(c)?)))
}

fn parse_timestamp(s: &str) -> Option<u64> {
    let inner = s.strip_prefix('(')?.strip_suffix(')')?;
    let (secs, frac) = inner.split_once('.')?;
    if secs.is_empty() || frac.is_empty() || frac.len() > 9 {
        return None;
    }
    let secs: u64 = secs.parse().ok()?;
    let mut micros: u64 = 0;
    for (i, c) in frac.bytes().enumerate() {
        let d = u64::from(c.checked_sub(b'0').filter(|d| *d < 10)?);
        if i < 6 {
            micros = micros * 10 + d;
        }
    }
    for _ in frac.len()..6 {
        micros *= 10;
    }
    secs.checked_mul(1_000_000)?.checked_add(micros)
}

/// Parses one line (surrounding whitespace ignored). Never panics.
pub fn parse_line(line: &str) -> Result<LogLine<'_>, LineError> {
    let mut fields = line.split_ascii_whitespace();
    let timestamp_us = fields
        .next()
        .and_then(parse_timestamp)
        .ok_or(LineError::Timestamp)?;
    let interface = fields.next().ok_or(LineError::Fields)?;
    let body = fields.next().ok_or(LineError::Fields)?;
    let (id_text, data_text) = body.split_once('#').ok_or(LineError::Fields)?;
    if data_text.starts_with('#') || data_text.starts_with('R') || data_text.starts_with('r') {
        return Err(LineError::Unsupported);
    }
    let raw_id = parse_hex_u32(id_text).ok_or(LineError::Id)?;
    let id: Id = match id_text.len() {
        3 => StandardId::new(u16::try_from(raw_id).map_err(|_| LineError::Id)?)
            .ok_or(LineError::Id)?
            .into(),
        8 => ExtendedId::new(raw_id).ok_or(LineError::Id)?.into(),
        _ => return Err(LineError::Id),
    };
    let bytes = data_text.as_bytes();
    if bytes.len() % 2 != 0 || bytes.len() > 16 {
        return Err(LineError::Data);
    }
    let mut data = [0u8; 8];
    for (d, pair) in data.iter_mut().zip(bytes.chunks_exact(2)) {
        *d = hex_digit(pair[0]).ok_or(LineError::Data)? << 4
            | hex_digit(pair[1]).ok_or(LineError::Data)?;
    }
    let frame = RawFrame::new(id, &data[..bytes.len() / 2]).ok_or(LineError::Data)?;
    Ok(LogLine {
        timestamp_us,
        interface,
        frame,
    })
}

/// Writes one line (no newline).
pub fn write_line<W: Write, F: Frame>(
    out: &mut W,
    timestamp_us: u64,
    interface: &str,
    frame: &F,
) -> fmt::Result {
    write!(
        out,
        "({}.{:06}) {} ",
        timestamp_us / 1_000_000,
        timestamp_us % 1_000_000,
        interface
    )?;
    match frame.id() {
        Id::Standard(id) => write!(out, "{:03X}#", id.as_raw())?,
        Id::Extended(id) => write!(out, "{:08X}#", id.as_raw())?,
    }
    for b in frame.data() {
        write!(out, "{b:02X}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_standard_and_extended() {
        let l = parse_line("(1700000000.000000) vcan0 123#11223344").unwrap();
        assert_eq!(l.timestamp_us, 1_700_000_000_000_000);
        assert_eq!(
            l.frame,
            RawFrame::standard(0x123, &[0x11, 0x22, 0x33, 0x44]).unwrap()
        );
        let l = parse_line("  (0.5) can1 1ABCDEF0#  ").unwrap();
        assert_eq!(l.timestamp_us, 500_000);
        assert!(l.frame.is_extended());
        assert!(l.frame.data().is_empty());
    }

    #[test]
    fn refuses_bad_lines() {
        assert_eq!(parse_line(""), Err(LineError::Timestamp));
        assert_eq!(parse_line("(1.0) vcan0"), Err(LineError::Fields));
        assert_eq!(parse_line("(1.0) vcan0 12#00"), Err(LineError::Id));
        assert_eq!(parse_line("(1.0) vcan0 800#00"), Err(LineError::Id));
        assert_eq!(parse_line("(1.0) vcan0 123#0"), Err(LineError::Data));
        assert_eq!(parse_line("(1.0) vcan0 123#zz"), Err(LineError::Data));
        assert_eq!(
            parse_line("(1.0) vcan0 123#001122334455667788"),
            Err(LineError::Data)
        );
        assert_eq!(parse_line("(1.0) vcan0 123#R"), Err(LineError::Unsupported));
        assert_eq!(
            parse_line("(1.0) vcan0 123##1AA"),
            Err(LineError::Unsupported)
        );
        assert_eq!(parse_line("(x.0) vcan0 123#00"), Err(LineError::Timestamp));
    }

    #[test]
    fn writes_what_it_parses() {
        let f = RawFrame::standard(0x7A0, &[0xEF, 0xBE, 0, 0, 1, 0, 2, 0]).unwrap();
        let mut s = heapless::String::<64>::new();
        write_line(&mut s, 12_000_001, "vcan0", &f).unwrap();
        assert_eq!(s.as_str(), "(12.000001) vcan0 7A0#EFBE000001000200");
        assert_eq!(parse_line(&s).unwrap().frame, f);
    }
}
