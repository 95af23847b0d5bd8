//! The shipped int8 blobs (embedded at build time): every layer of each through
//! [`check`](crate::check::check), and each whole encoder as it runs on this target against the
//! same pass through the portable kernels.

use core::fmt::Write as _;

use cortex_m_semihosting::hio;
use detector_core::blob::LUT_LEN;
use detector_core::encoder::requant_of;
use detector_core::kernels::{accumulate_i8, apply_lut, fully_connected_i8, Requant};
use detector_core::{ModelBlob, RewardEncoder};

use crate::check::{check, put_words, word, REVERSED};
use crate::{Aligned, Rng, Tally, INPUTS_PER_BLOB_LAYER, MAX_IN};

static BLOBS: [(&str, &Aligned<[u8]>); 4] = [
    (
        "door_int8",
        &Aligned(*include_bytes!(
            "../../../../models/detector/door_int8.blob"
        )),
    ),
    (
        "lift_int8",
        &Aligned(*include_bytes!(
            "../../../../models/detector/lift_int8.blob"
        )),
    ),
    (
        "door_int8_per_tensor",
        &Aligned(*include_bytes!(
            "../../../../models/detector/door_int8_per_tensor.blob"
        )),
    ),
    (
        "lift_int8_per_tensor",
        &Aligned(*include_bytes!(
            "../../../../models/detector/lift_int8_per_tensor.blob"
        )),
    ),
];

/// The whole int8 forward pass: the encoder as it runs on this target (its layers through
/// `*_on_target`, the fused loop where `FusedRequant` admits them) against the same pass
/// through the portable kernels, on random observations: the last layer's accumulators must
/// be equal.
pub(crate) fn blob_encoders(out: &mut hio::HostStream, tally: &mut Tally, rng: &mut Rng) {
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

pub(crate) fn blob_layers(out: &mut hio::HostStream, tally: &mut Tally, rng: &mut Rng) -> bool {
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
