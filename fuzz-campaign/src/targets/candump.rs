//! `candump`: detector-core's `candump::parse_line` on mutated real logs, and the parsed
//! frames replayed through a `StepAssembler` into a `Detector` (what a replayed log does to
//! the monitor).
//!
//! Input: the log's bytes (lossy UTF-8), lines split on `\n`.
//!
//! Seeds: a log of a few control steps written with `candump::write_line` from
//! `step_messages` (as `sim-host run --candump` does), the monitor's frames among them, and
//! handwritten lines (extended ids, remote and CAN FD frames, python-can's direction suffix,
//! short timestamps, the largest timestamp). Mutations: field-aware (timestamps with 0–25
//! digits or no parentheses, ids of 1–9 digits and beyond range, data of odd length, over 8
//! bytes or non-hex, interfaces with multi-byte characters), lines dropped, repeated,
//! swapped or cut, separators and delimiters, byte edits.
//!
//! Oracle: no panic; a parsed line holds at most 8 bytes, no remote frame, and `write_line`
//! of it parses back to the same timestamp, interface and frame; the replay accounts for
//! every frame and every `StepReport` passes [`super::check_report`].

use detector_core::can::candump::{parse_line, write_line};
use detector_core::can::StepAssembler;
use detector_core::{Detector, RewardEncoder};
use embedded_can::Frame;
use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{check_report, About, StepInput, Target, Violation};
use crate::corpus::{candump_log, CANDUMP_EXTRA, SHIPPED_BLOBS};
use crate::mutate::{byte_edits, word_edit};

/// Longest log generated.
pub const MAX_LOG: usize = 8 * 1024;

/// The candump target.
pub struct CandumpTarget {
    encoder: RewardEncoder<'static>,
}

impl CandumpTarget {
    /// Loads the Lift int16x8 blob for the replay.
    pub fn new() -> Self {
        let bytes = SHIPPED_BLOBS
            .iter()
            .find(|(n, _)| *n == "lift_int16x8")
            .map(|(_, b)| *b)
            .unwrap_or(&[]);
        let encoder = RewardEncoder::from_bytes(bytes)
            .or_else(|_| RewardEncoder::from_bytes(SHIPPED_BLOBS[0].1))
            .expect("a loadable shipped blob");
        Self { encoder }
    }
}

impl Default for CandumpTarget {
    fn default() -> Self {
        Self::new()
    }
}

static ABOUT: About = About {
    name: "candump",
    description: "candump::parse_line on mutated logs from write_line(step_messages), replayed into StepAssembler + Detector",
    outcomes: &["no line parsed", "lines parsed", "steps scored"],
};

/// One field-aware edit of a log line `(ts) iface ID#DATA`.
fn field_edit(rng: &mut ChaCha8Rng, line: &mut String) {
    let digits = |rng: &mut ChaCha8Rng, n: usize| -> String {
        (0..n)
            .map(|_| char::from(b'0' + rng.random_range(0..10u8)))
            .collect()
    };
    let hex = |rng: &mut ChaCha8Rng, n: usize| -> String {
        (0..n)
            .map(|_| *b"0123456789ABCDEFabcdef".choose(rng).unwrap_or(&b'0') as char)
            .collect()
    };
    let parts: Vec<&str> = line.split_ascii_whitespace().collect();
    let (ts, iface, body) = match parts.as_slice() {
        [a, b, c, ..] => (a.to_string(), b.to_string(), c.to_string()),
        _ => return word_edit(rng, line),
    };
    let (id, data) = body.split_once('#').unwrap_or((&body, ""));
    let (mut id, mut data) = (id.to_string(), data.to_string());
    let (mut ts, mut iface) = (ts, iface);
    match rng.random_range(0..8) {
        0 => {
            let s = rng.random_range(0..=25);
            let f = rng.random_range(0..=12);
            ts = match rng.random_range(0..4) {
                0 => format!("({}.{})", digits(rng, s), digits(rng, f)),
                1 => format!("{}.{}", digits(rng, s), digits(rng, f)),
                2 => format!("({})", digits(rng, s)),
                _ => format!("({}.{}.{})", digits(rng, s), digits(rng, f), digits(rng, 2)),
            }
        }
        1 => {
            iface = ["", "\u{e9}th0", "can\u{1F600}", "vcan0(", "x"]
                .choose(rng)
                .unwrap_or(&"")
                .to_string();
            if rng.random_bool(0.3) {
                iface = "v".repeat(rng.random_range(1..300));
            }
        }
        2 | 3 => {
            id = match rng.random_range(0..3) {
                0 => {
                    let n = rng.random_range(0..=10);
                    hex(rng, n)
                }
                1 => [
                    "800", "FFF", "7FF", "000", "1FFFFFFF", "20000000", "FFFFFFFF", "+12",
                    "1\u{e9}",
                ]
                .choose(rng)
                .unwrap_or(&"800")
                .to_string(),
                _ => format!("{id}{}", hex(rng, 1)),
            }
        }
        4 | 5 => {
            data = match rng.random_range(0..4) {
                0 => {
                    let n = rng.random_range(0..=20);
                    hex(rng, n)
                }
                1 => format!("{data}{}", hex(rng, 1)),
                2 => ["R", "#00", "\u{e9}\u{e9}", "0G", "r1", "  "]
                    .choose(rng)
                    .unwrap_or(&"R")
                    .to_string(),
                _ => String::new(),
            }
        }
        6 => {
            *line = format!("{ts} {iface} {id}#{data}");
            return word_edit(rng, line);
        }
        _ => {}
    }
    let sep = if rng.random_bool(0.2) {
        *["\t", "  ", "\u{a0}", ""].choose(rng).unwrap_or(&" ")
    } else {
        " "
    };
    *line = format!("{ts}{sep}{iface} {id}#{data}");
    if rng.random_bool(0.1) {
        line.push_str([" R", " T", "\r", " extra words"][rng.random_range(0..4)]);
    }
}

impl Target for CandumpTarget {
    fn about(&self) -> &'static About {
        &ABOUT
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        let steps = rng.random_range(1..=5);
        let log = candump_log(rng, steps);
        let mut lines: Vec<String> = log.lines().map(str::to_string).collect();
        for _ in 0..rng.random_range(0..=2) {
            let extra = CANDUMP_EXTRA.choose(rng).unwrap_or(&"").to_string();
            let at = rng.random_range(0..=lines.len());
            lines.insert(at, extra);
        }
        for _ in 0..rng.random_range(0..=6) {
            if lines.is_empty() {
                break;
            }
            let i = rng.random_range(0..lines.len());
            match rng.random_range(0..10) {
                0..6 => field_edit(rng, &mut lines[i]),
                6 => {
                    lines.remove(i);
                }
                7 => {
                    let l = lines[i].clone();
                    lines.insert(rng.random_range(0..=lines.len()), l);
                }
                8 => {
                    let j = rng.random_range(0..lines.len());
                    lines.swap(i, j);
                }
                _ => {
                    let cut = rng.random_range(0..=lines[i].len());
                    if lines[i].is_char_boundary(cut) {
                        lines[i].truncate(cut);
                    }
                }
            }
        }
        let mut bytes = lines
            .join(if rng.random_bool(0.9) { "\n" } else { "\r\n" })
            .into_bytes();
        if rng.random_bool(0.1) {
            byte_edits(rng, &mut bytes, log.as_bytes(), 6, MAX_LOG);
        }
        bytes.truncate(MAX_LOG);
        out.extend_from_slice(&bytes);
    }

    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        let text = String::from_utf8_lossy(input);
        let mut asm = StepAssembler::new();
        let mut detector = Detector::new(self.encoder.clone());
        let mut latched = false;
        let (mut parsed, mut scored, mut pushed) = (0u64, 0u64, 0u64);
        let mut score = |step: detector_core::can::AssembledStep,
                         detector: &mut Detector<'_>|
         -> Result<(), Violation> {
            if step.episode_start {
                detector.reset();
                latched = false;
            }
            let obs = step.observation.as_ref().map(|o| &o[..]);
            let report = detector.step(obs);
            check_report(&report, StepInput::of(obs), detector.threshold(), latched)?;
            latched = report.alarm_latched;
            scored += u64::from(obs.is_some());
            Ok(())
        };
        for line in text.split('\n') {
            let l = match parse_line(line) {
                Ok(l) => l,
                Err(e) => {
                    let _ = e.to_string();
                    continue;
                }
            };
            parsed += 1;
            if l.frame.data().len() > 8 || l.frame.is_remote_frame() {
                return Err(Violation(format!("{line:?} parses to {:?}", l.frame)));
            }
            let mut again = String::new();
            write_line(&mut again, l.timestamp_us, l.interface, &l.frame)
                .map_err(|_| "write_line failed".to_string())?;
            match parse_line(&again) {
                Ok(m) if m == l => {}
                other => {
                    return Err(Violation(format!(
                        "{line:?} parses to {l:?}; written back as {again:?} it parses to {other:?}"
                    )))
                }
            }
            pushed += 1;
            if let Some(step) = asm.push(&l.frame) {
                score(step, &mut detector)?;
            }
            if asm.counters().accounted() != pushed {
                return Err(Violation(format!(
                    "{pushed} frames replayed, {} accounted for",
                    asm.counters().accounted()
                )));
            }
        }
        if let Some(step) = asm.flush() {
            score(step, &mut detector)?;
        }
        Ok(match (parsed, scored) {
            (0, _) => 0,
            (_, 0) => 1,
            _ => 2,
        })
    }
}
