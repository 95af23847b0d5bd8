//! Fully connected layer kernels over weights borrowed from the model blob.
//!
//! Weights are row-major, one row of `in_dim` values per output channel, read straight out of the
//! blob bytes (little-endian), so a model in flash is never copied to RAM. Each kernel has a
//! plainly written reference twin (`*_reference`) that tests hold the fast one to: exactly for
//! int8, within float rounding for f32.
//!
//! On a Cortex-M with the DSP extension, the int8 encoder runs [`fully_connected_i8_on_target`] and
//! [`accumulate_on_target`]: the `dsp` module's SXTB16/SMLAD kernels, bit-identical to the
//! portable ones here, which stay the reference (and are what those two run everywhere else).

use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;
use crate::quant::{multiply_by_quantized_multiplier, I16_MAX};

// Stable rustc hides Arm target features from `cfg` (they are unstable), so on stable the
// `cortex-m-dsp` feature stands in for `target_feature = "dsp"`; either selects the DSP kernels.
#[cfg(all(
    target_arch = "arm",
    any(target_feature = "dsp", feature = "cortex-m-dsp")
))]
#[allow(unsafe_code)] // inline assembly; the module's header states what it reads
pub mod dsp;

/// Whether this build's int8 encoder runs the Cortex-M DSP kernels (module `dsp`).
pub const DSP_KERNELS: bool = cfg!(all(
    target_arch = "arm",
    any(target_feature = "dsp", feature = "cortex-m-dsp")
));

/// The int8 layer the encoder runs, on the int8 input `x` and its zero point:
/// `dsp::fully_connected_i8` where [`DSP_KERNELS`], else [`fully_connected_i8_offset`]; the same
/// bits either way.
#[inline(always)]
pub fn fully_connected_i8_on_target(
    weights: &[u8],
    x: &[i8],
    input_zero_point: i32,
    rq: &Requant<'_>,
    out: &mut [i8],
) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return dsp::fully_connected_i8(weights, x, input_zero_point, rq, out);
    #[allow(unreachable_code)]
    fully_connected_i8_offset(weights, x, input_zero_point, rq, out)
}

/// [`fully_connected_i8_on_target`], then the activation table `lut` when given (`out[o] =
/// lut[out[o] + 128]`, the int8 encoder's ELU/tanh): the DSP path applies it in its
/// requantization loop, the portable one in [`apply_lut`] afterwards; the same bits either way.
#[inline(always)]
pub fn fully_connected_i8_lut_on_target(
    weights: &[u8],
    x: &[i8],
    input_zero_point: i32,
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return dsp::fully_connected_i8_lut(weights, x, input_zero_point, rq, lut, out);
    #[allow(unreachable_code)]
    {
        fully_connected_i8_offset(weights, x, input_zero_point, rq, out);
        apply_lut(lut, out);
    }
}

/// An int8 activation by table: `v ← lut[v + 128]` for every output, when there is a table.
#[inline(always)]
pub fn apply_lut(lut: Option<&[u8; LUT_LEN]>, out: &mut [i8]) {
    if let Some(lut) = lut {
        for v in out {
            *v = lut[usize::from(*v as u8 ^ 0x80)] as i8;
        }
    }
}

/// The int8 encoder's last layer: `dsp::accumulate` where [`DSP_KERNELS`], else
/// [`accumulate_offset`]; the same bits either way.
#[inline(always)]
pub fn accumulate_on_target(
    weights: &[u8],
    bias: &[u8],
    x: &[i8],
    input_zero_point: i32,
    out: &mut [i32],
) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return dsp::accumulate(weights, bias, x, input_zero_point, out);
    #[allow(unreachable_code)]
    accumulate_offset(weights, bias, x, input_zero_point, out)
}

/// `x − zero_point` as the 16-bit inputs of the portable int8 kernels, for at most
/// `MAX_LAYER_WIDTH` values (an encoder layer's width; further values are dropped).
#[inline(always)]
fn offset<'a>(x: &[i8], zero_point: i32, x_off: &'a mut [i16; MAX_LAYER_WIDTH]) -> &'a [i16] {
    for (o, q) in x_off.iter_mut().zip(x) {
        *o = i32::from(*q).wrapping_sub(zero_point) as i16;
    }
    &x_off[..x.len().min(MAX_LAYER_WIDTH)]
}

/// [`fully_connected_i8`] of `x − input_zero_point` (see `offset`): the portable path of
/// [`fully_connected_i8_on_target`].
pub fn fully_connected_i8_offset(
    weights: &[u8],
    x: &[i8],
    input_zero_point: i32,
    rq: &Requant<'_>,
    out: &mut [i8],
) {
    let mut x_off = [0i16; MAX_LAYER_WIDTH];
    fully_connected_i8(weights, offset(x, input_zero_point, &mut x_off), rq, out);
}

/// [`accumulate`] of `x − input_zero_point`: the portable path of [`accumulate_on_target`].
pub fn accumulate_offset(
    weights: &[u8],
    bias: &[u8],
    x: &[i8],
    input_zero_point: i32,
    out: &mut [i32],
) {
    let mut x_off = [0i16; MAX_LAYER_WIDTH];
    accumulate(weights, bias, offset(x, input_zero_point, &mut x_off), out);
}

/// A little-endian `f32` at element `i` of a byte slice (length checked by the blob loader).
#[inline(always)]
pub(crate) fn f32_at(bytes: &[u8], i: usize) -> f32 {
    match bytes.get(4 * i..4 * i + 4) {
        Some(&[a, b, c, d]) => f32::from_le_bytes([a, b, c, d]),
        _ => 0.0,
    }
}

/// A little-endian `i32` at element `i` of a byte slice (length checked by the blob loader).
#[inline(always)]
pub(crate) fn i32_at(bytes: &[u8], i: usize) -> i32 {
    match bytes.get(4 * i..4 * i + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// `out[o] = bias[o] + Σ_i w[o, i] · x[i]` in f32.
///
/// `weights` holds `out.len() · x.len()` little-endian f32, `bias` `out.len()`.
pub fn fully_connected_f32(weights: &[u8], bias: &[u8], x: &[f32], out: &mut [f32]) {
    let n = x.len();
    for (o, (y, row)) in out
        .iter_mut()
        .zip(weights.chunks_exact(4 * n.max(1)))
        .enumerate()
    {
        let mut acc = 0.0f32;
        for (w, xi) in row.chunks_exact(4).zip(x) {
            acc += f32::from_le_bytes([w[0], w[1], w[2], w[3]]) * xi;
        }
        *y = acc + f32_at(bias, o);
    }
}

/// Reference for [`fully_connected_f32`]: indexed loops, nothing clever.
#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
pub fn fully_connected_f32_reference(weights: &[u8], bias: &[u8], x: &[f32], out: &mut [f32]) {
    for o in 0..out.len() {
        let mut acc = 0.0f32;
        for i in 0..x.len() {
            acc += f32_at(weights, o * x.len() + i) * x[i];
        }
        out[o] = acc + f32_at(bias, o);
    }
}

/// Per-output-channel requantization of an int8 layer (borrowed from the blob).
#[derive(Clone, Copy, Debug)]
pub struct Requant<'a> {
    /// `i32` little-endian bias per output channel, scale `s_in · s_w[c]`.
    pub bias: &'a [u8],
    /// `i32` little-endian Q31 multiplier per output channel.
    pub multiplier: &'a [u8],
    /// `i8` shift per output channel.
    pub shift: &'a [u8],
    /// Zero point of the layer's output (before any lookup-table activation).
    pub output_zero_point: i32,
    /// Lowest output value: −128, or the zero point for a fused ReLU.
    pub output_min: i32,
}

/// int8 fully connected: `acc = bias[o] + Σ w[o,i] · x_off[i]`, then requantize and clamp.
///
/// `x_off` is the input with its zero point already subtracted (`x − zp_in`, in `[−255, 255]`),
/// which keeps the inner loop a plain widening multiply-add.
pub fn fully_connected_i8(weights: &[u8], x_off: &[i16], rq: &Requant<'_>, out: &mut [i8]) {
    let n = x_off.len().max(1);
    // Fixed-size views of the per-channel parameters: no bounds checks in the loop.
    let (bias, _) = rq.bias.as_chunks::<4>();
    let (mult, _) = rq.multiplier.as_chunks::<4>();
    let channels = weights.chunks_exact(n).zip(bias).zip(mult).zip(rq.shift);
    for (y, (((row, b), m), s)) in out.iter_mut().zip(channels) {
        let acc = dot_i8_i16(row, x_off).wrapping_add(i32::from_le_bytes(*b));
        *y = requantize(acc, i32::from_le_bytes(*m), i32::from(*s as i8), rq);
    }
}

/// The int32 accumulators of an integer layer, unrequantized: `out[o] = bias[o] + Σ w[o,i] · x[i]`
/// for int8 weights and 16-bit inputs (int8 inputs minus their zero point, or int16 activations).
/// The last layer of an integer blob ends here; its accumulators times the output scales are the
/// network's outputs.
pub fn accumulate(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i32]) {
    let n = x.len().max(1);
    let (bias, _) = bias.as_chunks::<4>();
    for (y, (row, b)) in out.iter_mut().zip(weights.chunks_exact(n).zip(bias)) {
        *y = dot_i8_i16(row, x).wrapping_add(i32::from_le_bytes(*b));
    }
}

/// Reference for [`accumulate`]: indexed loops, i64 accumulator.
#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
pub fn accumulate_reference(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i32]) {
    for o in 0..out.len() {
        let mut acc = i64::from(i32_at(bias, o));
        for i in 0..x.len() {
            acc += i64::from(weights[o * x.len() + i] as i8) * i64::from(x[i]);
        }
        out[o] = acc as i32;
    }
}

/// Requantization, output zero point and clamp of one accumulator (bias included).
#[inline(always)]
fn requantize(acc: i32, multiplier: i32, shift: i32, rq: &Requant<'_>) -> i8 {
    let v = if (-31..=-1).contains(&shift) {
        divide_rounded(rounding_doubling_high(acc, multiplier), -shift)
    } else {
        multiply_by_quantized_multiplier(acc, multiplier, shift)
    };
    v.saturating_add(rq.output_zero_point)
        .clamp(rq.output_min, 127) as i8
}

/// TFLite's saturating rounding doubling high multiply, `⌊(a·m + 2^30) / 2^31⌋` (for a
/// negative product, truncating `(p + 1 − 2^30) / 2^31` is flooring `(p + 2^30) / 2^31`), the
/// one overflow (`a = m = i32::MIN`) saturated: what `quant::multiply_by_quantized_multiplier`
/// computes for a shift ≤ 0 before its division, without branches (the DSP kernel's `smull`
/// form, `kernels::dsp`).
#[inline(always)]
fn rounding_doubling_high(a: i32, m: i32) -> i32 {
    let p = i64::from(a) * i64::from(m) + (1 << 30);
    (p >> 31).min(i64::from(i32::MAX)) as i32
}

/// `x / 2^e` rounded half away from zero for `e` in `1..=31` (gemmlowp's `RoundingDivideByPOT`,
/// `quant::rounding_divide_by_pot`): with `y = x − [x < 0]` and `t = y >> (e − 1)`, it is
/// `⌈t / 2⌉`. `x` is a high multiply's result, ≥ `i32::MIN + 1`, so `y` does not wrap.
#[inline(always)]
fn divide_rounded(x: i32, e: i32) -> i32 {
    let t = x.wrapping_sub(i32::from(x < 0)) >> ((e - 1) & 31);
    (t >> 1) + (t & 1)
}

const LANES: usize = 16;

/// Σ w[i]·x[i] for int8 weights (as blob bytes) and offset inputs, written as independent
/// lanes over fixed-size chunks so the compiler emits widening multiply-adds (`pmaddwd` on
/// x86-64's baseline SSE2, `smlad` on Cortex-M4) rather than a scalar loop.
#[inline(always)]
fn dot_i8_i16(w: &[u8], x: &[i16]) -> i32 {
    let (wc, wt) = w.as_chunks::<LANES>();
    let (xc, xt) = x.as_chunks::<LANES>();
    let mut lanes = [0i32; LANES];
    for (wv, xv) in wc.iter().zip(xc) {
        for k in 0..LANES {
            lanes[k] += i32::from(wv[k] as i8) * i32::from(xv[k]);
        }
    }
    let mut acc: i32 = lanes.iter().sum();
    for (a, b) in wt.iter().zip(xt) {
        acc += i32::from(*a as i8) * i32::from(*b);
    }
    acc
}

/// Reference for [`fully_connected_i8`], taking the raw int8 input and its zero point.
#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
pub fn fully_connected_i8_reference(
    weights: &[u8],
    x: &[i8],
    input_zero_point: i32,
    rq: &Requant<'_>,
    out: &mut [i8],
) {
    for o in 0..out.len() {
        let mut acc: i64 = 0;
        for i in 0..x.len() {
            let w = weights[o * x.len() + i] as i8;
            acc += i64::from(w) * (i64::from(x[i]) - i64::from(input_zero_point));
        }
        let acc = (acc + i64::from(i32_at(rq.bias, o))) as i32;
        let shift = i32::from(rq.shift[o] as i8);
        // `quant`'s two roundings as written, not the kernel's short form.
        let v = multiply_by_quantized_multiplier(acc, i32_at(rq.multiplier, o), shift);
        out[o] = v
            .saturating_add(rq.output_zero_point)
            .clamp(rq.output_min, 127) as i8;
    }
}

/// int16 × int8 fully connected (TFLite's 16x8): `acc = bias[o] + Σ w[o,i] · x[i]` with
/// symmetric int16 inputs (no zero point), then requantize to int16 and clamp to
/// `[output_min, 32767]` (`output_min` −32767, or 0 for a fused ReLU; `output_zero_point` is 0).
///
/// With |w| ≤ 127, |x| ≤ 32767 and at most `MAX_LAYER_WIDTH` inputs the sum stays far inside i32.
pub fn fully_connected_i16x8(weights: &[u8], x: &[i16], rq: &Requant<'_>, out: &mut [i16]) {
    let n = x.len().max(1);
    let (bias, _) = rq.bias.as_chunks::<4>();
    let (mult, _) = rq.multiplier.as_chunks::<4>();
    let channels = weights.chunks_exact(n).zip(bias).zip(mult).zip(rq.shift);
    for (y, (((row, b), m), s)) in out.iter_mut().zip(channels) {
        let acc = dot_i8_i16(row, x).wrapping_add(i32::from_le_bytes(*b));
        let v = multiply_by_quantized_multiplier(acc, i32::from_le_bytes(*m), i32::from(*s as i8));
        *y = v.clamp(rq.output_min, I16_MAX) as i16;
    }
}

/// Reference for [`fully_connected_i16x8`]: indexed loops, i64 accumulator.
#[allow(clippy::needless_range_loop)] // plain indexed loops are the point of a reference
pub fn fully_connected_i16x8_reference(
    weights: &[u8],
    x: &[i16],
    rq: &Requant<'_>,
    out: &mut [i16],
) {
    for o in 0..out.len() {
        let mut acc: i64 = 0;
        for i in 0..x.len() {
            acc += i64::from(weights[o * x.len() + i] as i8) * i64::from(x[i]);
        }
        let acc = (acc + i64::from(i32_at(rq.bias, o))) as i32;
        let shift = i32::from(rq.shift[o] as i8);
        let v = multiply_by_quantized_multiplier(acc, i32_at(rq.multiplier, o), shift);
        out[o] = v.clamp(rq.output_min, I16_MAX) as i16;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn le_f32(v: &[f32]) -> std::vec::Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }
    fn le_i32(v: &[i32]) -> std::vec::Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// Stored multipliers and shifts of real requantization factors `d`.
    fn multipliers(d: &[f64]) -> (std::vec::Vec<u8>, std::vec::Vec<u8>) {
        let (m, s): (std::vec::Vec<i32>, std::vec::Vec<u8>) = d
            .iter()
            .map(|d| {
                let (m, s) = crate::quant::quantize_multiplier(*d);
                (m, s as i8 as u8)
            })
            .unzip();
        (le_i32(&m), s)
    }

    #[test]
    fn f32_known_values() {
        // [[1, 2], [3, 4], [-1, 0.5]] · [10, -1] + [0.5, 0, 1]
        let w = le_f32(&[1.0, 2.0, 3.0, 4.0, -1.0, 0.5]);
        let b = le_f32(&[0.5, 0.0, 1.0]);
        let mut out = [0.0; 3];
        fully_connected_f32(&w, &b, &[10.0, -1.0], &mut out);
        assert_eq!(out, [8.5, 26.0, -9.5]);
    }

    #[test]
    fn i8_known_values() {
        // w = [[2, -3]], x = [5, 7] with zp 1 → x_off = [4, 6]; acc = 8 − 18 + 100 = 90;
        // multiplier 0.5 → 45, + zp_out 3 = 48.
        let w = [2u8, (-3i8) as u8];
        let bias = le_i32(&[100]);
        let mult = le_i32(&[1073741824]);
        let shift = [0u8];
        let rq = Requant {
            bias: &bias,
            multiplier: &mult,
            shift: &shift,
            output_zero_point: 3,
            output_min: -128,
        };
        let mut out = [0i8; 1];
        fully_connected_i8(&w, &[4, 6], &rq, &mut out);
        assert_eq!(out, [48]);
        let mut reference = [0i8; 1];
        fully_connected_i8_reference(&w, &[5, 7], 1, &rq, &mut reference);
        assert_eq!(reference, out);
    }

    #[test]
    fn accumulate_known_values() {
        // [[2, -3], [1, 1]] · [4, 6] + [100, -7] = [90, 3]
        let w = [2u8, (-3i8) as u8, 1, 1];
        let bias = le_i32(&[100, -7]);
        let mut out = [0i32; 2];
        accumulate(&w, &bias, &[4, 6], &mut out);
        assert_eq!(out, [90, 3]);
    }

    /// The DSP path's requantization (`dsp::requantize`, 21 instructions) modelled with the Arm
    /// semantics it relies on: `qadd` saturates, a register shift reads the amount's low byte
    /// and an arithmetic shift by 32 or more fills with the sign. The emulator runs the real
    /// instructions (firmware-m4f's kernel-check); this pins down the arithmetic on the host.
    fn dsp_requantize_model(acc: i32, m: i32, s: i8, zp: i32, min: i32) -> i8 {
        let s = i32::from(s);
        let left = (s & !(s >> 31)) & 31; // bic, and
        let a = acc.wrapping_shl(left as u32); // lsl
        let p = i64::from(a) * i64::from(m) + (1 << 30); // smull, adds, adc
        let (hi, lo) = ((p >> 32) as i32, p as u32);
        let x = hi.saturating_add(hi) | (lo >> 31) as i32; // qadd, orr
        let e = (-s).clamp(0, 31); // rsb, usat #5
        let y = x.wrapping_add(x >> 31); // add ..., asr #31
        let amount = ((e - 1) as u32) & 0xFF; // sub; the shifter reads the low byte
        let bit = (if amount >= 32 { y >> 31 } else { y >> amount }) & 1; // asr, and
        let v = (y >> e) + bit; // asr, add
        v.saturating_add(zp).clamp(-128, 127).max(min) as i8 // qadd, ssat #8, cmp/movlt
    }

    fn requantize_reference(acc: i32, m: i32, s: i8, zp: i32, min: i32) -> i8 {
        multiply_by_quantized_multiplier(acc, m, i32::from(s))
            .saturating_add(zp)
            .clamp(min, 127) as i8
    }

    /// Accumulators and multipliers at the requantization's saturation and rounding corners.
    const EDGE_ACCS: [i32; 11] = [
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
        i32::MAX,
    ];
    const EDGE_MULTS: [i32; 8] = [
        i32::MIN,
        i32::MIN + 1,
        -1,
        0,
        1,
        1 << 30,
        1_690_499_128,
        i32::MAX,
    ];

    /// The portable kernel's short form (shifts −31..=−1) against `quant`'s two roundings.
    #[test]
    fn short_requantization_matches_quant() {
        for acc in EDGE_ACCS {
            for m in EDGE_MULTS {
                for s in -31..=-1 {
                    assert_eq!(
                        divide_rounded(rounding_doubling_high(acc, m), -s),
                        multiply_by_quantized_multiplier(acc, m, s),
                        "acc {acc} m {m} s {s}"
                    );
                }
            }
        }
    }

    #[test]
    fn dsp_requantization_model_matches_on_edges() {
        for acc in EDGE_ACCS {
            for m in EDGE_MULTS {
                for s in [-128i8, -32, -31, -30, -8, -1, 0, 1, 8, 30, 31, 32, 127] {
                    for (zp, min) in [(0, -128), (-128, -128), (127, -128), (5, 5), (-7, 127)] {
                        assert_eq!(
                            dsp_requantize_model(acc, m, s, zp, min),
                            requantize_reference(acc, m, s, zp, min),
                            "acc {acc} m {m} s {s} zp {zp} min {min}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn on_target_kernels_equal_reference() {
        // [[2, -3], [1, 1]] · ([5, 7] − 1) + [100, -7] = [90, 3]
        let w = [2u8, (-3i8) as u8, 1, 1];
        let bias = le_i32(&[100, -7]);
        let mut acc = [0i32; 2];
        accumulate_on_target(&w, &bias, &[5, 7], 1, &mut acc);
        assert_eq!(acc, [90, 3]);
        let mult = le_i32(&[1073741824, 1073741824]);
        let shift = [0u8, 0];
        let rq = Requant {
            bias: &bias,
            multiplier: &mult,
            shift: &shift,
            output_zero_point: 3,
            output_min: -128,
        };
        let mut out = [0i8; 2];
        fully_connected_i8_on_target(&w, &[5, 7], 1, &rq, &mut out);
        assert_eq!(out, [48, 5]);
    }

    prop_compose! {
        fn int8_layer()(n_in in 1usize..48, n_out in 1usize..48)
            (w in proptest::collection::vec(-127i8..=127, n_in * n_out),
             x in proptest::collection::vec(any::<i8>(), n_in),
             zp_in in -128i32..=127,
             bias in proptest::collection::vec(-100_000i32..100_000, n_out),
             d in proptest::collection::vec(1e-6f64..0.9, n_out),
             zp_out in -128i32..=127,
             relu in any::<bool>(),
             n_out in Just(n_out))
            -> (std::vec::Vec<i8>, std::vec::Vec<i8>, i32, std::vec::Vec<i32>, std::vec::Vec<f64>, i32, bool, usize) {
            (w, x, zp_in, bias, d, zp_out, relu, n_out)
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn int8_kernel_equals_reference_exactly((w, x, zp_in, bias, d, zp_out, relu, n_out) in int8_layer()) {
            let wb: std::vec::Vec<u8> = w.iter().map(|v| *v as u8).collect();
            let (mult_b, shifts) = multipliers(&d);
            let bias_b = le_i32(&bias);
            let rq = Requant {
                bias: &bias_b, multiplier: &mult_b, shift: &shifts,
                output_zero_point: zp_out, output_min: if relu { zp_out } else { -128 },
            };
            let x_off: std::vec::Vec<i16> = x.iter().map(|v| (i32::from(*v) - zp_in) as i16).collect();
            let mut fast = std::vec![0i8; n_out];
            let mut slow = std::vec![0i8; n_out];
            fully_connected_i8(&wb, &x_off, &rq, &mut fast);
            fully_connected_i8_reference(&wb, &x, zp_in, &rq, &mut slow);
            prop_assert_eq!(fast, slow);
        }

        #[test]
        fn short_requantization_matches(acc in any::<i32>(), m in any::<i32>(), s in -31i32..=-1) {
            prop_assert_eq!(divide_rounded(rounding_doubling_high(acc, m), -s), multiply_by_quantized_multiplier(acc, m, s));
        }

        #[test]
        fn dsp_requantization_model_matches(acc in any::<i32>(), m in any::<i32>(), s in any::<i8>(),
                                            zp in -128i32..=127, min in -128i32..=127) {
            prop_assert_eq!(dsp_requantize_model(acc, m, s, zp, min), requantize_reference(acc, m, s, zp, min));
        }

        #[test]
        fn offset_kernel_equals_reference_exactly((w, x, zp_in, bias, d, zp_out, relu, n_out) in int8_layer()) {
            let wb: std::vec::Vec<u8> = w.iter().map(|v| *v as u8).collect();
            let (mult_b, shifts) = multipliers(&d);
            let bias_b = le_i32(&bias);
            let rq = Requant {
                bias: &bias_b, multiplier: &mult_b, shift: &shifts,
                output_zero_point: zp_out, output_min: if relu { zp_out } else { -128 },
            };
            let mut fast = std::vec![0i8; n_out];
            let mut slow = std::vec![0i8; n_out];
            fully_connected_i8_on_target(&wb, &x, zp_in, &rq, &mut fast);
            fully_connected_i8_reference(&wb, &x, zp_in, &rq, &mut slow);
            prop_assert_eq!(fast, slow);
            let x_off: std::vec::Vec<i16> = x.iter().map(|v| (i32::from(*v) - zp_in) as i16).collect();
            let mut acc_fast = std::vec![0i32; n_out];
            let mut acc_slow = std::vec![0i32; n_out];
            accumulate_on_target(&wb, &bias_b, &x, zp_in, &mut acc_fast);
            accumulate_reference(&wb, &bias_b, &x_off, &mut acc_slow);
            prop_assert_eq!(acc_fast, acc_slow);
        }

        #[test]
        fn int16x8_kernel_equals_reference_exactly(
            (w, x, bias, d, relu) in (1usize..64, 1usize..64).prop_flat_map(|(n_in, n_out)| (
                proptest::collection::vec(-127i8..=127, n_in * n_out),
                proptest::collection::vec(-32767i16..=32767, n_in),
                proptest::collection::vec(-10_000_000i32..10_000_000, n_out),
                proptest::collection::vec(1e-6f64..0.9, n_out),
                any::<bool>(),
            ))
        ) {
            let n_out = bias.len();
            let wb: std::vec::Vec<u8> = w.iter().map(|v| *v as u8).collect();
            let (mult_b, shifts) = multipliers(&d);
            let bias_b = le_i32(&bias);
            let rq = Requant {
                bias: &bias_b, multiplier: &mult_b, shift: &shifts,
                output_zero_point: 0, output_min: if relu { 0 } else { -32767 },
            };
            let mut fast = std::vec![0i16; n_out];
            let mut slow = std::vec![0i16; n_out];
            fully_connected_i16x8(&wb, &x, &rq, &mut fast);
            fully_connected_i16x8_reference(&wb, &x, &rq, &mut slow);
            prop_assert!(fast.iter().all(|v| *v >= -32767));
            prop_assert_eq!(fast, slow);
        }

        #[test]
        fn accumulators_equal_reference_exactly(
            (w, x, bias) in (1usize..64, 1usize..8).prop_flat_map(|(n_in, n_out)| (
                proptest::collection::vec(-127i8..=127, n_in * n_out),
                proptest::collection::vec(-32767i16..=32767, n_in),
                proptest::collection::vec(-10_000_000i32..10_000_000, n_out),
            ))
        ) {
            let wb: std::vec::Vec<u8> = w.iter().map(|v| *v as u8).collect();
            let bias_b = le_i32(&bias);
            let mut fast = std::vec![0i32; bias.len()];
            let mut slow = std::vec![0i32; bias.len()];
            accumulate(&wb, &bias_b, &x, &mut fast);
            accumulate_reference(&wb, &bias_b, &x, &mut slow);
            prop_assert_eq!(fast, slow);
        }

        #[test]
        fn f32_kernel_matches_reference(
            (n_in, w, x, b) in (1usize..64, 1usize..64).prop_flat_map(|(n_in, n_out)| (
                Just(n_in),
                proptest::collection::vec(-1.0f32..1.0, n_in * n_out),
                proptest::collection::vec(-3.0f32..3.0, n_in),
                proptest::collection::vec(-1.0f32..1.0, n_out),
            ))
        ) {
            let n_out = b.len();
            prop_assert_eq!(w.len(), n_in * n_out);
            let (wb, bb) = (le_f32(&w), le_f32(&b));
            let mut fast = std::vec![0.0f32; n_out];
            let mut slow = std::vec![0.0f32; n_out];
            fully_connected_f32(&wb, &bb, &x, &mut fast);
            fully_connected_f32_reference(&wb, &bb, &x, &mut slow);
            // Same summation order, so in practice equal; the contract is 1e-5.
            for (a, b) in fast.iter().zip(&slow) {
                prop_assert!((a - b).abs() <= 1e-5, "{a} vs {b}");
            }
            // And against an f64 reference computed independently of the byte layout.
            for o in 0..n_out {
                let exact: f64 = (0..n_in).map(|i| f64::from(w[o * n_in + i]) * f64::from(x[i])).sum::<f64>() + f64::from(b[o]);
                prop_assert!((f64::from(fast[o]) - exact).abs() <= 1e-5 * (1.0 + exact.abs()) * (n_in as f64).sqrt(), "{} vs {}", fast[o], exact);
            }
        }
    }
}
