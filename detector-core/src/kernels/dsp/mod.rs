//! int8 fully connected layers on the Cortex-M DSP extension (SXTB16 / SMLAD), after CMSIS-NN's
//! `arm_fully_connected_s8` (no code taken from it): several output rows per pass sharing the
//! activation loads, the input zero point folded into the bias at export.
//!
//! **Invariant: every result is bit-identical to the portable kernels'** ([`super::fully_connected_i8`]
//! and [`super::accumulate_i8`]), for every input; shapes and parameters outside what these
//! kernels take (widths above `MAX_LAYER_WIDTH`, short slices, weights not on a word boundary,
//! zero points outside `[-128, 127]`) go to the portable kernels. Both compute the same exact
//! integer sums (the pair trick of [`super`]'s header: no sum wraps), and modular addition of
//! the bias does not depend on the order of its terms. The requantization is TFLite's double
//! rounding ([`requantize`], and the fused loop of [`requantize_layer`]).
//!
//! The weights are the blob's, read in place, in the layout of [`crate::int8_weights`]: a lane
//! holds `w_even + 256 · w_odd` of a row pair, so per two lanes (4 MACs of two rows) `SMLAD`
//! of the raw word accumulates `S = A_even + 256 · A_odd`, `SXTB16` of it gives the even row's
//! weights and a second `SMLAD` `A_even`; `A_odd = (S − A_even) >> 8` once per row pair. The
//! activations are packed once per layer into a stack buffer in the lanes' order (`SXTB16` and
//! `SXTB16 …, ROR #8` of 4 inputs: words `(x0, x2)`, `(x1, x3)`), so no offset work is left. A
//! pass takes two row pairs (4 rows) from two pointers: per input quad one `LDRD` of the two
//! activation words and one `LDRD` of 8 weight bytes per pair, 15 instructions per 16 MACs,
//! two quads per loop turn (entered at the second for an odd count); a last pair or two run
//! the same loop for one pair (8 per 8 MACs). `LDRD` needs word-aligned addresses: the blob
//! puts every layer's weights on a 4-byte boundary and pairs are multiples of 8 bytes long.
//!
//! The encoder's hidden layers take [`fully_connected_i8_fused`] instead when their parameters
//! passed [`super::FusedRequant`]'s check (every calibrated layer): one row pair per pass
//! through a straight chain of `LDM`-fed blocks entered at a computed address (14 instructions
//! per 16 MACs, no loop test), the sums started at the biases and both rows requantized in the
//! pass's epilogue (`SMMULR` of the doubled accumulator), no accumulator stored. The code
//! above stays for the other layers, the last layer and the kernel check.
//!
//! One file each: `pack` (the activations in the lanes' order), `mac` (the 4-row and one-pair
//! loops, and the [`Layer`] that checks and runs them), `requant` (the requantization of one
//! accumulator and of a layer's), `fused` (the fused chain); the entry points are here.

use core::mem::MaybeUninit;

use super::Requant;
use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;

// Declared in the order their functions stood in before the split, which is the order rustc
// emits them in and so the images' layout; one per group, as rustfmt sorts a group.
mod pack;

mod mac;

mod requant;

mod fused;

pub use fused::fully_connected_i8_fused;
use mac::Layer;
pub use requant::requantize;
use requant::requantize_layer;

// The packed activations hold whole quads.
const _: () = assert!(MAX_LAYER_WIDTH.is_multiple_of(4));

/// Activation words: two per 4 inputs.
const WORDS: usize = MAX_LAYER_WIDTH / 2;

/// A layer's packed activations (only the words of its quads are written).
type Words = [MaybeUninit<u32>; WORDS];

/// A layer's accumulators (all `n_out` of them written before any is read).
type Accs = [MaybeUninit<i32>; MAX_LAYER_WIDTH];

/// int8 fully connected on the DSP extension: [`super::fully_connected_i8`], bit-identical
/// outputs.
pub fn fully_connected_i8(weights: &[u8], x: &[i8], rq: &Requant<'_>, out: &mut [i8]) {
    fully_connected_i8_lut(weights, x, rq, None, out);
}

/// [`fully_connected_i8`], then the activation table `lut` (`out[o] = lut[out[o] + 128]`) when
/// given: bit-identical to the portable kernel followed by the table, the table applied in
/// the requantization loop.
pub fn fully_connected_i8_lut(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    let n_out = out.len();
    let bias = rq.bias.as_chunks::<4>().0.get(..n_out);
    let mult = rq.multiplier.as_chunks::<4>().0.get(..n_out);
    let shift = rq.shift.get(..n_out);
    let in_range = |v: i32| (-128..=127).contains(&v);
    let ok = in_range(rq.output_zero_point) && in_range(rq.output_min);
    let mut words = [const { MaybeUninit::uninit() }; WORDS];
    let layer = Layer::new(weights, x, n_out, &mut words).filter(|_| ok);
    let (Some(layer), Some(bias), Some(mult), Some(shift)) = (layer, bias, mult, shift) else {
        super::fully_connected_i8(weights, x, rq, out);
        return super::apply_lut(lut, out);
    };
    let mut accs = [const { MaybeUninit::uninit() }; MAX_LAYER_WIDTH];
    layer.run(bias, n_out, &mut accs);
    let (zp, min) = (rq.output_zero_point, rq.output_min);
    if min == -128 {
        // No fused ReLU: the clamp to [-128, 127] is all, the table applied in the same loop.
        return requantize_layer(&accs, mult, shift, zp, lut, out);
    }
    let outputs = out.iter_mut().zip(&accs).zip(mult.iter().zip(shift));
    for ((y, a), (m, s)) in outputs {
        // SAFETY: `run` wrote `accs[o]` for every `o < n_out`.
        let acc = unsafe { a.assume_init() };
        *y = requantize(acc, i32::from_le_bytes(*m), *s as i8, zp, min);
    }
    super::apply_lut(lut, out);
}

/// The int32 accumulators on the DSP extension: [`super::accumulate_i8`], bit-identical.
pub fn accumulate(weights: &[u8], bias: &[u8], x: &[i8], out: &mut [i32]) {
    let n_out = out.len();
    let init = bias.as_chunks::<4>().0.get(..n_out);
    let mut words = [const { MaybeUninit::uninit() }; WORDS];
    let layer = Layer::new(weights, x, n_out, &mut words);
    let (Some(layer), Some(init)) = (layer, init) else {
        return super::accumulate_i8(weights, bias, x, out);
    };
    let mut accs = [const { MaybeUninit::uninit() }; MAX_LAYER_WIDTH];
    layer.run(init, n_out, &mut accs);
    for (y, a) in out.iter_mut().zip(&accs) {
        // SAFETY: `run` wrote `accs[o]` for every `o < n_out`.
        *y = unsafe { a.assume_init() };
    }
}
