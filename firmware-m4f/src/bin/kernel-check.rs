//! The int8 kernels' bit-exactness check, run on the emulated core by `scripts/mcu.sh`.
//!
//! Holds the kernel the int8 encoder runs on this target (`kernels::*_on_target`: the DSP
//! extension's SXTB16/SMLAD kernel on the Cortex-M4F, the portable one on a Cortex-M0) to the
//! portable kernel (`fully_connected_i8`, `accumulate_i8`) and to the plain `i64` references,
//! output for output. The kernels read the blob's layout (`detector_core::int8_weights`: row
//! pairs in 16-bit lanes, the input zero point folded into the bias); the reference of a
//! random layer reads it as calibrated (row-major weights, the plain bias and zero point), so
//! the layout and the folding (done here by `int8_weights::pack` and `folded_bias`) are
//! checked with the kernels; a shipped layer's reference decodes its lanes one by one
//! (`fully_connected_i8_packed_reference`). The cases:
//! - random layers from a xorshift RNG: 1..=128 inputs (odd widths, fewer than 4, every
//!   remainder mod 4 and 8), 1..=70 outputs (every remainder mod 4: the DSP kernel's 4-row
//!   passes and its last 1–3 rows), weights in [-127, 127] packed at every alignment (a
//!   misaligned one takes the portable path) with and without bytes after the last pair, any
//!   input zero point, biases small or anywhere in `i32`, multipliers and shifts in the blob
//!   loader's range or anywhere in `i32` / `i8`, ReLU or not;
//! - edge layers whose accumulator is a chosen value (`i32::MIN`, `−1`, `2^30`, …) against edge
//!   multipliers and shifts (the requantization's saturation and rounding corners);
//! - every layer of the shipped int8 blobs, on random inputs;
//!
//! each case also through the activation-table variant (`fully_connected_i8_lut_on_target`,
//! whose DSP path applies the table in its requantization loop) against the reference followed
//! by the table: a random table per random layer, the blob layers' own tables; and, wherever
//! `FusedRequant::check` admits the case, through the fused loop the encoder's hidden layers
//! take (`fully_connected_i8_fused_on_target`), with and without the table, into buffers that
//! start as the complement of the expected outputs. Two more sets: the fused loop's corners
//! (biases at its limit against the largest sums, every shift it takes, edge multipliers), and
//! the whole encoder on this target (`infer_accumulators`) against the same pass through the
//! portable kernels, on random observations of each shipped int8 blob.
//!
//! Prints `#kernel-check dsp=<0|1> cases=<n> outputs=<n> mismatches=<n> fused=<n>` (and the
//! first mismatches) and exits through semihosting with status 0 only if there were none.
#![no_std]
#![no_main]

use core::fmt::Write as _;
use core::panic::PanicInfo;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use detector_core::blob::LUT_LEN;
use detector_core::encoder::requant_of;
use detector_core::int8_weights;
use detector_core::kernels::{
    accumulate_i8, accumulate_i8_on_target, accumulate_reference, apply_lut, fully_connected_i8,
    fully_connected_i8_fused_on_target, fully_connected_i8_lut_on_target,
    fully_connected_i8_on_target, fully_connected_i8_packed_reference,
    fully_connected_i8_reference, FusedRequant, Requant, DSP_KERNELS, FUSED_BIAS_LIMIT,
};
use detector_core::{ModelBlob, RewardEncoder};

include!("../common.rs");

/// 4-byte alignment for the embedded blobs.
#[repr(C, align(4))]
struct Aligned<T: ?Sized>(T);

static BLOBS: [(&str, &Aligned<[u8]>); 4] = [
    (
        "door_int8",
        &Aligned(*include_bytes!("../../../models/detector/door_int8.blob")),
    ),
    (
        "lift_int8",
        &Aligned(*include_bytes!("../../../models/detector/lift_int8.blob")),
    ),
    (
        "door_int8_per_tensor",
        &Aligned(*include_bytes!(
            "../../../models/detector/door_int8_per_tensor.blob"
        )),
    ),
    (
        "lift_int8_per_tensor",
        &Aligned(*include_bytes!(
            "../../../models/detector/lift_int8_per_tensor.blob"
        )),
    ),
];

const RANDOM_LAYERS: u32 = 1500;
const INPUTS_PER_BLOB_LAYER: u32 = 40;
const MAX_IN: usize = 128;
const MAX_OUT: usize = 70;
/// Room for the largest packed layer, 3 bytes of misalignment and 16 bytes after the last pair.
const WEIGHT_BYTES: usize = int8_weights::packed_len(MAX_IN, MAX_OUT) + 3 + 16;

/// xorshift32.
struct Rng(u32);

impl Rng {
    fn next(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }
    /// Uniform in `lo..=hi` (small ranges; the modulo bias does not matter here).
    fn range(&mut self, lo: i32, hi: i32) -> i32 {
        lo + (self.next() % (hi - lo + 1) as u32) as i32
    }
    fn coin(&mut self) -> bool {
        self.next() & 1 == 1
    }
}

struct Tally {
    cases: u32,
    outputs: u32,
    mismatches: u32,
    /// Cases whose parameters pass `FusedRequant::check`, so also run through the fused loop.
    fused: u32,
}

/// A layer as calibrated, for the reference: row-major weights, the plain bias (in `rq`) and
/// the input zero point.
struct Calibrated<'a> {
    weights: &'a [u8],
    zero_point: i32,
    rq: Requant<'a>,
}

/// One stored layer (packed `weights`, folded bias in `rq`) through the on-target kernel, the
/// portable kernel and the reference (of `calibrated` when given, else of the packed lanes),
/// compared output for output; and with the activation table `lut`, the on-target kernel that
/// applies it in its requantization loop against the reference followed by the table.
#[allow(clippy::too_many_arguments)]
fn check(
    out: &mut hio::HostStream,
    tally: &mut Tally,
    what: &str,
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    calibrated: Option<&Calibrated<'_>>,
    n_out: usize,
    lut: &[u8; LUT_LEN],
) {
    let n_in = x.len();
    let mut target = [0i8; MAX_IN];
    let mut portable = [0i8; MAX_IN];
    let mut reference = [0i8; MAX_IN];
    fully_connected_i8_on_target(weights, x, rq, &mut target[..n_out]);
    fully_connected_i8(weights, x, rq, &mut portable[..n_out]);
    let mut acc_target = [0i32; MAX_IN];
    let mut acc_portable = [0i32; MAX_IN];
    let mut acc_reference = [0i32; MAX_IN];
    accumulate_i8_on_target(weights, rq.bias, x, &mut acc_target[..n_out]);
    accumulate_i8(weights, rq.bias, x, &mut acc_portable[..n_out]);
    match calibrated {
        Some(c) => {
            fully_connected_i8_reference(
                c.weights,
                x,
                c.zero_point,
                &c.rq,
                &mut reference[..n_out],
            );
            let mut x_off = [0i16; MAX_IN];
            for (o, v) in x_off.iter_mut().zip(x) {
                *o = (i32::from(*v) - c.zero_point) as i16;
            }
            accumulate_reference(
                c.weights,
                c.rq.bias,
                &x_off[..n_in],
                &mut acc_reference[..n_out],
            );
        }
        None => {
            fully_connected_i8_packed_reference(weights, x, rq, &mut reference[..n_out]);
            for (o, a) in acc_reference.iter_mut().enumerate().take(n_out) {
                let mut acc = i64::from(word(rq.bias, o));
                for (i, xi) in x.iter().enumerate() {
                    let w = int8_weights::weight(weights, n_in, n_out, o, i);
                    acc += i64::from(w) * i64::from(*xi);
                }
                *a = acc as i32;
            }
        }
    }
    let mut target_lut = [0i8; MAX_IN];
    let mut reference_lut = reference;
    fully_connected_i8_lut_on_target(weights, x, rq, Some(lut), &mut target_lut[..n_out]);
    apply_lut(Some(lut), &mut reference_lut[..n_out]);
    // The fused loop, where the encoder would take it: with and without the table, into
    // buffers that hold the complement of the expected outputs, so an output left unwritten
    // is a mismatch.
    let mut fused = reference.map(|v| !v);
    let mut fused_lut = reference_lut.map(|v| !v);
    if let Some(f) = FusedRequant::check(rq, n_out) {
        tally.fused += 1;
        fully_connected_i8_fused_on_target(weights, x, rq, None, &mut fused[..n_out], Some(f));
        fully_connected_i8_fused_on_target(
            weights,
            x,
            rq,
            Some(lut),
            &mut fused_lut[..n_out],
            Some(f),
        );
    } else {
        fused = reference;
        fused_lut = reference_lut;
    }
    tally.cases += 1;
    for o in 0..n_out {
        tally.outputs += 1;
        let (t, p, r, f) = (target[o], portable[o], reference[o], fused[o]);
        let (at, ap, ar) = (acc_target[o], acc_portable[o], acc_reference[o]);
        let (lt, lr, lf) = (target_lut[o], reference_lut[o], fused_lut[o]);
        if t != p || t != r || f != r || at != ap || at != ar || lt != lr || lf != lr {
            tally.mismatches += 1;
            if tally.mismatches <= 10 {
                let _ = writeln!(
                    out,
                    "#mismatch {what} n_in={n_in} n_out={n_out} o={o} out={t}/{p}/{r} fused={f} acc={at}/{ap}/{ar} lut={lt}/{lr} fused_lut={lf}"
                );
            }
        }
    }
}

/// The little-endian `i32` at element `i` of a byte slice (0 past its end).
fn word(bytes: &[u8], i: usize) -> i32 {
    match bytes.get(4 * i..4 * i + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// Little-endian words into a byte buffer; returns the bytes written.
fn put_words(dst: &mut [u8], words: impl Iterator<Item = i32>) -> usize {
    let mut n = 0;
    for (chunk, w) in dst.chunks_exact_mut(4).zip(words) {
        chunk.copy_from_slice(&w.to_le_bytes());
        n += 4;
    }
    n
}

fn random_layers(out: &mut hio::HostStream, tally: &mut Tally, rng: &mut Rng) {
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

/// A table that tells every index apart: `lut[i] = 255 − i`.
static REVERSED: [u8; LUT_LEN] = {
    let mut t = [0u8; LUT_LEN];
    let mut i = 0;
    while i < LUT_LEN {
        t[i] = 255 - i as u8;
        i += 1;
    }
    t
};

/// Accumulators set to edge values (one zero weight, the bias is the accumulator) against edge
/// multipliers and shifts, every combination.
fn edge_layers(out: &mut hio::HostStream, tally: &mut Tally) {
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
fn fused_edge_layers(out: &mut hio::HostStream, tally: &mut Tally) {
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

/// The whole int8 forward pass: the encoder as it runs on this target (its layers through
/// `*_on_target`, the fused loop where `FusedRequant` admits them) against the same pass
/// through the portable kernels, on random observations: the last layer's accumulators must
/// be equal.
fn blob_encoders(out: &mut hio::HostStream, tally: &mut Tally, rng: &mut Rng) {
    for (name, blob) in BLOBS.iter() {
        let Ok(encoder) = RewardEncoder::from_bytes(&blob.0) else {
            let _ = writeln!(out, "#error blob {name} refused");
            tally.mismatches += 1;
            return;
        };
        let b: &ModelBlob<'_> = encoder.blob();
        let n = usize::from(b.meta.input_dim);
        let Some((last, hidden)) = b.layers.split_last() else {
            continue;
        };
        for _ in 0..INPUTS_PER_BLOB_LAYER {
            let mut obs = [0f32; MAX_IN];
            // Around the normal range and far outside it (inputs that quantize to the ends).
            let spread = [3_000, 30_000, 3_000_000][rng.range(0, 2) as usize];
            for v in obs.iter_mut().take(n) {
                *v = (rng.range(-spread, spread) as f32) / 1000.0;
            }
            let Some(target) = encoder.infer_accumulators(&obs[..n]) else {
                let _ = writeln!(out, "#error {name}: observation refused");
                tally.mismatches += 1;
                continue;
            };
            let mut a = [0i8; MAX_IN];
            let mut c = [0i8; MAX_IN];
            let q = b.meta.input_quant;
            for (i, x) in a.iter_mut().enumerate().take(n) {
                let v = (obs[i] - word_f32(b.meta.norm_mean, i)) / word_f32(b.meta.norm_std, i);
                *x = detector_core::quant::quantize_i8(v, q.scale, q.zero_point);
            }
            let mut width = n;
            for layer in hidden {
                let o = usize::from(layer.out_dim);
                fully_connected_i8(layer.weights, &a[..width], &requant_of(layer), &mut c[..o]);
                apply_lut(<&[u8; LUT_LEN]>::try_from(layer.lut).ok(), &mut c[..o]);
                a = c;
                width = o;
            }
            let mut portable = [0i32; 2];
            accumulate_i8(last.weights, last.bias, &a[..width], &mut portable);
            tally.cases += 1;
            tally.outputs += 2;
            if target != portable {
                tally.mismatches += 1;
                if tally.mismatches <= 10 {
                    let _ = writeln!(out, "#mismatch encoder {name} acc={target:?}/{portable:?}");
                }
            }
        }
    }
}

/// The little-endian `f32` at element `i` of a byte slice (0 past its end).
fn word_f32(bytes: &[u8], i: usize) -> f32 {
    f32::from_bits(word(bytes, i) as u32)
}

fn blob_layers(out: &mut hio::HostStream, tally: &mut Tally, rng: &mut Rng) -> bool {
    for (name, blob) in BLOBS.iter() {
        let Ok(encoder) = RewardEncoder::from_bytes(&blob.0) else {
            let _ = writeln!(out, "#error blob {name} refused");
            return false;
        };
        let b: &ModelBlob<'_> = encoder.blob();
        for layer in b.layers.iter() {
            let (n_in, n_out) = (usize::from(layer.in_dim), usize::from(layer.out_dim));
            // The last layer has accumulators only (empty requantization fields): a stand-in
            // requantization (×2^-21) keeps its int8 comparison meaningful too.
            let rq = (!layer.multiplier.is_empty()).then(|| requant_of(layer));
            let mut mult = [0u8; 4 * MAX_IN];
            let mut shift = [0u8; MAX_IN];
            put_words(&mut mult, core::iter::repeat_n(1 << 30, n_out));
            for s in shift.iter_mut().take(n_out) {
                *s = (-20i8) as u8;
            }
            let unit = Requant {
                bias: layer.bias,
                multiplier: &mult[..4 * n_out],
                shift: &shift[..n_out],
                output_zero_point: 0,
                output_min: -128,
            };
            let rq = rq.unwrap_or(unit);
            // The layer's own activation table (ELU/tanh), or the distinguishing one.
            let lut = <&[u8; LUT_LEN]>::try_from(layer.lut).unwrap_or(&REVERSED);
            let mut x = [0i8; MAX_IN];
            for _ in 0..INPUTS_PER_BLOB_LAYER {
                for v in x.iter_mut().take(n_in) {
                    *v = rng.next() as i8;
                }
                check(
                    out,
                    tally,
                    name,
                    layer.weights,
                    &x[..n_in],
                    &rq,
                    None,
                    n_out,
                    lut,
                );
            }
        }
    }
    true
}

#[entry]
fn main() -> ! {
    let ok = match hio::hstdout() {
        Ok(mut out) => {
            let mut tally = Tally {
                cases: 0,
                outputs: 0,
                mismatches: 0,
                fused: 0,
            };
            let mut rng = Rng(0x2545_F491);
            random_layers(&mut out, &mut tally, &mut rng);
            edge_layers(&mut out, &mut tally);
            fused_edge_layers(&mut out, &mut tally);
            let blobs_ok = blob_layers(&mut out, &mut tally, &mut rng);
            blob_encoders(&mut out, &mut tally, &mut rng);
            let _ = writeln!(
                out,
                "#kernel-check dsp={} cases={} outputs={} mismatches={} fused={}",
                u8::from(DSP_KERNELS),
                tally.cases,
                tally.outputs,
                tally.mismatches,
                tally.fused
            );
            blobs_ok && tally.mismatches == 0
        }
        Err(()) => false,
    };
    exit(ok)
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    if let Ok(mut out) = hio::hstdout() {
        match info.location() {
            Some(l) => {
                let _ = writeln!(out, "#panic at {}:{}", l.file(), l.line());
            }
            None => {
                let _ = writeln!(out, "#panic");
            }
        }
    }
    exit(false)
}
