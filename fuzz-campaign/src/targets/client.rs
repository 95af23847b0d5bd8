//! `client`: can-link's `parse_client_message` (what the socketcand server reads from
//! every client) on mutated real client lines.
//!
//! Input: the line's bytes (not UTF-8 → replaced lossily, as a token never is: the tokenizer
//! only yields UTF-8, but the parser's contract is any `&str`).
//!
//! Seeds: python-can's lines (`< send 181 8 2a d0 7 6 f fa 18 fc >`, lowercase unpadded),
//! `format_send` of real step frames, `open`/`rawmode`/`echo` and other modes' commands.
//! Mutations: word-level (ids of every length and range, DLCs beyond 8 or disagreeing with
//! the bytes, byte words of 0–12 digits, signs, prefixes, multi-byte characters, keywords),
//! separators (tabs, non-ASCII spaces), delimiters dropped or doubled, and byte edits.
//!
//! Oracle: no panic; a `Send` holds at most 8 bytes and is not remote, and `format_send` of
//! it parses back to the same frame; an `Open` names a non-empty bus without whitespace;
//! every error formats.

use can_link::socketcand::protocol::{format_send, parse_client_message, ClientMessage};
use detector_core::can::RawFrame;
use embedded_can::Frame;
use rand_chacha::ChaCha8Rng;

use super::{About, Target, Violation};
use crate::corpus::client_lines;
use crate::mutate::mutated_line;

/// Longest line generated.
pub const MAX_LINE: usize = 1024;

/// The client-message target.
#[derive(Default)]
pub struct ClientTarget;

impl ClientTarget {
    /// The target.
    pub fn new() -> Self {
        Self
    }
}

static ABOUT: About = About {
    name: "client",
    description: "parse_client_message on word-/byte-mutated python-can and format_send lines",
    outcomes: &["refused", "open", "rawmode", "send", "echo", "unsupported"],
};

/// Checks that a parsed frame is sane and survives `format_send` → parse.
pub fn send_round_trip(f: &RawFrame) -> Result<(), Violation> {
    if f.data().len() > 8 || f.is_remote_frame() {
        return Err(Violation(format!(
            "parsed a frame no `send` can carry: {f:?}"
        )));
    }
    let mut s = String::new();
    format_send(f, &mut s);
    match parse_client_message(&s) {
        Ok(ClientMessage::Send(g)) if g == *f => Ok(()),
        other => Err(Violation(format!(
            "format_send({f:?}) = {s:?} parses to {other:?}"
        ))),
    }
}

impl Target for ClientTarget {
    fn about(&self) -> &'static About {
        &ABOUT
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        let lines = client_lines(rng);
        mutated_line(rng, &lines, MAX_LINE, out);
    }

    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        let line = String::from_utf8_lossy(input);
        match parse_client_message(&line) {
            Err(e) => {
                let _ = e.to_string();
                Ok(0)
            }
            Ok(ClientMessage::Open(bus)) => {
                if bus.is_empty() || bus.bytes().any(|b| b.is_ascii_whitespace()) {
                    return Err(Violation(format!("{line:?} opens bus {bus:?}")));
                }
                Ok(1)
            }
            Ok(ClientMessage::RawMode) => Ok(2),
            Ok(ClientMessage::Send(f)) => send_round_trip(&f).map(|_| 3),
            Ok(ClientMessage::Echo) => Ok(4),
            Ok(ClientMessage::Unsupported(cmd)) => {
                if cmd.is_empty() {
                    return Err(Violation(format!("{line:?} gives an empty command")));
                }
                Ok(5)
            }
        }
    }
}
