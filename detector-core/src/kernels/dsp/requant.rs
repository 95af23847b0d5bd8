//! TFLite's double-rounding requantization on the DSP extension: of one accumulator
//! ([`requantize`]), and the loop over a layer's accumulators with the activation table applied
//! in it ([`requantize_layer`]).

use core::arch::asm;

use super::Accs;
use crate::blob::LUT_LEN;

/// The requantization of `{v}` (shift `{s}` sign-extended, multiplier `{m}`, zero point `{zp}`)
/// to `[-128, 127]`, with `{l}`, `{lo}`, `{hi}` as scratch: 18 instructions. See [`requantize`].
macro_rules! requant_body {
    () => {
        concat!(
            "bic {l}, {s}, {s}, asr #31\n",
            "and {l}, {l}, #31\n",
            "lsl {v}, {v}, {l}\n",
            "smull {lo}, {hi}, {v}, {m}\n",
            "adds {lo}, {lo}, #0x40000000\n",
            "adc {hi}, {hi}, #0\n",
            "qadd {hi}, {hi}, {hi}\n",
            "orr {v}, {hi}, {lo}, lsr #31\n",
            "rsb {l}, {s}, #0\n",
            "usat {l}, #5, {l}\n",
            "add {v}, {v}, {v}, asr #31\n",
            "sub {lo}, {l}, #1\n",
            "asr {lo}, {v}, {lo}\n",
            "and {lo}, {lo}, #1\n",
            "asr {v}, {v}, {l}\n",
            "add {v}, {v}, {lo}\n",
            "qadd {v}, {v}, {zp}\n",
            "ssat {v}, #8, {v}\n",
        )
    };
}

/// TFLite's double-rounding requantization, zero point and clamp of one accumulator, exactly as
/// the portable kernel's (`multiply_by_quantized_multiplier`, `saturating_add`, `clamp`) for
/// every `acc`, `multiplier`, `shift`, and a zero point and `output_min` in `[-128, 127]`:
/// - `x = (a·m + 2^30) >> 31`, floored, equals the reference's nudge-and-truncate quotient
///   (for a negative product, truncating `(p + 1 − 2^30) / 2^31` is flooring `(p + 2^30) / 2^31`);
///   `qadd` of the high word saturates exactly the one overflow, `a = m = i32::MIN`;
/// - dividing by `2^e` rounding half away from zero is `(y >> e) + ((y >> (e − 1)) & 1)` with
///   `y = x − [x < 0]`; for `e = 0` the register shift by `e − 1` reads 255 and gives the sign,
///   so the sum is `y + [y < 0] = x`. `x ≥ i32::MIN + 1`, so `y` never wraps;
/// - `qadd` adds the zero point saturating, `ssat #8` clamps, a compare applies `output_min`.
#[inline(always)]
pub fn requantize(acc: i32, multiplier: i32, shift: i8, zero_point: i32, output_min: i32) -> i8 {
    requantize_to_i8(acc, multiplier, shift, zero_point).max(output_min) as i8
}

/// [`requantize`] without `output_min` (the clamp to `[-128, 127]` only): 18 instructions.
#[inline(always)]
fn requantize_to_i8(acc: i32, multiplier: i32, shift: i8, zero_point: i32) -> i32 {
    let mut v = acc;
    // SAFETY: register arithmetic only.
    unsafe {
        asm!(
            requant_body!(),
            v = inout(reg) v,
            m = in(reg) multiplier,
            s = in(reg) i32::from(shift),
            zp = in(reg) zero_point,
            l = out(reg) _,
            lo = out(reg) _,
            hi = out(reg) _,
            options(pure, nomem, nostack),
        );
    }
    v
}

/// The requantization loop of a layer without a fused ReLU (`output_min` −128): per channel
/// the accumulator to int8 exactly as [`requantize_to_i8`], then, with `$finish`, through the
/// activation table or back from the table index. For shifts in `[-31, -1]` (every channel of
/// a calibrated layer: multipliers below ½) it takes a short form, 15 instructions from the loads
/// to the index, against 23 for the general form the other shifts branch to:
/// - `x` is the saturating rounding doubling high multiply as in [`requant_body`] (5);
/// - with `e = −s ≥ 1` and `y = x − [x < 0]`, the round-half-away division `(y >> e) +
///   ((y >> (e − 1)) & 1)` is `⌈t / 2⌉ = ⌊(t + 1) / 2⌋` for `t = y >> (e − 1)`; adding
///   `2·zp + 257` before halving folds in the zero point and the table offset (+128), and `usat
///   #8` of the halved sum (`usat …, asr #1`) clamps to `[0, 255]`, the clamp to `[−128, 127]`
///   plus 128. `qadd` keeps `t` + 511 from wrapping: a `t` that close to `i32::MAX` clamps to
///   255 either way; `x ≥ i32::MIN + 1`, so `y` does not wrap either.
///
/// `{k}` holds `2·zp + 257`; the general form ([`requant_body`]'s instructions) needs two
/// scratch registers more and borrows `{k}` and `{lut}` (saved below `sp`), recovering `zp`
/// from `{k}`. Twelve registers: all the allocator has.
macro_rules! requant_loop {
    ($finish:expr) => {
        concat!(
            "40:\n",
            "ldr {v}, [{pa}], #4\n",
            "ldr {m}, [{pm}], #4\n",
            "ldrsb {e}, [{ps}], #1\n",
            "mvn {e}, {e}\n",
            "cmp {e}, #30\n",
            "bhi 42f\n",
            "smull {lo}, {hi}, {v}, {m}\n",
            "adds {lo}, {lo}, #0x40000000\n",
            "adc {hi}, {hi}, #0\n",
            "qadd {hi}, {hi}, {hi}\n",
            "orr {v}, {hi}, {lo}, lsr #31\n",
            "add {v}, {v}, {v}, asr #31\n",
            "asr {v}, {v}, {e}\n",
            "qadd {v}, {v}, {k}\n",
            "usat {v}, #8, {v}, asr #1\n",
            "41:\n",
            $finish,
            "strb {v}, [{po}], #1\n",
            "cmp {po}, {end}\n",
            "bne 40b\n",
            "b 43f\n",
            "42:\n",
            // The general form: `requant_body` with {e} as {s}, {k} as {zp}, {lut} as {l}.
            "mvn {e}, {e}\n",
            "strd {k}, {lut}, [sp, #-8]!\n",
            "subw {k}, {k}, #257\n",
            "asr {k}, {k}, #1\n",
            "bic {lut}, {e}, {e}, asr #31\n",
            "and {lut}, {lut}, #31\n",
            "lsl {v}, {v}, {lut}\n",
            "smull {lo}, {hi}, {v}, {m}\n",
            "adds {lo}, {lo}, #0x40000000\n",
            "adc {hi}, {hi}, #0\n",
            "qadd {hi}, {hi}, {hi}\n",
            "orr {v}, {hi}, {lo}, lsr #31\n",
            "rsb {lut}, {e}, #0\n",
            "usat {lut}, #5, {lut}\n",
            "add {v}, {v}, {v}, asr #31\n",
            "sub {lo}, {lut}, #1\n",
            "asr {lo}, {v}, {lo}\n",
            "and {lo}, {lo}, #1\n",
            "asr {v}, {v}, {lut}\n",
            "add {v}, {v}, {lo}\n",
            "qadd {v}, {v}, {k}\n",
            "ssat {v}, #8, {v}\n",
            "add {v}, {v}, #128\n",
            "ldrd {k}, {lut}, [sp], #8\n",
            "b 41b\n",
            "43:\n",
        )
    };
}

/// [`requant_loop`] as one `asm!` block over the operands of [`requantize_layer`].
macro_rules! requant_asm {
    ($finish:expr, $lut:expr, $accs:ident, $mult:ident, $shift:ident, $po:ident, $n:ident, $k:ident) => {
        asm!(
            requant_loop!($finish),
            pa = inout(reg) $accs.as_ptr() => _,
            pm = inout(reg) $mult.as_ptr() => _,
            ps = inout(reg) $shift.as_ptr() => _,
            po = inout(reg) $po => _,
            end = in(reg) $po.wrapping_add($n),
            k = inout(reg) $k => _,
            lut = inout(reg) $lut => _,
            v = out(reg) _,
            m = out(reg) _,
            e = out(reg) _,
            lo = out(reg) _,
            hi = out(reg) _,
        )
    };
}

/// Requantizes `accs[..out.len()]` (`output_min` −128) into `out`, through `lut` when given:
/// `out[o] = lut[requantize_to_i8(acc[o], …) + 128]`, or the requantized value itself.
///
/// Callers guarantee `mult` and `shift` hold `out.len()` entries, `accs` has `out.len()`
/// initialised words and `zero_point` is in `[-128, 127]`.
#[inline(never)]
pub(super) fn requantize_layer(
    accs: &Accs,
    mult: &[[u8; 4]],
    shift: &[u8],
    zero_point: i32,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    let n = out.len();
    if n == 0 || mult.len() < n || shift.len() < n || n > accs.len() {
        return;
    }
    let k = 2 * zero_point + 257;
    let po = out.as_mut_ptr();
    // SAFETY: reads `n` words at `accs` (initialised: the callers' guarantee), `n` unaligned
    // words at `mult`, `n` bytes at `shift` and bytes `0..=255` of `lut` (an index from `usat
    // #8`); writes the `n` bytes of `out` and 8 bytes below `sp`, restored. All checked above.
    unsafe {
        match lut {
            Some(table) => requant_asm!(
                "ldrb {v}, [{lut}, {v}]\n",
                table.as_ptr(),
                accs,
                mult,
                shift,
                po,
                n,
                k
            ),
            None => requant_asm!(
                "sub {v}, {v}, #128\n",
                core::ptr::null::<u8>(),
                accs,
                mult,
                shift,
                po,
                n,
                k
            ),
        }
    }
}
