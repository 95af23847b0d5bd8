//! Reference integer forward passes over a stored int8 or int16x8 model, written from the
//! TFLite reference kernels' definition and independent of detector-core's kernels: plain
//! indexed loops, i64 accumulators, their own requantization, table interpolation and decoding
//! of the int8 weight layout (blob format 4: row pairs in 16-bit lanes, the input zero point
//! folded into the bias). Tests hold detector-core's device kernels to them bit for bit.

use detector_core::blob::Activation;
use detector_core::owned::OwnedLayer;
use detector_core::owned::OwnedModel;

fn i32_le(bytes: &[u8], i: usize) -> i32 {
    i32::from_le_bytes([
        bytes[4 * i],
        bytes[4 * i + 1],
        bytes[4 * i + 2],
        bytes[4 * i + 3],
    ])
}

/// TFLite `SaturatingRoundingDoublingHighMul`.
fn srdhm(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let ab = i64::from(a) * i64::from(b);
    let nudge = if ab >= 0 {
        1i64 << 30
    } else {
        1 - (1i64 << 30)
    };
    // Division truncating toward zero, as C's.
    ((ab + nudge) / (1i64 << 31)) as i32
}

/// gemmlowp `RoundingDivideByPOT`.
fn rdbpot(x: i32, exponent: i32) -> i32 {
    let mask: i64 = (1i64 << exponent) - 1;
    let remainder = i64::from(x) & mask;
    let threshold = (mask >> 1) + i64::from(x < 0);
    (x >> exponent) + i32::from(remainder > threshold)
}

/// TFLite `MultiplyByQuantizedMultiplier` (double rounding).
fn requantize(acc: i32, multiplier: i32, shift: i32) -> i32 {
    let left = if shift > 0 { shift } else { 0 };
    let right = if shift > 0 { 0 } else { -shift };
    rdbpot(srdhm(acc.wrapping_mul(1 << left), multiplier), right)
}

/// `w[o, i]` of an int8 layer as blob format 4 stores it: rows `2p` and `2p + 1` share a
/// 16-bit lane `w_even + 256 · w_odd`; pair `p`'s lanes fill `8 · ⌈in/4⌉` bytes, 8 per input
/// quad, whose lanes hold inputs `4q, 4q + 2, 4q + 1, 4q + 3` in that order.
fn int8_weight(l: &OwnedLayer, o: usize, i: usize) -> i64 {
    let quads = usize::from(l.in_dim).div_ceil(4);
    let position = [0, 2, 1, 3][i % 4];
    let at = 8 * quads * (o / 2) + 8 * (i / 4) + 2 * position;
    let lane = i64::from(i16::from_le_bytes([l.weights[at], l.weights[at + 1]]));
    let even = i64::from(l.weights[at] as i8);
    if o % 2 == 0 {
        even
    } else {
        (lane - even) / 256
    }
}

/// An int8 layer's accumulator: the stored bias (the input zero point folded in) plus the
/// weights times the raw int8 input.
fn int8_accumulator(l: &OwnedLayer, x: &[i8], o: usize) -> i64 {
    let mut acc: i64 = i64::from(i32_le(&l.bias, o));
    for (i, xi) in x.iter().enumerate() {
        acc += int8_weight(l, o, i) * i64::from(*xi);
    }
    acc
}

#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
fn layer(l: &OwnedLayer, x: &[i8]) -> Vec<i8> {
    let n_out = usize::from(l.out_dim);
    let mut out = vec![0i8; n_out];
    for o in 0..n_out {
        let acc = int8_accumulator(l, x, o);
        let shift = i32::from(l.shift[o] as i8);
        let mut v = requantize(acc as i32, i32_le(&l.multiplier, o), shift) + l.output_zero_point;
        let lo = if l.activation == Activation::Relu {
            l.output_zero_point
        } else {
            -128
        };
        v = v.clamp(lo, 127);
        let mut q = v as i8;
        if l.activation.needs_lut() {
            q = l.lut[(i32::from(q) + 128) as usize] as i8;
        }
        out[o] = q;
    }
    out
}

/// The last layer's int32 accumulators of an int16x8 blob, which it scales to its outputs
/// instead of requantizing them.
#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
fn accumulators(l: &OwnedLayer, x: &[i64]) -> [i32; 2] {
    let n_in = usize::from(l.in_dim);
    let mut out = [0i32; 2];
    for o in 0..2 {
        let mut acc: i64 = i64::from(i32_le(&l.bias, o));
        for i in 0..n_in {
            acc += i64::from(l.weights[o * n_in + i] as i8) * x[i];
        }
        out[o] = acc as i32;
    }
    out
}

/// The int8 network's output accumulators for one raw observation (normalisation and input
/// quantization as the blob defines them: f32 `(o − mean) / std`, round half away from zero,
/// clamp).
pub fn forward_int8(model: &OwnedModel, observation: &[f32]) -> [i32; 2] {
    let q = model.input_quant;
    let mut x: Vec<i8> = observation
        .iter()
        .zip(&model.norm_mean)
        .zip(&model.norm_std)
        .map(|((o, m), s)| {
            let v = ((o - m) / s / q.scale).round();
            ((v as i32).saturating_add(q.zero_point)).clamp(-128, 127) as i8
        })
        .collect();
    let (last, hidden) = model.layers.split_last().expect("a model has layers");
    for l in hidden {
        x = layer(l, &x);
    }
    [0, 1].map(|o| int8_accumulator(last, &x, o) as i32)
}

/// The int16 value of a 513-entry table at `x`: entries every 128 codes from −32768, linear
/// interpolation between them, rounding half up (the blob's definition).
fn lut16(lut: &[u8], x: i32) -> i32 {
    let u = x + 32768;
    let (k, r) = ((u / 128) as usize, u % 128);
    let at = |i: usize| i32::from(i16::from_le_bytes([lut[2 * i], lut[2 * i + 1]]));
    let (y0, y1) = (at(k), at(k + 1));
    let v = y0 + ((y1 - y0) * r + 64).div_euclid(128);
    v.clamp(-32767, 32767)
}

#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
fn layer16(l: &OwnedLayer, x: &[i16]) -> Vec<i16> {
    let (n_in, n_out) = (usize::from(l.in_dim), usize::from(l.out_dim));
    let mut out = vec![0i16; n_out];
    for o in 0..n_out {
        let mut acc: i64 = i64::from(i32_le(&l.bias, o));
        for i in 0..n_in {
            acc += i64::from(l.weights[o * n_in + i] as i8) * i64::from(x[i]);
        }
        let shift = i32::from(l.shift[o] as i8);
        let lo = if l.activation == Activation::Relu {
            0
        } else {
            -32767
        };
        let mut v = requantize(acc as i32, i32_le(&l.multiplier, o), shift).clamp(lo, 32767);
        if l.activation.needs_lut() {
            v = lut16(&l.lut, v);
        }
        out[o] = v as i16;
    }
    out
}

/// The int16x8 network's output accumulators for one raw observation (symmetric int16 input:
/// round half away from zero, clamp to ±32767).
pub fn forward_int16x8(model: &OwnedModel, observation: &[f32]) -> [i32; 2] {
    let s = model.input_quant.scale;
    let mut x: Vec<i16> = observation
        .iter()
        .zip(&model.norm_mean)
        .zip(&model.norm_std)
        .map(|((o, m), sd)| (((o - m) / sd / s).round() as i32).clamp(-32767, 32767) as i16)
        .collect();
    let (last, hidden) = model.layers.split_last().expect("a model has layers");
    for l in hidden {
        x = layer16(l, &x);
    }
    let wide: Vec<i64> = x.iter().map(|v| i64::from(*v)).collect();
    accumulators(last, &wide)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requantization_golden_vectors() {
        // The golden vectors of notes/quantization.md, through this independent implementation.
        for (m, shift, x, want) in [
            (1077952569, -7, 1000, 4),
            (1073741824, 0, -3, -1),
            (1073741824, -1, -6, -2),
            (1690499128, -6, -12345, -152),
            (1610612736, 0, 7, 5),
        ] {
            assert_eq!(requantize(x, m, shift), want);
        }
    }
}
