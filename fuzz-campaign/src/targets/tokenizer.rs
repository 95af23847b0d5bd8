//! `tokenizer`: can-link's socketcand `Tokenizer` on a mutated byte stream of real
//! protocol lines, pushed in random chunks; every token it yields goes to both message
//! parsers.
//!
//! Input: `[u16 LE chunk length][chunk]…`, the stream as the TCP reads delivered it.
//!
//! Seeds: a client's and a server's real lines (python-can's sends, `format_send`,
//! `format_frame`, greetings, errors), concatenated with and without whitespace. Mutations:
//! byte edits, random bytes, multi-byte and invalid UTF-8, oversize tokens (up to 8 × the
//! token limit), `<` and `>` inside tokens, unterminated tokens, splices; then a random
//! chunking (down to one byte per read).
//!
//! Oracle: no panic; every token starts with `<`, ends with `>`, holds no other delimiter and
//! at most `MAX_TOKEN` bytes; the tokens, the discarded count and the examined count are the
//! same whatever the chunking (compared with the whole stream pushed at once); every byte
//! is examined once; after draining the tokenizer holds less than `MAX_TOKEN` bytes.

use can_link::socketcand::protocol::{
    parse_client_message, parse_server_message, Tokenizer, MAX_TOKEN,
};
use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{About, Reader, Target, Violation};
use crate::corpus::{client_lines, server_lines};
use crate::mutate::{byte_edits, insert_at_random, text_edit};

/// Longest stream generated.
pub const MAX_STREAM: usize = 16 * 1024;

/// The tokenizer target.
#[derive(Default)]
pub struct TokenizerTarget;

impl TokenizerTarget {
    /// The target.
    pub fn new() -> Self {
        Self
    }
}

static ABOUT: About = About {
    name: "tokenizer",
    description: "socketcand Tokenizer on mutated real protocol streams in random chunks, tokens into both parsers",
    outcomes: &[
    "no token",
    "tokens, none parsed",
    "tokens parsed by a parser",
],
};

/// Runs the tokenizer over `chunks`: the tokens, and (discarded, examined).
fn tokenize<'a>(
    chunks: impl Iterator<Item = &'a [u8]>,
) -> Result<(Vec<String>, u64, u64), Violation> {
    let mut t = Tokenizer::new();
    let mut tokens = Vec::new();
    for c in chunks {
        t.push(c);
        while let Some(tok) = t.next_token() {
            tokens.push(tok);
        }
        if t.buffered() >= MAX_TOKEN {
            return Err(Violation(format!(
                "the tokenizer holds {} bytes after draining",
                t.buffered()
            )));
        }
    }
    Ok((tokens, t.discarded(), t.examined()))
}

impl Target for TokenizerTarget {
    fn about(&self) -> &'static About {
        &ABOUT
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        let mut lines = client_lines(rng);
        lines.extend(server_lines(rng));
        let mut wire = Vec::new();
        for _ in 0..rng.random_range(1..=24) {
            let line = lines.choose(rng).map(String::as_str).unwrap_or("< hi >");
            wire.extend_from_slice(line.as_bytes());
            match rng.random_range(0..4) {
                0 => {}
                1 => wire.push(b' '),
                2 => wire.push(b'\n'),
                _ => wire.extend_from_slice(b"junk"),
            }
        }
        let edits = rng.random_range(0..=6);
        for _ in 0..edits {
            match rng.random_range(0..6) {
                0 => {
                    // An oversize token, terminated or not.
                    let n = rng.random_range(MAX_TOKEN - 4..8 * MAX_TOKEN);
                    let b = *b"a <>\xC3".choose(rng).unwrap_or(&b'a');
                    let mut piece = vec![b'<'];
                    piece.extend(std::iter::repeat_n(if b == b'<' { b'x' } else { b }, n));
                    if rng.random_bool(0.6) {
                        piece.push(b'>');
                    }
                    insert_at_random(rng, &mut wire, &piece);
                }
                1 => {
                    let d = if rng.random_bool(0.5) { b"<" } else { b">" };
                    insert_at_random(rng, &mut wire, d);
                }
                2 => text_edit(rng, &mut wire),
                _ => {
                    let donor = lines
                        .choose(rng)
                        .map(|l| l.as_bytes().to_vec())
                        .unwrap_or_default();
                    byte_edits(rng, &mut wire, &donor, 4, MAX_STREAM);
                }
            }
        }
        wire.truncate(MAX_STREAM);
        // Chunking: one read, a few, or byte by byte.
        let mut at = 0;
        let style = rng.random_range(0..4);
        while at < wire.len() {
            let n = match style {
                0 => wire.len() - at,
                1 => 1,
                2 => rng.random_range(1..=16),
                _ => rng.random_range(1..=600),
            }
            .min(wire.len() - at)
            .min(u16::MAX as usize);
            out.extend_from_slice(&(n as u16).to_le_bytes());
            out.extend_from_slice(&wire[at..at + n]);
            at += n;
        }
    }

    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        let mut r = Reader::new(input);
        let mut chunks = Vec::new();
        while let Some(n) = r.u16() {
            let n = usize::from(n).min(r.remaining());
            chunks.push(r.take(n).unwrap_or(&[]));
        }
        let whole: Vec<u8> = chunks.concat();
        let (tokens, discarded, examined) = tokenize(chunks.iter().copied())?;
        let (tokens1, discarded1, examined1) = tokenize(std::iter::once(&whole[..]))?;
        if tokens != tokens1 {
            return Err(Violation(format!(
                "the tokens depend on the chunking: {tokens:?} vs in one read {tokens1:?}"
            )));
        }
        if (discarded, examined) != (discarded1, examined1) {
            return Err(Violation(format!(
                "discarded/examined depend on the chunking: {discarded}/{examined} vs {discarded1}/{examined1}"
            )));
        }
        if examined != whole.len() as u64 {
            return Err(Violation(format!(
                "{examined} bytes examined of {} pushed",
                whole.len()
            )));
        }
        let mut parsed = false;
        for t in &tokens {
            let b = t.as_bytes();
            if b.len() < 2 || b[0] != b'<' || b[b.len() - 1] != b'>' {
                return Err(Violation(format!("token {t:?} is not < … >")));
            }
            let inner = &b[1..b.len() - 1];
            if inner.iter().any(|c| *c == b'<' || *c == b'>') {
                return Err(Violation(format!("token {t:?} holds a delimiter inside")));
            }
            if b.len() > MAX_TOKEN {
                return Err(Violation(format!("token of {} bytes > MAX_TOKEN", b.len())));
            }
            parsed |= parse_client_message(t).is_ok();
            parsed |= parse_server_message(t).is_ok();
        }
        Ok(match (tokens.is_empty(), parsed) {
            (true, _) => 0,
            (false, false) => 1,
            (false, true) => 2,
        })
    }
}
