//! The int8 layers on x86-64's baseline SSE2 (`pmaddwd`), bit-identical to the portable kernels
//! ([`super::fully_connected_i8`], [`super::accumulate_i8`]) for every input.
//!
//! Blob format 4's lanes ([`crate::int8_weights`]: `w_even + 256 · w_odd` per row pair, inputs
//! in quads `(x0, x2)`, `(x1, x3)`) are 16-bit integers as they stand, so one `pmaddwd` of 8
//! raw lanes with 8 activations accumulates `S = A_even + 256 · A_odd` over 8 inputs, and one
//! of the lanes' sign-extended low bytes (`psllw` + `psraw` by 8) `A_even`; `A_odd = (S −
//! A_even) >> 8`, exact as the portable kernel's (the module header of [`super`]). The
//! compiler does not find this form in the portable loop (it vectorises that with 64-bit
//! loads and zero-interleaved lanes, ~4 instructions per MAC for the whole inference), so the
//! intrinsics spell it out: two row pairs (4 rows) per pass sharing the activation vectors,
//! 8 instructions per 16 MACs, one transposing horizontal sum per pass.
//!
//! The requantization takes a single-rounding form of TFLite's double rounding for shifts in
//! `[−31, −1]` ([`requantize_short`]); other shifts, zero points outside `[−128, 127]` and
//! shapes the portable kernel treats specially (short slices, widths outside `1..=128`) go to
//! the portable code, so no input can tell the two apart.
//!
//! The only `unsafe` is the call into the `#[target_feature(enable = "sse2")]` functions:
//! SSE2 is part of every x86-64 target, and this module is compiled only when the build has
//! it (`cfg(target_feature = "sse2")`). The vectors are built from and read back to byte
//! arrays (`_mm_set_epi64x`, `_mm_cvtsi128_si64`), so no pointer is dereferenced here.

use core::arch::x86_64::{
    __m128i, _mm_add_epi32, _mm_and_si128, _mm_cvtsi128_si64, _mm_madd_epi16, _mm_set_epi32,
    _mm_set_epi64x, _mm_setzero_si128, _mm_shuffle_epi32, _mm_shufflehi_epi16, _mm_shufflelo_epi16,
    _mm_slli_epi16, _mm_srai_epi16, _mm_srai_epi32, _mm_sub_epi32, _mm_unpackhi_epi32,
    _mm_unpackhi_epi64, _mm_unpackhi_epi8, _mm_unpacklo_epi32, _mm_unpacklo_epi64,
    _mm_unpacklo_epi8,
};

use super::Requant;
use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;
use crate::int8_weights;

/// Activation vectors of a layer: 8 lanes (two quads) each.
const VECTORS: usize = MAX_LAYER_WIDTH / 8;

/// The table that maps a requantized value's index (`v + 128`) back to `v`: a layer without an
/// activation table runs the same loop as one with.
static IDENTITY: [u8; LUT_LEN] = {
    let mut t = [0u8; LUT_LEN];
    let mut i = 0;
    while i < LUT_LEN {
        t[i] = (i as u8) ^ 0x80;
        i += 1;
    }
    t
};

/// `2^30 + 2^(30+e)` for `e` in `1..=31`: [`requantize_short`]'s rounding terms.
static ROUNDING: [i64; 32] = {
    let mut t = [0i64; 32];
    let mut e = 1;
    while e < 32 {
        t[e] = (1 << 30) + (1 << (30 + e));
        e += 1;
    }
    t
};

/// [`super::accumulate_i8`] on SSE2: the same `out` for every input.
pub fn accumulate(weights: &[u8], bias: &[u8], x: &[i8], out: &mut [i32]) {
    let n_out = out.len();
    if !takes(weights, bias, x, n_out) {
        return super::accumulate_i8(weights, bias, x, out);
    }
    let mut sums = [0i32; MAX_LAYER_WIDTH];
    // SAFETY: SSE2 is enabled for this build (the module's `cfg`), all `layer` needs.
    unsafe { layer(weights, x, n_out, &mut sums) };
    let (bias, _) = bias.as_chunks::<4>();
    for ((y, sum), b) in out.iter_mut().zip(sums).zip(bias) {
        *y = sum.wrapping_add(i32::from_le_bytes(*b));
    }
}

/// [`super::fully_connected_i8`] followed by [`super::apply_lut`] on SSE2: the same `out` for
/// every input.
pub fn fully_connected_i8_lut(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    let n_out = out.len();
    let in_range = |v: i32| (-128..=127).contains(&v);
    let (bias, mult, shift) = (
        rq.bias.as_chunks::<4>().0.get(..n_out),
        rq.multiplier.as_chunks::<4>().0.get(..n_out),
        rq.shift.get(..n_out),
    );
    let ok = in_range(rq.output_zero_point) && in_range(rq.output_min);
    let (true, true, Some(bias), Some(mult), Some(shift)) =
        (ok, takes(weights, rq.bias, x, n_out), bias, mult, shift)
    else {
        super::fully_connected_i8(weights, x, rq, out);
        return super::apply_lut(lut, out);
    };
    let (zp, min) = (rq.output_zero_point, rq.output_min);
    let table = lut.unwrap_or(&IDENTITY);
    let mut sums = [0i32; MAX_LAYER_WIDTH];
    // SAFETY: as in `accumulate`.
    unsafe { layer(weights, x, n_out, &mut sums) };
    let channels = sums.iter().zip(bias).zip(mult.iter().zip(shift));
    let outputs = out.iter_mut().zip(channels);
    // Every shift in [−31, −1] (bytes 0xE1..=0xFF; every calibrated layer's): one loop with
    // no per-channel test. The check is a branch-free fold, which the compiler vectorises.
    let short = shift
        .iter()
        .fold(0u8, |bad, s| bad | u8::from(s.wrapping_sub(0xE1) > 0x1E))
        == 0;
    if short {
        for (y, ((sum, b), (m, s))) in outputs {
            let acc = sum.wrapping_add(i32::from_le_bytes(*b));
            let e = -i32::from(*s as i8);
            // |r| ≤ 2^30 + 1 and zp, min in [−128, 127]: the reference's saturating add
            // cannot saturate here, and `max`, `min` are its clamp.
            let v = (requantize_short(acc, i32::from_le_bytes(*m), e) + zp)
                .max(min)
                .min(127);
            *y = table[usize::from(v as u8 ^ 0x80)] as i8;
        }
        return;
    }
    for (y, ((sum, b), (m, s))) in outputs {
        let acc = sum.wrapping_add(i32::from_le_bytes(*b));
        let (m, s) = (i32::from_le_bytes(*m), i32::from(*s as i8));
        let v = if (-31..=-1).contains(&s) {
            (requantize_short(acc, m, -s) + zp).max(min).min(127)
        } else {
            i32::from(super::requantize(acc, m, s, rq))
        };
        *y = table[usize::from(v as u8 ^ 0x80)] as i8;
    }
}

/// Whether the SSE2 path takes the layer: what the portable kernel computes for every output
/// (1..=`MAX_LAYER_WIDTH` inputs and outputs, the whole packed weights and one bias per output).
fn takes(weights: &[u8], bias: &[u8], x: &[i8], n_out: usize) -> bool {
    (1..=MAX_LAYER_WIDTH).contains(&x.len())
        && (1..=MAX_LAYER_WIDTH).contains(&n_out)
        && weights.len() >= int8_weights::packed_len(x.len(), n_out)
        && bias.len() >= 4 * n_out
}

/// `x / 2^e` of the high multiply, rounded as [`super::requantize`]'s short form, for `e` in
/// `1..=31`, in one rounding: `⌊(p + c + 2^(30+e)) / 2^(31+e)⌋` with `p = acc · m` and `c =
/// ±2^30` by the sign of `p`. Why it is the same: the short form is `⌈t / 2⌉` with `t = (x −
/// [x < 0]) >> (e − 1)` and `x = ⌊(p + 2^30) / 2^31⌋`, so `t = ⌊(p + 2^30 − 2^31·[x < 0]) /
/// 2^(30+e)⌋`; `[p < 0]` may stand for `[x < 0]` (they differ for `p` in `[−2^30, 0)`, where
/// `t` is 0 or −1 and `⌈t / 2⌉` is 0 either way), and `⌈t / 2⌉ = ⌊(t + 1) / 2⌋` folds into the
/// one floor. The saturation of `x` (`acc = m = i32::MIN`) changes `t` by one from an even
/// value to the odd one below it, which `⌈t / 2⌉` does not see. No `i64` step overflows.
#[inline(always)]
fn requantize_short(acc: i32, m: i32, e: i32) -> i32 {
    let p = i64::from(acc) * i64::from(m);
    let sign = (p >> 63) << 31;
    ((p + sign + ROUNDING[(e & 31) as usize]) >> ((31 + e) & 63)) as i32
}

/// The vector of 16 int8 inputs as 16-bit lanes in the quads' order: `(x0, x2, x1, x3, x4, x6,
/// x5, x7)`, then the same of `x8..x15`.
#[inline]
#[target_feature(enable = "sse2")]
fn widen(bytes: &[u8; 16]) -> [__m128i; 2] {
    let v = load(bytes);
    // Each byte into the high half of a lane, then arithmetic shifts: sign extension.
    let lanes = [
        _mm_srai_epi16::<8>(_mm_unpacklo_epi8(v, v)),
        _mm_srai_epi16::<8>(_mm_unpackhi_epi8(v, v)),
    ];
    // (0, 1, 2, 3) → (0, 2, 1, 3) in each half: 0xD8 = 0b11_01_10_00.
    lanes.map(|l| _mm_shufflehi_epi16::<0xD8>(_mm_shufflelo_epi16::<0xD8>(l)))
}

/// 16 bytes as a vector.
#[inline]
#[target_feature(enable = "sse2")]
fn load(bytes: &[u8; 16]) -> __m128i {
    let v = u128::from_le_bytes(*bytes);
    _mm_set_epi64x((v >> 64) as i64, v as i64)
}

/// 8 bytes as the low half of a vector (the high half zero); a shorter slice reads as zero.
#[inline]
#[target_feature(enable = "sse2")]
fn load_half(bytes: &[u8]) -> __m128i {
    let v = bytes.try_into().map_or(0, u64::from_le_bytes);
    _mm_set_epi64x(0, v as i64)
}

/// `S` and `A_even` partial sums of one row pair's 8 lanes against 8 activations.
#[inline]
#[target_feature(enable = "sse2")]
fn mac(w: __m128i, x: __m128i, s: &mut __m128i, even: &mut __m128i) {
    *s = _mm_add_epi32(*s, _mm_madd_epi16(w, x));
    let low = _mm_srai_epi16::<8>(_mm_slli_epi16::<8>(w));
    *even = _mm_add_epi32(*even, _mm_madd_epi16(low, x));
}

/// The sums of two row pairs from their partial sums: `[A_even, A_odd]` of the first pair,
/// then of the second.
#[inline]
#[target_feature(enable = "sse2")]
fn finish(s0: __m128i, e0: __m128i, s1: __m128i, e1: __m128i) -> [i32; 4] {
    // Transposing sums: [e0, s0, e0, s0] per half, then [Σe0, Σs0, Σe1, Σs1].
    let u0 = _mm_add_epi32(_mm_unpacklo_epi32(e0, s0), _mm_unpackhi_epi32(e0, s0));
    let u1 = _mm_add_epi32(_mm_unpacklo_epi32(e1, s1), _mm_unpackhi_epi32(e1, s1));
    let r = _mm_add_epi32(_mm_unpacklo_epi64(u0, u1), _mm_unpackhi_epi64(u0, u1));
    // (S − A_even) >> 8 in the odd lanes (the even ones become 0), A_even kept in the even.
    let d = _mm_srai_epi32::<8>(_mm_sub_epi32(r, _mm_shuffle_epi32::<0xA0>(r)));
    let keep = _mm_and_si128(r, _mm_set_epi32(0, -1, 0, -1));
    let v = _mm_add_epi32(d, keep);
    let (lo, hi) = (
        _mm_cvtsi128_si64(v),
        _mm_cvtsi128_si64(_mm_unpackhi_epi64(v, v)),
    );
    [lo as i32, (lo >> 32) as i32, hi as i32, (hi >> 32) as i32]
}

/// `sums[o] = Σ_i w[o, i]·x[i]` for `o` in `0..n_out` (and the padding row of an odd last
/// pair), for a layer [`takes`] accepts: the sums without the bias, exact (see [`super`]).
#[target_feature(enable = "sse2")]
fn layer(weights: &[u8], x: &[i8], n_out: usize, sums: &mut [i32; MAX_LAYER_WIDTH]) {
    let quads = int8_weights::quads(x.len());
    let stride = 8 * quads;
    // The activations, zero-padded to whole vectors: padded lanes multiply to 0 whatever the
    // padding bytes of the weights hold, as the portable kernel's zero-padded lanes do.
    let mut xs = [_mm_setzero_si128(); VECTORS];
    let (full, tail) = x.as_chunks::<16>();
    let (pairs, _) = xs.as_chunks_mut::<2>();
    for (v, chunk) in pairs.iter_mut().zip(full) {
        *v = widen(&chunk.map(|b| b as u8));
    }
    if let (false, Some(v)) = (tail.is_empty(), pairs.get_mut(full.len())) {
        let mut bytes = [0u8; 16];
        for (b, t) in bytes.iter_mut().zip(tail) {
            *b = *t as u8;
        }
        *v = widen(&bytes);
    }
    // Whole vectors of a pair's lanes, then, for an odd quad count, a half one.
    let (whole, half) = (quads / 2, quads % 2 == 1);
    let (xs, x_half) = xs.split_at(whole);
    let x_half = x_half.first().copied().unwrap_or(_mm_setzero_si128());
    let weights = weights
        .get(..int8_weights::packed_len(x.len(), n_out))
        .unwrap_or(&[]);
    let zero = _mm_setzero_si128();
    let mut rest = weights;
    let mut out = sums.as_chunks_mut::<4>().0.iter_mut();
    // Passes of four row pairs (8 rows), sharing each activation vector.
    while let (Some((block, r)), true) = (rest.split_at_checked(4 * stride), out.len() >= 2) {
        rest = r;
        let (w01, w23) = block.split_at(2 * stride);
        let ((w0, w1), (w2, w3)) = (w01.split_at(stride), w23.split_at(stride));
        let ((c0, t0), (c1, t1)) = (w0.as_chunks::<16>(), w1.as_chunks::<16>());
        let ((c2, t2), (c3, t3)) = (w2.as_chunks::<16>(), w3.as_chunks::<16>());
        let [mut s0, mut e0, mut s1, mut e1, mut s2, mut e2, mut s3, mut e3] = [zero; 8];
        let chunks = c0.iter().zip(c1).zip(c2.iter().zip(c3));
        for (((a, b), (c, d)), xv) in chunks.zip(xs) {
            mac(load(a), *xv, &mut s0, &mut e0);
            mac(load(b), *xv, &mut s1, &mut e1);
            mac(load(c), *xv, &mut s2, &mut e2);
            mac(load(d), *xv, &mut s3, &mut e3);
        }
        if half {
            mac(load_half(t0), x_half, &mut s0, &mut e0);
            mac(load_half(t1), x_half, &mut s1, &mut e1);
            mac(load_half(t2), x_half, &mut s2, &mut e2);
            mac(load_half(t3), x_half, &mut s3, &mut e3);
        }
        // The array first: a zip asks its first iterator first, and must not take a third
        // chunk of `out`.
        for (v, y) in [finish(s0, e0, s1, e1), finish(s2, e2, s3, e3)]
            .into_iter()
            .zip(&mut out)
        {
            *y = v;
        }
    }
    // Then a pass of two row pairs, then a last pair (rows 2p, 2p + 1), as they remain.
    if let Some((block, r)) = rest.split_at_checked(2 * stride) {
        rest = r;
        let Some(y) = out.next() else { return };
        let (w0, w1) = block.split_at(stride);
        let ((c0, t0), (c1, t1)) = (w0.as_chunks::<16>(), w1.as_chunks::<16>());
        let [mut s0, mut e0, mut s1, mut e1] = [zero; 4];
        for ((a, c), xv) in c0.iter().zip(c1).zip(xs) {
            mac(load(a), *xv, &mut s0, &mut e0);
            mac(load(c), *xv, &mut s1, &mut e1);
        }
        if half {
            mac(load_half(t0), x_half, &mut s0, &mut e0);
            mac(load_half(t1), x_half, &mut s1, &mut e1);
        }
        *y = finish(s0, e0, s1, e1);
    }
    if !rest.is_empty() {
        let Some(y) = out.next() else { return };
        let (c0, t0) = rest.as_chunks::<16>();
        let (mut s0, mut e0) = (zero, zero);
        for (a, xv) in c0.iter().zip(xs) {
            mac(load(a), *xv, &mut s0, &mut e0);
        }
        if half {
            mac(load_half(t0), x_half, &mut s0, &mut e0);
        }
        *y = finish(s0, e0, zero, zero);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    /// The layer both kernels run: packed bytes (any content), bias, requantization, table.
    #[derive(Debug, Clone)]
    struct Case {
        weights: Vec<u8>,
        x: Vec<i8>,
        bias: Vec<u8>,
        mult: Vec<u8>,
        shift: Vec<u8>,
        zp: i32,
        min: i32,
        lut: Option<[u8; LUT_LEN]>,
        n_out: usize,
    }

    fn le(v: &[i32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// Runs both kernels (both entry points) and says whether they agree.
    fn agree(c: &Case) -> Result<(), TestCaseError> {
        let rq = Requant {
            bias: &c.bias,
            multiplier: &c.mult,
            shift: &c.shift,
            output_zero_point: c.zp,
            output_min: c.min,
        };
        let (mut fast, mut slow) = (vec![0i8; c.n_out], vec![0i8; c.n_out]);
        fully_connected_i8_lut(&c.weights, &c.x, &rq, c.lut.as_ref(), &mut fast);
        super::super::fully_connected_i8(&c.weights, &c.x, &rq, &mut slow);
        super::super::apply_lut(c.lut.as_ref(), &mut slow);
        prop_assert_eq!(&fast, &slow);
        // The accumulators; outputs the portable kernel does not reach keep their value.
        let (mut fast, mut slow) = (vec![7i32; c.n_out], vec![7i32; c.n_out]);
        accumulate(&c.weights, &c.bias, &c.x, &mut fast);
        super::super::accumulate_i8(&c.weights, &c.bias, &c.x, &mut slow);
        prop_assert_eq!(&fast, &slow);
        Ok(())
    }

    prop_compose! {
        /// Shapes 1..=128 (odd widths, every remainder mod 4 and 8), packed lanes of weights in
        /// [−127, 127] or raw bytes, parameters in the loader's range or anywhere.
        fn case()(n_in in prop_oneof![1usize..=24, 1usize..=128], n_out in prop_oneof![1usize..=9, 1usize..=128],
                  raw in any::<bool>(), wide in any::<bool>(), extra in 0usize..=16)
            (w in proptest::collection::vec(-127i8..=127, n_in * n_out),
             bytes in proptest::collection::vec(any::<u8>(), int8_weights::packed_len(n_in, n_out) + extra),
             x in proptest::collection::vec(any::<i8>(), n_in),
             bias in proptest::collection::vec(if wide { i32::MIN..=i32::MAX } else { -100_000i32..=100_000 }, n_out),
             mult in proptest::collection::vec(if wide { i32::MIN..=i32::MAX } else { 1 << 30..=i32::MAX }, n_out),
             shift in proptest::collection::vec(if wide { -128i32..=127 } else { -31i32..=-1 }, n_out),
             zp in -128i32..=127, relu in any::<bool>(),
             lut in proptest::option::of(proptest::collection::vec(any::<u8>(), LUT_LEN)),
             n_in in Just(n_in), n_out in Just(n_out), raw in Just(raw))
            -> Case {
            let weights = if raw {
                bytes
            } else {
                let rm: Vec<u8> = w.iter().map(|v| *v as u8).collect();
                let mut packed = vec![0u8; int8_weights::packed_len(n_in, n_out)];
                int8_weights::pack(&rm, n_in, n_out, &mut packed).unwrap();
                packed
            };
            let shift = shift.iter().map(|s| *s as i8 as u8).collect();
            let lut = lut.map(|t| t.try_into().unwrap());
            Case { weights, x, bias: le(&bias), mult: le(&mult), shift, zp, min: if relu { zp } else { -128 }, lut, n_out }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]

        #[test]
        fn sse2_kernel_equals_portable(c in case()) {
            agree(&c)?;
        }

        #[test]
        fn short_requantization_in_one_rounding(acc in any::<i32>(), m in any::<i32>(), e in 1i32..=31) {
            prop_assert_eq!(requantize_short(acc, m, e),
                            super::super::divide_rounded(super::super::rounding_doubling_high(acc, m), e));
        }

        /// Short slices, widths outside the kernel's range, odd zero points: the portable
        /// kernel's results (the SSE2 path hands them over).
        #[test]
        fn sse2_kernel_equals_portable_on_odd_slices(mut c in case(), cut in 0usize..4, what in 0usize..5,
                                                      zp in prop_oneof![Just(-129), Just(128), Just(i32::MIN), Just(i32::MAX)]) {
            match what {
                0 => { let n = c.weights.len().saturating_sub(1 + cut); c.weights.truncate(n); }
                1 => { let n = c.bias.len().saturating_sub(1 + cut); c.bias.truncate(n); }
                2 => { let n = c.mult.len().saturating_sub(1 + cut); c.mult.truncate(n); }
                3 => { let n = c.shift.len().saturating_sub(1 + cut); c.shift.truncate(n); }
                _ => { c.zp = zp; c.min = zp.min(127); }
            }
            agree(&c)?;
        }
    }

    /// Accumulators, multipliers and shifts at the rounding and saturation corners; weights and
    /// inputs at their extremes; the widths around the vector and quad boundaries.
    #[test]
    fn sse2_kernel_equals_portable_on_edges() {
        let accs = [
            i32::MIN,
            i32::MIN + 1,
            -(1 << 30) - 1,
            -(1 << 30),
            -1,
            0,
            1,
            1 << 30,
            i32::MAX,
        ];
        let mults = [
            i32::MIN,
            i32::MIN + 1,
            -1,
            0,
            1,
            1 << 30,
            1_690_499_128,
            i32::MAX,
        ];
        for acc in accs {
            for m in mults {
                for s in [-128, -32, -31, -30, -8, -1, 0, 1, 30, 31, 127] {
                    for e in 1..=31 {
                        assert_eq!(
                            requantize_short(acc, m, e),
                            super::super::divide_rounded(
                                super::super::rounding_doubling_high(acc, m),
                                e
                            )
                        );
                    }
                    // A 1-input layer whose accumulator is `acc`: weight 0, bias `acc`.
                    for (zp, min) in [(0, -128), (-128, -128), (127, -128), (5, 5), (-7, 127)] {
                        let c = Case {
                            weights: vec![0; 8],
                            x: vec![1],
                            bias: le(&[acc]),
                            mult: le(&[m]),
                            shift: vec![s as i8 as u8],
                            zp,
                            min,
                            lut: None,
                            n_out: 1,
                        };
                        agree(&c).unwrap();
                    }
                }
            }
        }
        for n_in in [
            1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 19, 31, 32, 33, 38, 63, 64, 127, 128,
        ] {
            for n_out in [1, 2, 3, 4, 5, 6, 7, 63, 64, 128] {
                for (w, x) in [(127i8, 127i8), (-127, -128), (127, -128), (-127, 127)] {
                    let rm = vec![w as u8; n_in * n_out];
                    let mut weights = vec![0u8; int8_weights::packed_len(n_in, n_out)];
                    int8_weights::pack(&rm, n_in, n_out, &mut weights).unwrap();
                    let c = Case {
                        weights,
                        x: vec![x; n_in],
                        bias: le(&vec![-3; n_out]),
                        mult: le(&vec![1 << 30; n_out]),
                        shift: vec![(-12i8) as u8; n_out],
                        zp: -3,
                        min: -128,
                        lut: None,
                        n_out,
                    };
                    agree(&c).unwrap();
                }
            }
        }
    }
}
