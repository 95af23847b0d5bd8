//! The synthetic layers: random ones (every width and remainder, every alignment, biases,
//! multipliers and shifts tame or anywhere), edge accumulators against edge requantizations,
//! and the fused loop's corners.

use core::fmt::Write as _;

use cortex_m_semihosting::hio;
use detector_core::blob::LUT_LEN;
use detector_core::int8_weights;
use detector_core::kernels::{Requant, FUSED_BIAS_LIMIT};

use crate::check::{check, put_words, word, Calibrated, REVERSED};
use crate::{Aligned, Rng, Tally, MAX_IN, MAX_OUT, RANDOM_LAYERS, WEIGHT_BYTES};

pub(crate) fn random_layers(out: &mut hio::HostStream, tally: &mut Tally, rng: &mut Rng) {
    // Word-aligned, so that offset 0 takes the DSP path (the others test the fallback).
    let mut wbuf = Aligned([0u8; WEIGHT_BYTES]);
    let wbuf = &mut wbuf.0;
    let mut row_major = [0u8; MAX_IN * MAX_OUT];
    let mut bias = [0u8; 4 * MAX_OUT];
    let mut folded = [0u8; 4 * MAX_OUT];
    let mut mult = [0u8; 4 * MAX_OUT];
    let mut shift = [0u8; MAX_OUT];
    let mut x = [0i8; MAX_IN];
    let mut lut = [0u8; LUT_LEN];
    for case in 0..RANDOM_LAYERS {
        for v in lut.iter_mut() {
            *v = rng.next() as u8;
        }
        // Half the layers narrow (every small width and remainder), half anywhere up to 128.
        let n_in = if case % 2 == 0 {
            rng.range(1, 24)
        } else {
            rng.range(1, MAX_IN as i32)
        } as usize;
        let n_out = rng.range(1, MAX_OUT as i32) as usize;
        let misalign = (case % 4) as usize;
        let extra = if rng.coin() {
            0
        } else {
            rng.range(1, 16) as usize
        };
        let packed = int8_weights::packed_len(n_in, n_out);
        let len = packed + extra;
        let rm = &mut row_major[..n_in * n_out];
        for b in rm.iter_mut() {
            // [-127, 127]: the symmetric int8 weights `int8_weights::pack` takes.
            *b = (rng.next() as i8).max(-127) as u8;
        }
        let rm = &row_major[..n_in * n_out];
        if int8_weights::pack(rm, n_in, n_out, &mut wbuf[misalign..misalign + packed]).is_err() {
            let _ = writeln!(out, "#error pack refused a random layer");
            tally.mismatches += 1;
            continue;
        }
        for b in wbuf.iter_mut().skip(misalign + packed).take(extra) {
            *b = rng.next() as u8;
        }
        for v in x.iter_mut().take(n_in) {
            *v = rng.next() as i8;
        }
        let zp = rng.range(-128, 127);
        // Anywhere in i32, small, or up to the fused loop's limit (which the folding of the
        // zero point below can still push past).
        let bias_kind = rng.next() % 3;
        put_words(
            &mut bias,
            (0..n_out).map(|_| match bias_kind {
                0 => rng.next() as i32,
                1 => rng.range(-100_000, 100_000),
                _ => rng.range(-FUSED_BIAS_LIMIT, FUSED_BIAS_LIMIT),
            }),
        );
        let wild = case % 5 == 0;
        put_words(
            &mut mult,
            (0..n_out).map(|_| {
                if wild {
                    rng.next() as i32
                } else {
                    (0x4000_0000 | (rng.next() & 0x3FFF_FFFF)) as i32
                }
            }),
        );
        // Shift 0 in a third of the tame layers (the fused loop's check refuses it).
        let top_shift = if case % 3 == 0 { 0 } else { -1 };
        for s in shift.iter_mut().take(n_out) {
            *s = if wild {
                rng.next() as u8
            } else {
                rng.range(-31, top_shift) as i8 as u8
            };
        }
        put_words(
            &mut folded,
            (0..n_out).map(|o| {
                let row = &rm[o * n_in..(o + 1) * n_in];
                int8_weights::folded_bias(word(&bias, o), row, zp)
            }),
        );
        let out_zp = rng.range(-128, 127);
        let plain = Requant {
            bias: &bias[..4 * n_out],
            multiplier: &mult[..4 * n_out],
            shift: &shift[..n_out],
            output_zero_point: out_zp,
            output_min: if rng.coin() { out_zp } else { -128 },
        };
        let stored = Requant {
            bias: &folded[..4 * n_out],
            ..plain
        };
        let calibrated = Calibrated {
            weights: rm,
            zero_point: zp,
            rq: plain,
        };
        check(
            out,
            tally,
            "random",
            &wbuf[misalign..misalign + len],
            &x[..n_in],
            &stored,
            Some(&calibrated),
            n_out,
            &lut,
        );
    }
}

/// Accumulators set to edge values (one zero weight, the bias is the accumulator) against edge
/// multipliers and shifts, every combination.
pub(crate) fn edge_layers(out: &mut hio::HostStream, tally: &mut Tally) {
    const ACCS: [i32; 12] = [
        i32::MIN,
        i32::MIN + 1,
        -(1 << 30) - 1,
        -(1 << 30),
        -12345,
        -1,
        0,
        1,
        12345,
        1 << 30,
        (1 << 30) + 1,
        i32::MAX,
    ];
    const MULTS: [i32; 7] = [i32::MIN, -1, 0, 1, 1 << 30, 1_690_499_128, i32::MAX];
    const SHIFTS: [i8; 12] = [-128, -32, -31, -30, -8, -1, 0, 1, 8, 30, 31, 127];
    let mut bias = [0u8; 4 * ACCS.len()];
    put_words(&mut bias, ACCS.iter().copied());
    for m in MULTS {
        let mut mult = [0u8; 4 * ACCS.len()];
        put_words(&mut mult, core::iter::repeat_n(m, ACCS.len()));
        for s in SHIFTS {
            let shift = [s as u8; ACCS.len()];
            for (zp_out, min) in [(0, -128), (-128, -128), (127, -128), (5, 5), (-7, 127)] {
                let rq = Requant {
                    bias: &bias,
                    multiplier: &mult,
                    shift: &shift,
                    output_zero_point: zp_out,
                    output_min: min,
                };
                // One input and zero weights: the bias is the accumulator (zero point 0, so the
                // folded bias is the plain one).
                let calibrated = Calibrated {
                    weights: &[0; ACCS.len()],
                    zero_point: 0,
                    rq,
                };
                check(
                    out,
                    tally,
                    "edge",
                    &Aligned([0u8; int8_weights::packed_len(1, ACCS.len())]).0,
                    &[3],
                    &rq,
                    Some(&calibrated),
                    ACCS.len(),
                    &REVERSED,
                );
            }
        }
    }
}

/// The fused loop's corners: accumulators at its limits (biases at ±`FUSED_BIAS_LIMIT` plus
/// the largest sums, 128 inputs of ±128 against weights of ±127), every shift it takes,
/// edge multipliers, with and without the table, every output zero point corner.
pub(crate) fn fused_edge_layers(out: &mut hio::HostStream, tally: &mut Tally) {
    const N_IN: usize = 128;
    const BIASES: [i32; 8] = [
        -FUSED_BIAS_LIMIT,
        FUSED_BIAS_LIMIT,
        -FUSED_BIAS_LIMIT + 1,
        FUSED_BIAS_LIMIT - 1,
        -1,
        0,
        1,
        -(1 << 21),
    ];
    const MULTS: [i32; 6] = [i32::MIN, -1, 0, 1 << 30, 1_690_499_128, i32::MAX];
    let n_out = BIASES.len();
    let mut row_major = [0u8; N_IN * BIASES.len()];
    let mut packed = Aligned([0u8; int8_weights::packed_len(N_IN, BIASES.len())]);
    let mut bias = [0u8; 4 * BIASES.len()];
    put_words(&mut bias, BIASES.iter().copied());
    for (sign, x) in [(1i8, -128i8), (-1, -128), (1, 127), (0, 0)] {
        // Rows alternate the sign so both rows of a pair reach the extremes.
        for (k, w) in row_major.iter_mut().enumerate() {
            let row_sign = if (k / N_IN).is_multiple_of(2) {
                sign
            } else {
                -sign
            };
            *w = (127 * row_sign) as u8;
        }
        if int8_weights::pack(&row_major, N_IN, n_out, &mut packed.0).is_err() {
            let _ = writeln!(out, "#error pack refused a fused edge layer");
            tally.mismatches += 1;
            return;
        }
        let xs = [x; N_IN];
        for m in MULTS {
            let mut mult = [0u8; 4 * BIASES.len()];
            put_words(&mut mult, core::iter::repeat_n(m, n_out));
            for s in -31i8..=-1 {
                let shift = [s as u8; BIASES.len()];
                for zp_out in [0, -128, 127, 5] {
                    let rq = Requant {
                        bias: &bias,
                        multiplier: &mult,
                        shift: &shift,
                        output_zero_point: zp_out,
                        output_min: -128,
                    };
                    // Zero point 0: the folded bias is the plain one.
                    let calibrated = Calibrated {
                        weights: &row_major,
                        zero_point: 0,
                        rq,
                    };
                    check(
                        out,
                        tally,
                        "fused-edge",
                        &packed.0,
                        &xs,
                        &rq,
                        Some(&calibrated),
                        n_out,
                        &REVERSED,
                    );
                }
            }
        }
    }
}
