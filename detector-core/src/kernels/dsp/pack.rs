//! The activations packed for `SMLAD`, once per layer, in the order of the weights' lanes
//! (see the module header: words `(x0, x2)`, `(x1, x3)` per input quad).

use core::arch::asm;

use super::Words;
use crate::int8_weights;

/// Packs the raw int8 `x` (`x.len()` in 1..=`MAX_LAYER_WIDTH`) for `SMLAD`: per 4 inputs
/// `x0 | x2 << 16` and `x1 | x3 << 16` (sign-extended 16-bit lanes), the last quad
/// zero-padded; returns the quad count.
#[inline(always)]
pub(super) fn pack(x: &[i8], words: &mut Words) -> usize {
    let (quads, tail) = x.as_chunks::<4>();
    let pairs = words.as_chunks_mut::<2>().0;
    if !quads.is_empty() && quads.len() <= pairs.len() {
        // SAFETY: reads the `4 · quads.len()` bytes of `quads` (any alignment: `ldr` takes
        // unaligned words on the M4) and writes `quads.len()` word pairs into `pairs` (word
        // aligned, long enough: checked above); nothing else.
        unsafe {
            asm!(
                "7:",
                "ldr {e}, [{src}], #4",
                "sxtb16 {o}, {e}, ror #8",
                "sxtb16 {e}, {e}",
                "strd {e}, {o}, [{dst}], #8",
                "subs {n}, {n}, #1",
                "bne 7b",
                src = inout(reg) quads.as_ptr() => _,
                dst = inout(reg) pairs.as_mut_ptr() => _,
                n = inout(reg) quads.len() => _,
                e = out(reg) _,
                o = out(reg) _,
                options(nostack),
            );
        }
    }
    if let (false, Some(w)) = (tail.is_empty(), pairs.get_mut(quads.len())) {
        let lane = |k: usize| tail.get(k).map_or(0, |v| u32::from(*v as i16 as u16));
        w[0].write(lane(0) | lane(2) << 16);
        w[1].write(lane(1));
    }
    int8_weights::quads(x.len())
}
