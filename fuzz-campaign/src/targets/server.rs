//! `server`: can-link's `parse_server_message` (what its socketcand client reads) on
//! mutated real server lines.
//!
//! Input: the line's bytes (lossy UTF-8, as for `client`).
//!
//! Seeds: `< hi >`, `< ok >`, errors, and `format_frame` of real step, detector and status
//! frames with real timestamps. Mutations: word-level (ids of every length, timestamps with
//! 0–25 digits, several dots, signs, exponents, non-ASCII digits; data of odd length, over 8
//! bytes, non-hex, multi-byte characters), separators, delimiters, byte edits.
//!
//! Oracle: no panic; a `Frame` holds at most 8 bytes, and `format_frame` of it (with its
//! timestamp) parses back to the same frame and timestamp; every error formats.

use can_link::socketcand::protocol::{format_frame, parse_server_message, ServerMessage};
use embedded_can::Frame;
use rand_chacha::ChaCha8Rng;

use super::{About, Target, Violation};
use crate::corpus::server_lines;
use crate::mutate::mutated_line;

/// Longest line generated.
pub const MAX_LINE: usize = 1024;

/// The server-message target.
#[derive(Default)]
pub struct ServerTarget;

impl ServerTarget {
    /// The target.
    pub fn new() -> Self {
        Self
    }
}

static ABOUT: About = About {
    name: "server",
    description: "parse_server_message on word-/byte-mutated format_frame and greeting lines",
    outcomes: &["refused", "hi", "ok", "frame", "echo", "error"],
};

impl Target for ServerTarget {
    fn about(&self) -> &'static About {
        &ABOUT
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        let lines = server_lines(rng);
        mutated_line(rng, &lines, MAX_LINE, out);
    }

    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        let line = String::from_utf8_lossy(input);
        match parse_server_message(&line) {
            Err(e) => {
                let _ = e.to_string();
                Ok(0)
            }
            Ok(ServerMessage::Hi) => Ok(1),
            Ok(ServerMessage::Ok) => Ok(2),
            Ok(ServerMessage::Frame {
                frame,
                timestamp_us,
            }) => {
                if frame.data().len() > 8 || frame.is_remote_frame() {
                    return Err(Violation(format!("{line:?} parses to {frame:?}")));
                }
                let mut s = String::new();
                format_frame(&frame, timestamp_us, &mut s);
                match parse_server_message(&s) {
                    Ok(ServerMessage::Frame {
                        frame: f,
                        timestamp_us: t,
                    }) if f == frame && t == timestamp_us => Ok(3),
                    other => Err(Violation(format!(
                        "{line:?}: format_frame gives {s:?}, which parses to {other:?}"
                    ))),
                }
            }
            Ok(ServerMessage::Echo) => Ok(4),
            Ok(ServerMessage::Error(_)) => Ok(5),
        }
    }
}
