//! `fuzz-campaign`: a seeded, structure-aware fuzz runner on stable Rust for the parts of the
//! monitor that read untrusted bytes: the model blob (parse + inference in every numeric
//! scheme, and the `Detector` on top), the `StepAssembler` fed arbitrary frame sequences, the
//! socketcand tokenizer and both message parsers of can-link, and the candump line parser.
//!
//! Every target ([`Target`]) turns a case index into one input (a byte string: the exact bytes
//! a finding prints as hex and `repro` replays) by mutating a corpus of real seeds, and checks
//! it with an oracle: a panic anywhere is a finding (caught with `catch_unwind`), and so is a
//! broken semantic property (a `Normal` verdict on a non-finite value, a frame not accounted
//! for, a parse that does not round-trip, a token that depends on how the stream was split).
//!
//! Each case's input depends only on `(seed, target, case index)`, never on what ran before,
//! so a finding is replayed by its case index alone, with any thread count.
//!
//! What cannot be caught in-process: a stack overflow or an out-of-memory abort kills the
//! runner (Rust aborts on both). Inputs are bounded (see each target's `MAX_*`), and the code
//! under test is heap-free (detector-core) or bounds its buffers (the tokenizer), so neither is
//! expected; a run that dies that way shows the target and the last case index on stderr only
//! if `--trace` was given.

pub mod corpus;
pub mod mutate;
pub mod runner;
pub mod targets;

pub use runner::{run_target, CampaignReport, Finding, RunOptions, TargetReport};
pub use targets::{all_targets, About, Target};

/// Lower-case hex of a byte string.
pub fn to_hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        use std::fmt::Write;
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// Bytes of a hex string (whitespace ignored); `None` for an odd length or a non-hex digit.
pub fn from_hex(text: &str) -> Option<Vec<u8>> {
    let digits: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    if !digits.len().is_multiple_of(2) {
        return None;
    }
    digits
        .chunks_exact(2)
        .map(|p| {
            let hi = char::from(p[0]).to_digit(16)?;
            let lo = char::from(p[1]).to_digit(16)?;
            Some((hi * 16 + lo) as u8)
        })
        .collect()
}

/// Whether this build checks integer overflow (a debug build, or
/// `CARGO_PROFILE_RELEASE_OVERFLOW_CHECKS=true`): without it an overflow in the kernels wraps
/// silently instead of being a finding.
pub fn overflow_checks_enabled() -> bool {
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let wrapped = std::panic::catch_unwind(|| {
        let x: u8 = std::hint::black_box(u8::MAX);
        std::hint::black_box(x + std::hint::black_box(1))
    })
    .is_err();
    std::panic::set_hook(prev);
    wrapped
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_round_trip() {
        let b = [0u8, 1, 0xAB, 0xFF];
        assert_eq!(to_hex(&b), "0001abff");
        assert_eq!(from_hex("00 01 AB ff").unwrap(), b);
        assert!(from_hex("0").is_none());
        assert!(from_hex("zz").is_none());
    }
}
