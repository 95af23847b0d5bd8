//! Fully connected layer kernels over weights borrowed from the model blob.
//!
//! Weights are read straight out of the blob bytes (little-endian), so a model in flash is never
//! copied to RAM: f32 and int16x8 weights row-major, one row of `in_dim` values per output
//! channel; int8 weights in the layout of [`crate::int8_weights`] (row pairs in 16-bit lanes,
//! the input zero point folded into the bias), which the int8 kernels here read as one 16-bit
//! dot product per row pair: the compiler vectorises it (`pmaddwd` on x86-64's baseline SSE2).
//! Each kernel has a plainly written reference twin (`*_reference`) that tests hold the fast one
//! to: exactly for the integer kernels (the int8 ones against a row-major reference with the
//! plain bias and zero point, so the layout and the folding are checked too), within float
//! rounding for f32.
//!
//! On a Cortex-M with the DSP extension, the int8 encoder runs [`fully_connected_i8_on_target`] and
//! [`accumulate_i8_on_target`]: the `dsp` module's SXTB16/SMLAD kernels, bit-identical to the
//! portable ones here, which stay the reference (and are what those two run everywhere else).
//!
//! **Why the pair trick is exact**: a lane is `w_e + 256 · w_o` (even and odd row), so the lanes'
//! dot product with the raw int8 input is `S = A_e + 256 · A_o` and the dot product of their
//! sign-extended low bytes is `A_e`; `A_o = (S − A_e) >> 8`. With |w_e| ≤ 128, |w_o| ≤ 128 (any
//! lane decodes so), |x| ≤ 128 and at most `MAX_LAYER_WIDTH` = 128 inputs, |A| ≤ 2^21 and
//! |S| ≤ 128 · 2^15 · 2^7 = 2^29: no sum wraps, so the shift is exact. The bias is added after,
//! modulo 2^32 as in the reference (an `i64` sum truncated).

use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;
use crate::int8_weights;
use crate::quant::{multiply_by_quantized_multiplier, I16_MAX};

// Stable rustc hides Arm target features from `cfg` (they are unstable), so on stable the
// `cortex-m-dsp` feature stands in for `target_feature = "dsp"`; either selects the DSP kernels.
#[cfg(all(
    target_arch = "arm",
    any(target_feature = "dsp", feature = "cortex-m-dsp")
))]
#[allow(unsafe_code)] // inline assembly; the module's header states what it reads
pub mod dsp;

// SSE2 is in every x86-64 target's baseline; the `cfg` states what the module relies on.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)] // calls into `#[target_feature(enable = "sse2")]` functions only
pub mod x86;

/// Whether this build's int8 encoder runs the x86-64 SSE2 kernels (module `x86`).
pub const SSE2_KERNELS: bool = cfg!(all(target_arch = "x86_64", target_feature = "sse2"));

/// Whether this build's int8 encoder runs the Cortex-M DSP kernels (module `dsp`).
pub const DSP_KERNELS: bool = cfg!(all(
    target_arch = "arm",
    any(target_feature = "dsp", feature = "cortex-m-dsp")
));

/// The int8 layer the encoder runs (packed weights, folded bias, raw int8 input `x`):
/// `dsp::fully_connected_i8` where [`DSP_KERNELS`], else [`fully_connected_i8`]; the same
/// bits either way.
#[inline(always)]
pub fn fully_connected_i8_on_target(weights: &[u8], x: &[i8], rq: &Requant<'_>, out: &mut [i8]) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return dsp::fully_connected_i8(weights, x, rq, out);
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    return x86::fully_connected_i8_lut(weights, x, rq, None, out);
    #[allow(unreachable_code)]
    fully_connected_i8(weights, x, rq, out)
}

/// [`fully_connected_i8_on_target`], then the activation table `lut` when given (`out[o] =
/// lut[out[o] + 128]`, the int8 encoder's ELU/tanh): the DSP path applies it in its
/// requantization loop, the portable one in [`apply_lut`] afterwards; the same bits either way.
#[inline(always)]
pub fn fully_connected_i8_lut_on_target(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return dsp::fully_connected_i8_lut(weights, x, rq, lut, out);
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    return x86::fully_connected_i8_lut(weights, x, rq, lut, out);
    #[allow(unreachable_code)]
    {
        fully_connected_i8(weights, x, rq, out);
        apply_lut(lut, out);
    }
}

/// The largest bias magnitude the DSP path's fused loop takes: with |Σ w·x| ≤ 2^21 (see the
/// module header) the odd row's `256·acc` stays below 2^31 and `2·acc` below 2^24.
pub const FUSED_BIAS_LIMIT: i32 = 1 << 22;

/// A layer's requantization parameters checked, once, for the DSP path's fused loop
/// (`dsp::fully_connected_i8_fused`): every shift in `[-31, -1]` and every bias within
/// ±[`FUSED_BIAS_LIMIT`], so that loop's doubled accumulators cannot wrap. Calibrated layers pass (their
/// multipliers are below ½, their biases far smaller); the encoder checks each layer when it
/// is built, not per inference. Only the results depend on it, never memory safety.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FusedRequant(());

impl FusedRequant {
    /// The check, over the first `n_out` channels; `None` when a parameter is outside the
    /// range or missing.
    pub fn check(rq: &Requant<'_>, n_out: usize) -> Option<Self> {
        let bias = rq.bias.as_chunks::<4>().0.get(..n_out)?;
        let shift = rq.shift.get(..n_out)?;
        let limit = FUSED_BIAS_LIMIT;
        let biases_fit = bias
            .iter()
            .all(|b| (-limit..=limit).contains(&i32::from_le_bytes(*b)));
        let shifts_fit = shift.iter().all(|s| (-31..=-1).contains(&(*s as i8)));
        (biases_fit && shifts_fit).then_some(Self(()))
    }
}

/// [`fully_connected_i8_lut_on_target`], for a layer checked by [`FusedRequant::check`] when
/// `checked` holds its token: on the DSP extension such a layer runs the fused loop
/// (`dsp::fully_connected_i8_fused`); elsewhere, and without a token, the same as
/// [`fully_connected_i8_lut_on_target`]; the same bits either way. One call for both cases,
/// so the caller inlines one kernel, not two.
#[inline(always)]
pub fn fully_connected_i8_fused_on_target(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
    checked: Option<FusedRequant>,
) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return match checked {
        Some(c) => dsp::fully_connected_i8_fused(weights, x, rq, lut, out, c),
        None => dsp::fully_connected_i8_lut(weights, x, rq, lut, out),
    };
    #[allow(unreachable_code)]
    {
        let _ = checked;
        fully_connected_i8_lut_on_target(weights, x, rq, lut, out)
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
/// [`accumulate_i8`]; the same bits either way.
#[inline(always)]
pub fn accumulate_i8_on_target(weights: &[u8], bias: &[u8], x: &[i8], out: &mut [i32]) {
    #[cfg(all(
        target_arch = "arm",
        any(target_feature = "dsp", feature = "cortex-m-dsp")
    ))]
    return dsp::accumulate(weights, bias, x, out);
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    return x86::accumulate(weights, bias, x, out);
    #[allow(unreachable_code)]
    accumulate_i8(weights, bias, x, out)
}

/// The int8 input as 16-bit lanes in the order of the packed weights' lanes
/// ([`crate::int8_weights`]): per quad `x0, x2, x1, x3`, the last quad zero-padded; at most
/// `MAX_LAYER_WIDTH` inputs (an encoder layer's width; further values are dropped).
#[inline(always)]
fn lanes_of<'a>(x: &[i8], lanes: &'a mut [i16; MAX_LAYER_WIDTH]) -> &'a [i16] {
    let (full, tail) = x.as_chunks::<4>();
    let quads = lanes.as_chunks_mut::<4>().0;
    for (l, v) in quads.iter_mut().zip(full) {
        *l = [v[0].into(), v[2].into(), v[1].into(), v[3].into()];
    }
    if let Some(l) = quads.get_mut(full.len()) {
        let v = |k: usize| tail.get(k).map_or(0, |v| i16::from(*v));
        *l = [v(0), v(2), v(1), 0];
    }
    &lanes[..(4 * int8_weights::quads(x.len())).min(MAX_LAYER_WIDTH)]
}

/// One row pair's sums over its lanes, `(A_even, A_odd)`: `S = Σ lane · x` and `A_even` the
/// same over the lanes' sign-extended low bytes, `A_odd = (S − A_even) >> 8` (see the module
/// header). A plain loop: on x86-64 the compiler vectorises it, but poorly (64-bit loads and
/// zero-interleaved `pmaddwd`s, ~1.6 instructions per MAC; the 16-lane chunked form the
/// row-major kernel used, and an `A_odd` computed from the lanes' high bytes, measured worse:
/// the compiler narrows the low-byte extraction to strided byte loads or vectorises across
/// chunks with gathers).
#[inline(always)]
fn pair_sums(pair: &[u8], lanes: &[i16]) -> (i32, i32) {
    let mut s = 0i32;
    let mut even = 0i32;
    for (w, x) in pair.as_chunks::<2>().0.iter().zip(lanes) {
        let w = i16::from_le_bytes(*w);
        s = s.wrapping_add(i32::from(w) * i32::from(*x));
        even = even.wrapping_add(i32::from((w << 8) >> 8) * i32::from(*x));
    }
    (even, s.wrapping_sub(even) >> 8)
}

/// `out[o] = bias[o] + Σ_i w[o, i] · x[i]` (mod 2^32) for packed int8 weights, folded biases
/// and the raw int8 input: the int32 accumulators of an int8 layer (the last one ends here).
pub fn accumulate_i8(weights: &[u8], bias: &[u8], x: &[i8], out: &mut [i32]) {
    let mut buf = [0i16; MAX_LAYER_WIDTH];
    let lanes = lanes_of(x, &mut buf);
    let (bias, _) = bias.as_chunks::<4>();
    let pairs = weights.chunks_exact((2 * lanes.len()).max(1));
    for ((pair, ys), bs) in pairs.zip(out.chunks_mut(2)).zip(bias.chunks(2)) {
        let (even, odd) = pair_sums(pair, lanes);
        for ((y, a), b) in ys.iter_mut().zip([even, odd]).zip(bs) {
            *y = a.wrapping_add(i32::from_le_bytes(*b));
        }
    }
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

/// int8 fully connected on packed weights ([`crate::int8_weights`]) and the raw int8 input:
/// `acc = bias[o] + Σ w[o,i] · x[i]` ([`accumulate_i8`]; the bias has the input zero point
/// folded in), then requantize and clamp.
pub fn fully_connected_i8(weights: &[u8], x: &[i8], rq: &Requant<'_>, out: &mut [i8]) {
    let mut accs = [0i32; MAX_LAYER_WIDTH];
    let n = out.len().min(MAX_LAYER_WIDTH);
    accumulate_i8(weights, rq.bias, x, &mut accs[..n]);
    // Fixed-size views of the per-channel parameters: no bounds checks in the loop.
    let (mult, _) = rq.multiplier.as_chunks::<4>();
    let channels = accs.iter().zip(mult).zip(rq.shift);
    for (y, ((acc, m), s)) in out.iter_mut().zip(channels) {
        *y = requantize(*acc, i32::from_le_bytes(*m), i32::from(*s as i8), rq);
    }
}

/// The int32 accumulators of an int16x8 layer, unrequantized: `out[o] = bias[o] + Σ w[o,i] · x[i]`
/// for row-major int8 weights and 16-bit inputs. The last layer of an int16x8 blob ends here;
/// its accumulators times the output scales are the network's outputs.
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

/// Reference for [`fully_connected_i8`] on the layer as calibrated: row-major weights, the plain
/// bias (`rq.bias`, no zero point folded in), the raw int8 input and its zero point.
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

/// Reference for [`fully_connected_i8`] on the stored layer itself: each weight decoded from the
/// packed lanes ([`int8_weights::weight`]), the folded bias, `i64` sums.
pub fn fully_connected_i8_packed_reference(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    out: &mut [i8],
) {
    let (n_in, n_out) = (x.len(), out.len());
    for (o, y) in out.iter_mut().enumerate() {
        let mut acc = i64::from(i32_at(rq.bias, o));
        for (i, xi) in x.iter().enumerate() {
            acc += i64::from(int8_weights::weight(weights, n_in, n_out, o, i)) * i64::from(*xi);
        }
        let shift = i32::from(rq.shift.get(o).map_or(0, |s| *s as i8));
        let v = multiply_by_quantized_multiplier(acc as i32, i32_at(rq.multiplier, o), shift);
        *y = v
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

    /// A layer as the blob stores it: packed weights and the bias with `zp` folded in.
    fn stored(
        w: &[u8],
        n_in: usize,
        n_out: usize,
        bias: &[i32],
        zp: i32,
    ) -> (std::vec::Vec<u8>, std::vec::Vec<u8>) {
        let mut packed = std::vec![0u8; int8_weights::packed_len(n_in, n_out)];
        int8_weights::pack(w, n_in, n_out, &mut packed).unwrap();
        let folded: std::vec::Vec<i32> = bias
            .iter()
            .zip(w.chunks(n_in))
            .map(|(b, row)| int8_weights::folded_bias(*b, row, zp))
            .collect();
        (packed, le_i32(&folded))
    }

    /// A random int8 layer in both forms: row-major weights with their requantization, and as
    /// the blob stores it (packed, `zp_in` folded into the bias).
    struct Int8Layer {
        weights: std::vec::Vec<u8>,
        bias: std::vec::Vec<u8>,
        multiplier: std::vec::Vec<u8>,
        shift: std::vec::Vec<u8>,
        packed: std::vec::Vec<u8>,
        folded: std::vec::Vec<u8>,
        zp_out: i32,
        relu: bool,
    }

    impl Int8Layer {
        fn new(
            w: &[i8],
            n_in: usize,
            bias: &[i32],
            d: &[f64],
            zp_in: i32,
            zp_out: i32,
            relu: bool,
        ) -> Self {
            let weights: std::vec::Vec<u8> = w.iter().map(|v| *v as u8).collect();
            let (multiplier, shift) = multipliers(d);
            let (packed, folded) = stored(&weights, n_in, bias.len(), bias, zp_in);
            Self {
                bias: le_i32(bias),
                weights,
                multiplier,
                shift,
                packed,
                folded,
                zp_out,
                relu,
            }
        }

        /// The row-major layer's requantization.
        fn requant(&self) -> Requant<'_> {
            Requant {
                bias: &self.bias,
                multiplier: &self.multiplier,
                shift: &self.shift,
                output_zero_point: self.zp_out,
                output_min: if self.relu { self.zp_out } else { -128 },
            }
        }

        /// The stored layer's: the folded bias.
        fn stored_requant(&self) -> Requant<'_> {
            Requant {
                bias: &self.folded,
                ..self.requant()
            }
        }
    }

    #[test]
    fn i8_known_values() {
        // w = [[2, -3]], x = [5, 7] with zp 1 → x_off = [4, 6]; acc = 8 − 18 + 100 = 90;
        // multiplier 0.5 → 45, + zp_out 3 = 48. Stored: bias 100 − 1·(2 − 3) = 101.
        let w = [2u8, (-3i8) as u8];
        let (packed, folded) = stored(&w, 2, 1, &[100], 1);
        assert_eq!(packed, [2, 0, 0, 0, 0xFD, 0xFF, 0, 0]);
        assert_eq!(folded, 101i32.to_le_bytes());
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
        fully_connected_i8(
            &packed,
            &[5, 7],
            &Requant {
                bias: &folded,
                ..rq
            },
            &mut out,
        );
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
    fn fused_requant_check_takes_exactly_its_range() {
        let limit = FUSED_BIAS_LIMIT;
        let ok = |bias: &[i32], shift: &[i8]| {
            let (b, m) = (le_i32(bias), le_i32(&std::vec![1 << 30; bias.len()]));
            let s: std::vec::Vec<u8> = shift.iter().map(|v| *v as u8).collect();
            let rq = Requant {
                bias: &b,
                multiplier: &m,
                shift: &s,
                output_zero_point: 0,
                output_min: -128,
            };
            FusedRequant::check(&rq, bias.len()).is_some()
        };
        assert!(ok(&[-limit, limit, 0], &[-31, -1, -8]));
        assert!(!ok(&[-limit - 1, 0, 0], &[-8, -8, -8]));
        assert!(!ok(&[0, limit + 1, 0], &[-8, -8, -8]));
        assert!(!ok(&[0, 0, 0], &[-8, 0, -8]));
        assert!(!ok(&[0, 0, 0], &[-32, -8, -8]));
        assert!(!ok(&[0, 0, 0], &[-8, -8, 3]));
        // Fewer parameters than outputs: refused, not read past.
        let rq = Requant {
            bias: &[0; 8],
            multiplier: &[0; 8],
            shift: &[0xF8; 2],
            output_zero_point: 0,
            output_min: -128,
        };
        assert!(FusedRequant::check(&rq, 2).is_some());
        assert!(FusedRequant::check(&rq, 3).is_none());
    }

    #[test]
    fn on_target_kernels_equal_reference() {
        // [[2, -3], [1, 1]] · ([5, 7] − 1) + [100, -7] = [90, 3]
        let (w, bias) = stored(&[2u8, (-3i8) as u8, 1, 1], 2, 2, &[100, -7], 1);
        let mut acc = [0i32; 2];
        accumulate_i8_on_target(&w, &bias, &[5, 7], &mut acc);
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
        fully_connected_i8_on_target(&w, &[5, 7], &rq, &mut out);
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
            let l = Int8Layer::new(&w, x.len(), &bias, &d, zp_in, zp_out, relu);
            let (wb, packed, rq, stored_rq) = (&l.weights, &l.packed, l.requant(), l.stored_requant());
            let mut fast = std::vec![0i8; n_out];
            let mut slow = std::vec![0i8; n_out];
            let mut decoded = std::vec![0i8; n_out];
            fully_connected_i8(packed, &x, &stored_rq, &mut fast);
            fully_connected_i8_reference(wb, &x, zp_in, &rq, &mut slow);
            fully_connected_i8_packed_reference(packed, &x, &stored_rq, &mut decoded);
            prop_assert_eq!(&fast, &slow);
            prop_assert_eq!(&decoded, &slow);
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
        fn on_target_kernel_equals_reference_exactly((w, x, zp_in, bias, d, zp_out, relu, n_out) in int8_layer()) {
            let l = Int8Layer::new(&w, x.len(), &bias, &d, zp_in, zp_out, relu);
            let mut fast = std::vec![0i8; n_out];
            let mut slow = std::vec![0i8; n_out];
            fully_connected_i8_on_target(&l.packed, &x, &l.stored_requant(), &mut fast);
            fully_connected_i8_reference(&l.weights, &x, zp_in, &l.requant(), &mut slow);
            prop_assert_eq!(fast, slow);
            let x_off: std::vec::Vec<i16> = x.iter().map(|v| (i32::from(*v) - zp_in) as i16).collect();
            let mut acc_fast = std::vec![0i32; n_out];
            let mut acc_slow = std::vec![0i32; n_out];
            accumulate_i8_on_target(&l.packed, &l.folded, &x, &mut acc_fast);
            accumulate_reference(&l.weights, &l.bias, &x_off, &mut acc_slow);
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
