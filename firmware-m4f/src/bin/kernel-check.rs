//! The int8 kernels' bit-exactness check, run on the emulated core by `scripts/mcu.sh`.
//!
//! Holds the kernel the int8 encoder runs on this target (`kernels::*_on_target`: the DSP
//! extension's SXTB16/SMLAD kernel on the Cortex-M4F, the portable one on a Cortex-M0) to the
//! portable kernel (`*_offset`) and to the plain `i64` reference (`*_reference`), output for
//! output, on
//! - random layers from a xorshift RNG: 1..=128 inputs (odd widths, fewer than 4, every
//!   remainder mod 8), 1..=70 outputs, weight slices at every alignment with and without bytes
//!   after the last row, any input zero point, biases small or anywhere in `i32`, multipliers
//!   and shifts in the blob loader's range or anywhere in `i32` / `i8`, ReLU or not;
//! - edge layers whose accumulator is a chosen value (`i32::MIN`, `−1`, `2^30`, …) against edge
//!   multipliers and shifts (the requantization's saturation and rounding corners);
//! - every layer of the shipped int8 blobs, on random inputs;
//!
//! each case also through the activation-table variant (`fully_connected_i8_lut_on_target`,
//! whose DSP path applies the table in its requantization loop) against the reference followed
//! by the table: a random table per random layer, the blob layers' own tables.
//!
//! Prints `#kernel-check dsp=<0|1> cases=<n> outputs=<n> mismatches=<n>` (and the first
//! mismatches) and exits through semihosting with status 0 only if there were none.
#![no_std]
#![no_main]

use core::fmt::Write as _;
use core::panic::PanicInfo;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use detector_core::blob::LUT_LEN;
use detector_core::encoder::requant_of;
use detector_core::kernels::{
    accumulate_offset, accumulate_on_target, accumulate_reference, apply_lut,
    fully_connected_i8_lut_on_target, fully_connected_i8_offset, fully_connected_i8_on_target,
    fully_connected_i8_reference, Requant, DSP_KERNELS,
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
/// Room for the largest layer, 3 bytes of misalignment and 16 bytes after the last row.
const WEIGHT_BYTES: usize = MAX_IN * MAX_OUT + 3 + 16;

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
}

/// One layer through the three kernels, compared output for output; and with the activation
/// table `lut`, the on-target kernel that applies it in its requantization loop against the
/// portable kernel and the reference followed by the table.
#[allow(clippy::too_many_arguments)]
fn check(
    out: &mut hio::HostStream,
    tally: &mut Tally,
    what: &str,
    weights: &[u8],
    x: &[i8],
    zp: i32,
    rq: &Requant<'_>,
    n_out: usize,
    lut: &[u8; LUT_LEN],
) {
    let mut target = [0i8; MAX_IN];
    let mut portable = [0i8; MAX_IN];
    let mut reference = [0i8; MAX_IN];
    fully_connected_i8_on_target(weights, x, zp, rq, &mut target[..n_out]);
    fully_connected_i8_offset(weights, x, zp, rq, &mut portable[..n_out]);
    fully_connected_i8_reference(weights, x, zp, rq, &mut reference[..n_out]);
    let mut target_lut = [0i8; MAX_IN];
    let mut reference_lut = reference;
    fully_connected_i8_lut_on_target(weights, x, zp, rq, Some(lut), &mut target_lut[..n_out]);
    apply_lut(Some(lut), &mut reference_lut[..n_out]);
    let mut acc_target = [0i32; MAX_IN];
    let mut acc_portable = [0i32; MAX_IN];
    let mut acc_reference = [0i32; MAX_IN];
    accumulate_on_target(weights, rq.bias, x, zp, &mut acc_target[..n_out]);
    accumulate_offset(weights, rq.bias, x, zp, &mut acc_portable[..n_out]);
    let mut x_off = [0i16; MAX_IN];
    for (o, v) in x_off.iter_mut().zip(x) {
        *o = (i32::from(*v) - zp) as i16;
    }
    accumulate_reference(
        weights,
        rq.bias,
        &x_off[..x.len()],
        &mut acc_reference[..n_out],
    );
    tally.cases += 1;
    for o in 0..n_out {
        tally.outputs += 1;
        let (t, p, r) = (target[o], portable[o], reference[o]);
        let (at, ap, ar) = (acc_target[o], acc_portable[o], acc_reference[o]);
        let (lt, lr) = (target_lut[o], reference_lut[o]);
        if t != p || t != r || at != ap || at != ar || lt != lr {
            tally.mismatches += 1;
            if tally.mismatches <= 10 {
                let _ = writeln!(
                    out,
                    "#mismatch {what} n_in={} n_out={n_out} o={o} out={t}/{p}/{r} acc={at}/{ap}/{ar} lut={lt}/{lr}",
                    x.len()
                );
            }
        }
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
    let mut wbuf = [0u8; WEIGHT_BYTES];
    let mut bias = [0u8; 4 * MAX_OUT];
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
        let len = n_in * n_out + extra;
        for b in wbuf.iter_mut().skip(misalign).take(len) {
            *b = rng.next() as u8;
        }
        for v in x.iter_mut().take(n_in) {
            *v = rng.next() as i8;
        }
        let zp = rng.range(-128, 127);
        let wide_bias = rng.coin();
        put_words(
            &mut bias,
            (0..n_out).map(|_| {
                if wide_bias {
                    rng.next() as i32
                } else {
                    rng.range(-100_000, 100_000)
                }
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
        for s in shift.iter_mut().take(n_out) {
            *s = if wild {
                rng.next() as u8
            } else {
                rng.range(-31, 0) as i8 as u8
            };
        }
        let out_zp = rng.range(-128, 127);
        let rq = Requant {
            bias: &bias[..4 * n_out],
            multiplier: &mult[..4 * n_out],
            shift: &shift[..n_out],
            output_zero_point: out_zp,
            output_min: if rng.coin() { out_zp } else { -128 },
        };
        check(
            out,
            tally,
            "random",
            &wbuf[misalign..misalign + len],
            &x[..n_in],
            zp,
            &rq,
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
                // One input and zero weights (one byte per row): the bias is the accumulator.
                check(
                    out,
                    tally,
                    "edge",
                    &[0; ACCS.len()],
                    &[3],
                    0,
                    &rq,
                    ACCS.len(),
                    &REVERSED,
                );
            }
        }
    }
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
                    layer.input_zero_point,
                    &rq,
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
            };
            let mut rng = Rng(0x2545_F491);
            random_layers(&mut out, &mut tally, &mut rng);
            edge_layers(&mut out, &mut tally);
            let blobs_ok = blob_layers(&mut out, &mut tally, &mut rng);
            let _ = writeln!(
                out,
                "#kernel-check dsp={} cases={} outputs={} mismatches={}",
                u8::from(DSP_KERNELS),
                tally.cases,
                tally.outputs,
                tally.mismatches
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
