//! The int8 weight layout of blob format 4: two rows per 16-bit lane, row pair after row pair.
//!
//! An int8 layer's weights are stored so that the Cortex-M4's `SMLAD` and x86's `pmaddwd` read
//! them as they are, with no unpacking on the host side of a multiply (after CMSIS-NN's
//! `arm_fully_connected_s8`, whose kernels interleave rows so one word load feeds several output
//! channels; no code taken from it):
//!
//! - **Row pairs in 16-bit lanes.** Rows `2p` and `2p + 1` share one signed 16-bit lane per
//!   input `i`: `lane = w[2p, i] + 256 · w[2p + 1, i]`. Its low byte is `w[2p, i]` as a byte
//!   (sign-extending it gives the even row back, one `SXTB16` for two lanes); the lane itself
//!   times the input accumulates `A_even + 256 · A_odd`, so both rows come out of one
//!   `SXTB16` and two `SMLAD`s per two lanes (4 MACs), `A_odd = (S − A_even) / 256` exact (the
//!   sums stay below 2^30: see [`crate::kernels`]). An odd last row is paired with a zero row.
//!   The lane must fit in `i16`, which every weight in TFLite's symmetric range
//!   `[−127, 127]` does; [`pack`] refuses −128. Any lane decodes to some pair of weights
//!   ([`weight`]: the odd row's may reach 128), so no blob content makes a kernel misbehave.
//! - **Input quads, lanes in the order `(i0, i2)`, `(i1, i3)`.** Inputs are grouped in fours
//!   (the last quad zero-padded) and each quad of a row pair is two 32-bit words: lanes for
//!   inputs `(4q, 4q + 2)`, then `(4q + 1, 4q + 3)`, the order `SXTB16` and `SXTB16 …, ROR #8`
//!   produce from 4 int8 activations, so the kernels pack the activations in one pass.
//! - **Pair after pair.** A pair's `8 · Q` bytes (`Q` quads) are contiguous, so one pair is
//!   one plain 16-bit dot product over its lanes (two, with the even row's sign-extended
//!   low bytes): the loop the compiler vectorises on x86 (`pmaddwd`), and `LDRD`s of 8 bytes
//!   on the M4, whose kernel runs two pairs (4 rows) per pass from two pointers. (Blocks of
//!   two pairs interleaved quad by quad would save the M4 one load per 16 MACs, but the
//!   compiler then vectorises across quads with gathers on x86: measured 2.8 instructions per
//!   MAC for the loop alone.)
//!
//! ```text
//! byte offset of (pair p, quad q, word k, lane l), Q quads:  8 · Q · p  +  8q  +  4k  +  2l
//! lane (k, l) of quad q holds input 4q + k + 2l
//! ```
//!
//! The layer's bias is stored with the input zero point folded in, `b[o] − zp_in · Σ_i w[o, i]`
//! (mod 2^32, [`folded_bias`]), so the kernels multiply the raw int8 activations: no offset
//! work in any loop. [`pack`] lays out row-major weights; the host writes blobs through it
//! (`owned`), and the emulator's kernel check lays out its random layers with it.

/// Row pairs of a layer with `out_dim` outputs (an odd last row pairs with a zero row).
pub const fn pairs(out_dim: usize) -> usize {
    out_dim.div_ceil(2)
}

/// Input quads of a layer with `in_dim` inputs (the last one zero-padded).
pub const fn quads(in_dim: usize) -> usize {
    in_dim.div_ceil(4)
}

/// Bytes of a layer's packed weights: 8 per row pair and input quad.
pub const fn packed_len(in_dim: usize, out_dim: usize) -> usize {
    8 * pairs(out_dim) * quads(in_dim)
}

/// Byte offset of the lane that holds rows `2·(o / 2)` and `2·(o / 2) + 1` at input `i`.
pub const fn lane_offset(in_dim: usize, out_dim: usize, o: usize, i: usize) -> usize {
    let _ = out_dim; // the offset does not depend on it: pairs are stored one after the other
    let (p, q, k) = (o / 2, i / 4, i % 4);
    8 * quads(in_dim) * p + 8 * q + 4 * (k % 2) + 2 * (k / 2)
}

/// The weight `w[o, i]` of packed weights (0 for a lane outside `packed`): the lane's low byte
/// sign-extended for an even row, `(lane − that) / 256` for an odd one.
pub fn weight(packed: &[u8], in_dim: usize, out_dim: usize, o: usize, i: usize) -> i32 {
    let at = lane_offset(in_dim, out_dim, o, i);
    let Some(&[lo, hi]) = packed.get(at..at + 2) else {
        return 0;
    };
    let even = i32::from(lo as i8);
    if o.is_multiple_of(2) {
        even
    } else {
        (i32::from(i16::from_le_bytes([lo, hi])) - even) >> 8
    }
}

/// Why row-major weights could not be laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PackError {
    /// A weight of −128: outside TFLite's symmetric int8 weight range, and in an odd row a
    /// lane that does not fit in `i16`.
    WeightOutOfRange { row: usize, column: usize },
    /// The row-major weights are not `in_dim · out_dim` bytes, or the output not
    /// [`packed_len`].
    Length { expected: usize, found: usize },
}

impl core::fmt::Display for PackError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PackError::WeightOutOfRange { row, column } => write!(
                f,
                "int8 weight [{row}, {column}] is -128, outside the symmetric range [-127, 127]"
            ),
            PackError::Length { expected, found } => {
                write!(f, "weights are {found} bytes, expected {expected}")
            }
        }
    }
}

/// Lays out row-major int8 weights (`out_dim` rows of `in_dim`) into `out`
/// ([`packed_len`] bytes), padding with zeros.
pub fn pack(
    row_major: &[u8],
    in_dim: usize,
    out_dim: usize,
    out: &mut [u8],
) -> Result<(), PackError> {
    if row_major.len() != in_dim * out_dim {
        return Err(PackError::Length {
            expected: in_dim * out_dim,
            found: row_major.len(),
        });
    }
    if out.len() != packed_len(in_dim, out_dim) {
        return Err(PackError::Length {
            expected: packed_len(in_dim, out_dim),
            found: out.len(),
        });
    }
    if let Some(k) = row_major.iter().position(|w| *w as i8 == i8::MIN) {
        return Err(PackError::WeightOutOfRange {
            row: k / in_dim.max(1),
            column: k % in_dim.max(1),
        });
    }
    out.fill(0);
    let w = |o: usize, i: usize| {
        if o < out_dim {
            i32::from(row_major[o * in_dim + i] as i8)
        } else {
            0
        }
    };
    for p in 0..pairs(out_dim) {
        for i in 0..in_dim {
            let lane = (w(2 * p, i) + 256 * w(2 * p + 1, i)) as i16;
            let at = lane_offset(in_dim, out_dim, 2 * p, i);
            out[at..at + 2].copy_from_slice(&lane.to_le_bytes());
        }
    }
    Ok(())
}

/// A row's bias with the input zero point folded in: `bias − zp · Σ_i row[i]` (mod 2^32, as
/// the kernels' sums are), so that `folded + Σ w·x = bias + Σ w·(x − zp)` for every input.
pub fn folded_bias(bias: i32, row: &[u8], input_zero_point: i32) -> i32 {
    let sum = row.iter().map(|w| i32::from(*w as i8)).sum::<i32>();
    bias.wrapping_sub(input_zero_point.wrapping_mul(sum))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_5x3_layer_in_literal_bytes() {
        // w[o, i] = 10·o + i + 1 for 5 inputs, 3 outputs, except w[1, 2] = −127.
        let mut rm = [0u8; 15];
        for o in 0..3 {
            for i in 0..5 {
                rm[o * 5 + i] = (10 * o + i + 1) as u8;
            }
        }
        rm[7] = (-127i8) as u8;
        let mut out = [0xAAu8; 32];
        pack(&rm, 5, 3, &mut out).unwrap();
        // Two pairs (rows 0+1, 2+zero) of two quads each.
        // Pair 0, quad 0: lanes (i0, i2) = (1 + 256·11, 3 + 256·(−127)), (i1, i3) = (2 + 256·12, 4 + 256·14);
        // quad 1: input 4 only, then padding. Pair 1 (row 2 and a zero row) likewise.
        let lane = |v: i32| (v as i16).to_le_bytes();
        let mut expect = std::vec::Vec::new();
        for v in [1 + 256 * 11, 3 - 256 * 127, 2 + 256 * 12, 4 + 256 * 14] {
            expect.extend_from_slice(&lane(v));
        }
        for v in [5 + 256 * 15, 0, 0, 0, 21, 23, 22, 24, 25, 0, 0, 0] {
            expect.extend_from_slice(&lane(v));
        }
        assert_eq!(out.as_slice(), expect.as_slice());
        assert_eq!(&out[..8], &[0x01, 0x0B, 0x03, 0x81, 0x02, 0x0C, 0x04, 0x0E]);
        for o in 0..3 {
            for i in 0..5 {
                assert_eq!(weight(&out, 5, 3, o, i), i32::from(rm[o * 5 + i] as i8));
            }
        }
        assert_eq!(weight(&out, 5, 3, 3, 0), 0, "the padding row reads 0");
    }

    #[test]
    fn pairs_one_after_the_other() {
        // 6 rows = 3 pairs of 2 quads (16 bytes each); row 5 shares pair 2 with row 4.
        assert_eq!(packed_len(5, 6), 48);
        assert_eq!(lane_offset(5, 6, 0, 0), 0);
        assert_eq!(lane_offset(5, 6, 3, 0), 16);
        assert_eq!(lane_offset(5, 6, 4, 4), 32 + 8);
        assert_eq!(lane_offset(5, 6, 5, 3), 32 + 4 + 2);
    }

    #[test]
    fn every_lane_decodes_and_round_trips() {
        for lane in i16::MIN..=i16::MAX {
            let b = lane.to_le_bytes();
            let (even, odd) = (weight(&b, 1, 2, 0, 0), weight(&b, 1, 2, 1, 0));
            assert!((-128..=127).contains(&even) && (-128..=128).contains(&odd));
            assert_eq!(even + 256 * odd, i32::from(lane));
        }
        let rm: std::vec::Vec<u8> = (-127i8..=127).flat_map(|a| [a as u8, (-a) as u8]).collect();
        let mut out = std::vec![0u8; packed_len(2, 255)];
        pack(&rm, 2, 255, &mut out).unwrap();
        for o in 0..255 {
            for i in 0..2 {
                assert_eq!(weight(&out, 2, 255, o, i), i32::from(rm[2 * o + i] as i8));
            }
        }
    }

    #[test]
    fn minus_128_and_wrong_lengths_are_refused() {
        let mut out = [0u8; 8];
        assert_eq!(
            pack(&[1, 2, 0x80, 4], 2, 2, &mut out),
            Err(PackError::WeightOutOfRange { row: 1, column: 0 })
        );
        assert_eq!(
            pack(&[1, 2, 3], 2, 2, &mut out),
            Err(PackError::Length {
                expected: 4,
                found: 3
            })
        );
    }

    #[test]
    fn folding_the_zero_point_keeps_every_sum() {
        let row = [5u8, (-7i8) as u8, 127];
        let x = [-128i32, 3, 127];
        for zp in [-128, -1, 0, 13, 127] {
            for bias in [i32::MIN, -5, 0, 1 << 30, i32::MAX] {
                let offset: i64 = row
                    .iter()
                    .zip(x)
                    .map(|(w, x)| i64::from(*w as i8) * i64::from(x - zp))
                    .sum();
                let raw: i32 = row
                    .iter()
                    .zip(x)
                    .map(|(w, x)| i32::from(*w as i8) * x)
                    .sum();
                assert_eq!(
                    folded_bias(bias, &row, zp).wrapping_add(raw),
                    (i64::from(bias) + offset) as i32
                );
            }
        }
    }
}
