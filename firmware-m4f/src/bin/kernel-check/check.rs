//! One stored layer through the kernel this target runs, the portable kernel and the `i64`
//! reference (plain or with the activation table, and through the fused loop where
//! `FusedRequant::check` admits it), compared output for output; and the byte helpers the
//! cases build layers with.

use core::fmt::Write as _;

use cortex_m_semihosting::hio;
use detector_core::blob::LUT_LEN;
use detector_core::int8_weights;
use detector_core::kernels::{
    accumulate_i8, accumulate_i8_on_target, accumulate_reference, apply_lut, fully_connected_i8,
    fully_connected_i8_fused_on_target, fully_connected_i8_lut_on_target,
    fully_connected_i8_on_target, fully_connected_i8_packed_reference,
    fully_connected_i8_reference, FusedRequant, Requant,
};

use crate::{Tally, MAX_IN};

/// A layer as calibrated, for the reference: row-major weights, the plain bias (in `rq`) and
/// the input zero point.
pub(crate) struct Calibrated<'a> {
    pub(crate) weights: &'a [u8],
    pub(crate) zero_point: i32,
    pub(crate) rq: Requant<'a>,
}

/// One stored layer (packed `weights`, folded bias in `rq`) through the on-target kernel, the
/// portable kernel and the reference (of `calibrated` when given, else of the packed lanes),
/// compared output for output; and with the activation table `lut`, the on-target kernel that
/// applies it in its requantization loop against the reference followed by the table.
#[allow(clippy::too_many_arguments)]
pub(crate) fn check(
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
pub(crate) fn word(bytes: &[u8], i: usize) -> i32 {
    match bytes.get(4 * i..4 * i + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// Little-endian words into a byte buffer; returns the bytes written.
pub(crate) fn put_words(dst: &mut [u8], words: impl Iterator<Item = i32>) -> usize {
    let mut n = 0;
    for (chunk, w) in dst.chunks_exact_mut(4).zip(words) {
        chunk.copy_from_slice(&w.to_le_bytes());
        n += 4;
    }
    n
}

/// A table that tells every index apart: `lut[i] = 255 − i`.
pub(crate) static REVERSED: [u8; LUT_LEN] = {
    let mut t = [0u8; LUT_LEN];
    let mut i = 0;
    while i < LUT_LEN {
        t[i] = 255 - i as u8;
        i += 1;
    }
    t
};
