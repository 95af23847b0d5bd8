//! Integer requantization, bit-exact with TFLite Micro and CMSIS-NN (double rounding).
//!
//! A quantized value `q` stands for the real number `(q - zero_point) * scale`. A fully connected
//! layer accumulates in `i32` and brings the accumulator back to int8 with a real multiplier
//! `d = s_in * s_w / s_out`, stored as a Q31 mantissa and a power-of-two shift
//! ([`quantize_multiplier`]). [`multiply_by_quantized_multiplier`] applies it with the two
//! roundings of TFLite's default build; the golden vectors of the project notes are tests below.
//!
//! ```
//! use detector_core::quant::{multiply_by_quantized_multiplier, quantize_multiplier};
//! let (m, shift) = quantize_multiplier(0.0123);
//! assert_eq!((m, shift), (1690499128, -6));
//! assert_eq!(multiply_by_quantized_multiplier(-12345, m, shift), -152);
//! ```

/// Splits a non-negative real multiplier into a Q31 mantissa and a shift (TFLite's
/// `QuantizeMultiplier`): `d ≈ m · 2^(shift − 31)`, `m` in `[2^30, 2^31)`.
///
/// Host-side only in practice (the device reads `m` and `shift` from the blob), but `no_std`
/// clean. Negative or non-finite multipliers, which no calibration produces, map to `(0, 0)`.
pub fn quantize_multiplier(d: f64) -> (i32, i32) {
    if d.is_nan() || d <= 0.0 || d.is_infinite() {
        return (0, 0);
    }
    let (frac, mut shift) = frexp(d);
    let mut q = libm::round(frac * (1i64 << 31) as f64) as i64;
    if q == 1i64 << 31 {
        q /= 2;
        shift += 1;
    }
    if shift < -31 {
        return (0, 0);
    }
    if shift > 30 {
        // Out of the representable range: saturate rather than wrap.
        return (i32::MAX, 30);
    }
    (q as i32, shift)
}

/// `frexp` for positive finite doubles: `d = frac · 2^exp` with `frac` in `[0.5, 1)`.
fn frexp(d: f64) -> (f64, i32) {
    let (frac, exp) = libm::frexp(d);
    (frac, exp)
}

/// `(a · b · 2) >> 32` with rounding to nearest, saturating the single overflow case.
#[inline(always)]
pub fn saturating_rounding_doubling_high_mul(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let ab = a as i64 * b as i64;
    let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
    ((ab + nudge) / (1i64 << 31)) as i32
}

/// `x / 2^exponent` rounded to nearest, ties away from zero (gemmlowp's `RoundingDivideByPOT`).
/// `exponent` is taken modulo 32 (the blob loader admits only 0..=31).
#[inline(always)]
pub fn rounding_divide_by_pot(x: i32, exponent: i32) -> i32 {
    let e = (exponent as u32) & 31;
    let mask = ((1u32 << e) - 1) as i32;
    let remainder = x & mask;
    let threshold = (mask >> 1) + i32::from(x < 0);
    (x >> e) + i32::from(remainder > threshold)
}

/// Applies a quantized multiplier to an accumulator, double rounding (TFLite default build).
///
/// A positive `shift` scales `x` up first; like TFLite's `x * (1 << shift)` it wraps on
/// overflow, which calibrated multipliers (d < 1, so `shift ≤ 0`) never reach.
#[inline(always)]
pub fn multiply_by_quantized_multiplier(x: i32, multiplier: i32, shift: i32) -> i32 {
    let left = shift.max(0) as u32;
    let right = (-shift.max(-31)).max(0);
    rounding_divide_by_pot(
        saturating_rounding_doubling_high_mul(x.wrapping_shl(left), multiplier),
        right,
    )
}

/// `libm::roundf(v) as i32` (round half away from zero; `as` saturates, NaN gives 0), for every
/// `f32`, without the float rounding routine: truncate (`as i32`, one conversion instruction on
/// an FPU), then step away from zero when the remainder is at least ½. The remainder `v − t` is
/// exact: for |v| < 2^24 `t` is representable and `v − t` is Sterbenz-exact (same sign, |t| ≤
/// |v| < 2|t| or t = 0), above that every `f32` is an integer and the remainder is 0; beyond
/// the `i32` range `t` saturates, and so does the step.
#[inline(always)]
pub fn round_to_i32(v: f32) -> i32 {
    let t = v as i32;
    let r = v - t as f32;
    if r >= 0.5 {
        t.saturating_add(1)
    } else if r <= -0.5 {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Quantizes a real value to int8 with the given scale and zero point (round half away from zero).
#[inline]
pub fn quantize_i8(x: f32, scale: f32, zero_point: i32) -> i8 {
    // NaN and huge values clamp instead of wrapping: the rounding saturates, then the clamp.
    round_to_i32(x / scale)
        .saturating_add(zero_point)
        .clamp(-128, 127) as i8
}

/// The real value of an int8 quantity.
#[inline]
pub fn dequantize_i8(q: i8, scale: f32, zero_point: i32) -> f32 {
    (i32::from(q) - zero_point) as f32 * scale
}

/// Largest int16 activation magnitude: symmetric, so −32768 is never produced.
pub const I16_MAX: i32 = 32767;

/// Quantizes a real value to a symmetric int16 activation (round half away from zero, clamp
/// to ±32767).
#[inline]
pub fn quantize_i16(x: f32, scale: f32) -> i16 {
    round_to_i32(x / scale).clamp(-I16_MAX, I16_MAX) as i16
}

/// The real value of a symmetric int16 activation.
#[inline]
pub fn dequantize_i16(q: i16, scale: f32) -> f32 {
    f32::from(q) * scale
}

/// An int16 activation through a [`crate::blob::LUT16_LEN`]-entry table (little-endian i16
/// bytes): the table holds f at every 128th input code from −32768; between two entries the
/// value is interpolated, rounding half up.
#[inline]
pub fn lut16_lookup(lut: &[u8], x: i16) -> i16 {
    let u = (i32::from(x) + 32768) as usize;
    let (k, r) = (u >> 7, (u & 127) as i32);
    let at = |i: usize| match lut.get(2 * i..2 * i + 2) {
        Some(&[a, b]) => i32::from(i16::from_le_bytes([a, b])),
        _ => 0,
    };
    let (y0, y1) = (at(k), at(k + 1));
    (y0 + (((y1 - y0) * r + 64) >> 7)).clamp(-I16_MAX, I16_MAX) as i16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lut16_interpolates_between_entries_and_hits_them_exactly() {
        // f(u) = u / 4 on the entry grid: entry k holds 32·k − 8192 (the code −32768 + 128·k, /4).
        let lut: std::vec::Vec<u8> = (0..crate::blob::LUT16_LEN)
            .flat_map(|k| ((32 * k as i32 - 8192) as i16).to_le_bytes())
            .collect();
        assert_eq!(lut16_lookup(&lut, -32768), -8192);
        assert_eq!(lut16_lookup(&lut, 0), 0);
        assert_eq!(lut16_lookup(&lut, 128), 32);
        // Between entries: 64/128 of the way from 0 to 32.
        assert_eq!(lut16_lookup(&lut, 64), 16);
        assert_eq!(lut16_lookup(&lut, 2), 1); // 0.5 rounds up
        assert_eq!(lut16_lookup(&lut, -1), 0); // −0.25 rounds to 0
        assert_eq!(lut16_lookup(&lut, 32767), 8192);
        // A short table never panics.
        assert_eq!(lut16_lookup(&lut[..4], 32767), 0);
    }

    /// The golden vectors of `notes/quantization.md`: (d, m, shift, x, result).
    const GOLDEN: [(f64, i32, i32, i32, i32); 5] = [
        (0.0039215686, 1077952569, -7, 1000, 4),
        (0.5, 1073741824, 0, -3, -1),
        (0.25, 1073741824, -1, -6, -2),
        (0.0123, 1690499128, -6, -12345, -152),
        (0.75, 1610612736, 0, 7, 5),
    ];

    #[test]
    fn golden_multipliers() {
        for (d, m, shift, _, _) in GOLDEN {
            assert_eq!(quantize_multiplier(d), (m, shift), "d = {d}");
        }
    }

    #[test]
    fn golden_requantization() {
        for (d, m, shift, x, want) in GOLDEN {
            assert_eq!(
                multiply_by_quantized_multiplier(x, m, shift),
                want,
                "d = {d}, x = {x}"
            );
        }
    }

    #[test]
    fn double_rounding_differs_from_single_on_negative_midpoint() {
        // −6 · 0.25 = −1.5: single rounding gives −1 (ties toward +∞ after one shift),
        // the double-rounded TFLite default gives −2. We pin the double-rounded result.
        let (m, shift) = quantize_multiplier(0.25);
        assert_eq!(multiply_by_quantized_multiplier(-6, m, shift), -2);
    }

    #[test]
    fn multiplier_edge_cases() {
        assert_eq!(quantize_multiplier(0.0), (0, 0));
        assert_eq!(quantize_multiplier(-1.0), (0, 0));
        assert_eq!(quantize_multiplier(f64::NAN), (0, 0));
        assert_eq!(quantize_multiplier(1e-12), (0, 0)); // shift < −31
                                                        // Carry case: a fraction that rounds to 2^31 becomes 2^30 with shift + 1.
        let (m, shift) = quantize_multiplier(0.999_999_999_9);
        assert_eq!((m, shift), (1 << 30, 1));
        let (m, shift) = quantize_multiplier(3.0);
        assert_eq!((m, shift), (1610612736, 2));
        assert_eq!(multiply_by_quantized_multiplier(10, m, shift), 30);
    }

    #[test]
    fn srdhm_saturates() {
        assert_eq!(
            saturating_rounding_doubling_high_mul(i32::MIN, i32::MIN),
            i32::MAX
        );
        assert_eq!(
            saturating_rounding_doubling_high_mul(1 << 30, 1 << 30),
            1 << 29
        );
    }

    #[test]
    fn rounding_divide_ties_away_from_zero() {
        assert_eq!(rounding_divide_by_pot(5, 1), 3);
        assert_eq!(rounding_divide_by_pot(-5, 1), -3);
        assert_eq!(rounding_divide_by_pot(4, 1), 2);
        assert_eq!(rounding_divide_by_pot(-4, 1), -2);
        assert_eq!(rounding_divide_by_pot(7, 0), 7);
    }

    /// The rounding equals libm's `roundf` then `as i32` on every f32 class: exhaustive over
    /// a stride of the bit patterns, and on the halfway points and their neighbours.
    #[test]
    fn round_to_i32_equals_roundf() {
        let reference = |v: f32| {
            let q = libm::roundf(v);
            if q.is_nan() {
                0
            } else {
                q as i32
            }
        };
        let mut bits = 0u32;
        loop {
            let v = f32::from_bits(bits);
            assert_eq!(round_to_i32(v), reference(v), "{v:e} ({bits:#x})");
            let (next, wrapped) = bits.overflowing_add(997);
            if wrapped {
                break;
            }
            bits = next;
        }
        for k in -300_000i32..300_000 {
            let half = k as f32 + 0.5;
            for v in [
                half,
                f32::from_bits(half.to_bits() - 1),
                f32::from_bits(half.to_bits() + 1),
            ] {
                assert_eq!(round_to_i32(v), reference(v), "{v:e}");
                assert_eq!(round_to_i32(-v), reference(-v), "{:e}", -v);
            }
        }
        for v in [
            0.0,
            -0.0,
            0.49999997,
            -0.49999997,
            8388607.5,
            16777215.0,
            2147483520.0,
            2147483648.0,
            -2147483648.0,
            -2147483904.0,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ] {
            assert_eq!(round_to_i32(v), reference(v), "{v:e}");
        }
    }

    #[test]
    fn quantize_round_trip_and_clamps() {
        assert_eq!(quantize_i8(0.5, 0.01, -3), 47);
        assert_eq!(dequantize_i8(47, 0.01, -3), 0.5);
        assert_eq!(quantize_i8(1e9, 0.01, 0), 127);
        assert_eq!(quantize_i8(-1e9, 0.01, 0), -128);
        assert_eq!(quantize_i8(f32::NAN, 0.01, 5), 5);
        assert_eq!(quantize_i16(0.5, 0.001), 500);
        assert_eq!(quantize_i16(-0.0015, 0.001), -2);
        assert_eq!(quantize_i16(1e9, 0.001), 32767);
        assert_eq!(quantize_i16(-1e9, 0.001), -32767);
        assert_eq!(quantize_i16(f32::NAN, 0.001), 0);
        assert_eq!(dequantize_i16(-2, 0.5), -1.0);
    }
}
