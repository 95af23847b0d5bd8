//! Mutation primitives shared by the targets: byte-level edits, interesting numbers, and the
//! text snippets (multi-byte UTF-8, invalid UTF-8, delimiters, odd whitespace) that line
//! parsers trip over.

use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// f32 values that break arithmetic: NaNs (two payloads and signs), infinities, subnormals,
/// signed zeros, the extremes, and values at int32/int16 conversion edges.
pub const SPECIAL_F32: [f32; 22] = [
    f32::NAN,
    -f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MIN_POSITIVE,
    -f32::MIN_POSITIVE,
    1e-40,  // subnormal
    -1e-45, // smallest negative subnormal
    1e-7,   // below the normalisation std floor
    0.0,
    -0.0,
    f32::MAX,
    f32::MIN,
    1e30,
    -1e30,
    1e19,
    2_147_483_648.0, // 2^31: one past i32::MAX
    -2_147_483_904.0,
    32_768.0,
    65_504.0,
    1.0,
    -1.0,
];

/// A NaN with a random payload (quiet or signalling), either sign.
pub fn random_nan(rng: &mut ChaCha8Rng) -> f32 {
    let payload = rng.random_range(1u32..(1 << 23));
    let sign = if rng.random_bool(0.5) { 1u32 << 31 } else { 0 };
    f32::from_bits(sign | 0x7F80_0000 | payload)
}

/// A special f32 (see [`SPECIAL_F32`]), sometimes a random-payload NaN.
pub fn special_f32(rng: &mut ChaCha8Rng) -> f32 {
    if rng.random_bool(0.1) {
        random_nan(rng)
    } else {
        *SPECIAL_F32.choose(rng).unwrap_or(&f32::NAN)
    }
}

/// Any f32 bit pattern.
pub fn any_f32(rng: &mut ChaCha8Rng) -> f32 {
    f32::from_bits(rng.random())
}

/// int32 values at the edges of the arithmetic the kernels do.
pub const INTERESTING_I32: [i32; 16] = [
    0,
    1,
    -1,
    i32::MIN,
    i32::MAX,
    1 << 30,
    (1 << 30) - 1,
    -(1 << 30),
    127,
    -128,
    255,
    256,
    32_767,
    -32_768,
    65_535,
    -65_536,
];

/// An interesting int32.
pub fn interesting_i32(rng: &mut ChaCha8Rng) -> i32 {
    *INTERESTING_I32.choose(rng).unwrap_or(&0)
}

/// Text snippets for line and token parsers.
pub const SNIPPETS: [&str; 24] = [
    "\u{e9}",
    "\u{1F600}",
    "\u{FFFD}",
    "\u{a0}",
    "\u{3000}",
    "\u{200b}",
    "\u{0}",
    "\t",
    "\r",
    "\n",
    "\r\n",
    "<",
    ">",
    "<<",
    ">>",
    "< >",
    " ",
    "   ",
    "#",
    "##",
    ".",
    "+",
    "-",
    "0x",
];

/// Byte sequences that are not UTF-8: overlong, lone continuation, 0xFF, truncated,
/// surrogate, beyond U+10FFFF.
pub const INVALID_UTF8: [&[u8]; 7] = [
    &[0xC0, 0x80],
    &[0x80],
    &[0xFF],
    &[0xE2, 0x82],
    &[0xED, 0xA0, 0x80],
    &[0xF4, 0x90, 0x80, 0x80],
    &[0xF0, 0x9F, 0x98],
];

/// Inserts `what` at a random position.
pub fn insert_at_random(rng: &mut ChaCha8Rng, data: &mut Vec<u8>, what: &[u8]) {
    let at = rng.random_range(0..=data.len());
    data.splice(at..at, what.iter().copied());
}

/// One random text snippet or invalid sequence, inserted or overwriting.
pub fn text_edit(rng: &mut ChaCha8Rng, data: &mut Vec<u8>) {
    let what: Vec<u8> = if rng.random_bool(0.75) {
        SNIPPETS.choose(rng).unwrap_or(&" ").as_bytes().to_vec()
    } else {
        INVALID_UTF8.choose(rng).unwrap_or(&&[0xFF][..]).to_vec()
    };
    if data.is_empty() || rng.random_bool(0.6) {
        insert_at_random(rng, data, &what);
    } else {
        let at = rng.random_range(0..data.len());
        let end = (at + what.len()).min(data.len());
        data.splice(at..end, what);
    }
}

/// One generic byte-level mutation, keeping the length at most `max_len`. `other` is a donor
/// for splicing.
pub fn byte_edit(rng: &mut ChaCha8Rng, data: &mut Vec<u8>, other: &[u8], max_len: usize) {
    let len = data.len();
    match rng.random_range(0..12) {
        // Flip one bit.
        0 if len > 0 => {
            let i = rng.random_range(0..len);
            data[i] ^= 1 << rng.random_range(0..8);
        }
        // A random byte.
        1 if len > 0 => {
            let i = rng.random_range(0..len);
            data[i] = rng.random();
        }
        // An interesting byte.
        2 if len > 0 => {
            let i = rng.random_range(0..len);
            data[i] = *[0u8, 0xFF, 0x7F, 0x80, 0x01, 0xFE]
                .choose(rng)
                .unwrap_or(&0);
        }
        // An interesting 32-bit word.
        3 if len >= 4 => {
            let i = rng.random_range(0..=len - 4);
            let w = if rng.random_bool(0.5) {
                interesting_i32(rng).to_le_bytes()
            } else {
                special_f32(rng).to_le_bytes()
            };
            data[i..i + 4].copy_from_slice(&w);
        }
        // Delete a range.
        4 if len > 0 => {
            let i = rng.random_range(0..len);
            let n = rng.random_range(1..=(len - i).min(64));
            data.drain(i..i + n);
        }
        // Duplicate a range.
        5 if len > 0 => {
            let i = rng.random_range(0..len);
            let n = rng.random_range(1..=(len - i).min(64));
            let piece = data[i..i + n].to_vec();
            insert_at_random(rng, data, &piece);
        }
        // Truncate.
        6 if len > 0 => {
            let n = rng.random_range(0..len);
            data.truncate(n);
        }
        // Extend with random bytes.
        7 => {
            let n = rng.random_range(1..=32);
            for _ in 0..n {
                data.push(rng.random());
            }
        }
        // Splice a piece of the donor in.
        8 if !other.is_empty() => {
            let i = rng.random_range(0..other.len());
            let n = rng.random_range(1..=(other.len() - i).min(256));
            if len > 0 && rng.random_bool(0.5) {
                let at = rng.random_range(0..len);
                let end = (at + n).min(len);
                data.splice(at..end, other[i..i + n].iter().copied());
            } else {
                insert_at_random(rng, data, &other[i..i + n]);
            }
        }
        // Swap two bytes.
        9 if len > 1 => {
            let (a, b) = (rng.random_range(0..len), rng.random_range(0..len));
            data.swap(a, b);
        }
        // Add or subtract a small number.
        10 if len > 0 => {
            let i = rng.random_range(0..len);
            data[i] = data[i].wrapping_add(
                rng.random_range(1..=16u8)
                    .wrapping_mul(if rng.random_bool(0.5) { 1 } else { 0xFF }),
            );
        }
        // Text edit.
        _ => text_edit(rng, data),
    }
    data.truncate(max_len);
}

/// Applies 1 to `max_edits` (biased towards few) byte edits.
pub fn byte_edits(
    rng: &mut ChaCha8Rng,
    data: &mut Vec<u8>,
    other: &[u8],
    max_edits: usize,
    max_len: usize,
) {
    let n = 1
        + (rng.random_range(0..max_edits.max(1)) * rng.random_range(0..max_edits.max(1)))
            / max_edits.max(1);
    for _ in 0..n {
        byte_edit(rng, data, other, max_len);
    }
}

/// Words that protocol and log fields are made of, and their edge cases.
pub const WORDS: [&str; 40] = [
    "0",
    "00",
    "000",
    "7FF",
    "800",
    "FFF",
    "1FFFFFFF",
    "20000000",
    "FFFFFFFF",
    "100000000",
    "1ABCDEF0",
    "8",
    "9",
    "F",
    "10",
    "ff",
    "2a",
    "+1",
    "-1",
    "0x12",
    "1.5",
    ".5",
    "1.",
    "1..2",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999",
    "1e3",
    "send",
    "frame",
    "open",
    "rawmode",
    "echo",
    "error",
    "hi",
    "ok",
    "R",
    "#",
    "\u{e9}",
    "\u{0663}",
];

/// A random hex word of 0 to 12 digits, mixed case.
pub fn hex_word(rng: &mut ChaCha8Rng) -> String {
    let n = rng.random_range(0..=12);
    (0..n)
        .map(|_| *b"0123456789abcdefABCDEF".choose(rng).unwrap_or(&b'0') as char)
        .collect()
}

/// One word-level edit of a `< … >` line or a log line: a word replaced (edge-case
/// numbers, random hex, keywords, multi-byte characters), inserted, dropped or repeated; a
/// separator changed (tab, several spaces, a non-ASCII space); a delimiter dropped or added
/// inside. Falls back to a byte edit now and then.
pub fn word_edit(rng: &mut ChaCha8Rng, line: &mut String) {
    let mut words: Vec<String> = line.split(' ').map(str::to_string).collect();
    let n = words.len();
    let i = rng.random_range(0..n.max(1));
    let new_word = |rng: &mut ChaCha8Rng| -> String {
        match rng.random_range(0..3) {
            0 => hex_word(rng),
            1 => WORDS.choose(rng).unwrap_or(&"0").to_string(),
            _ => {
                let w = WORDS.choose(rng).unwrap_or(&"0").to_string();
                let s = SNIPPETS.choose(rng).unwrap_or(&" ");
                let at = rng.random_range(0..=w.len());
                if w.is_char_boundary(at) {
                    format!("{}{s}{}", &w[..at], &w[at..])
                } else {
                    format!("{w}{s}")
                }
            }
        }
    };
    match rng.random_range(0..9) {
        0..=2 if n > 0 => words[i] = new_word(rng),
        3 => {
            let w = new_word(rng);
            words.insert(rng.random_range(0..=n), w);
        }
        4 if n > 0 => {
            words.remove(i);
        }
        5 if n > 0 => {
            let w = words[i].clone();
            words.insert(i, w);
        }
        6 => {
            let sep = *["\t", "  ", "\u{a0}", "\u{3000}", "", "\n", "\r"]
                .choose(rng)
                .unwrap_or(&" ");
            let mut out = String::new();
            for (k, w) in words.iter().enumerate() {
                if k > 0 {
                    out.push_str(if k == i { sep } else { " " });
                }
                out.push_str(w);
            }
            *line = out;
            return;
        }
        7 => {
            // A delimiter dropped or added inside.
            let d = *["<", ">", "(", ")", "#", "."].choose(rng).unwrap_or(&"<");
            if let Some(pos) = line.find(d) {
                if rng.random_bool(0.5) {
                    line.replace_range(pos..pos + d.len(), "");
                    return;
                }
            }
            if n > 0 {
                let w = &mut words[i];
                let at = rng.random_range(0..=w.len());
                if w.is_char_boundary(at) {
                    w.insert_str(at, d);
                }
            }
        }
        _ => {
            let mut bytes = std::mem::take(line).into_bytes();
            byte_edit(rng, &mut bytes, b"< frame 181 1.0 00 >", 4096);
            *line = String::from_utf8_lossy(&bytes).into_owned();
            return;
        }
    }
    *line = words.join(" ");
}

/// One of `lines`, word-edited 0–5 times, sometimes byte-edited against another of them, at
/// most `max_len` bytes, appended to `out` (the socketcand message parsers' inputs).
pub fn mutated_line(rng: &mut ChaCha8Rng, lines: &[String], max_len: usize, out: &mut Vec<u8>) {
    let mut line = lines.choose(rng).cloned().unwrap_or_default();
    for _ in 0..rng.random_range(0..=5) {
        word_edit(rng, &mut line);
    }
    let mut bytes = line.into_bytes();
    if rng.random_bool(0.1) {
        let donor = lines.choose(rng).cloned().unwrap_or_default();
        byte_edits(rng, &mut bytes, donor.as_bytes(), 4, max_len);
    }
    bytes.truncate(max_len);
    out.extend_from_slice(&bytes);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn edits_respect_the_length_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..10_000 {
            let mut v: Vec<u8> = (0..rng.random_range(0..100))
                .map(|_| rng.random())
                .collect();
            byte_edits(&mut rng, &mut v, b"donor bytes", 8, 120);
            assert!(v.len() <= 120);
        }
    }
}
