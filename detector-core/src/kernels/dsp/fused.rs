//! The fused layer loop the encoder's hidden layers take ([`fully_connected_i8_fused`]): per
//! row pair, a straight chain of `LDM`-fed multiply-accumulate blocks entered at a computed
//! address, then both rows requantized in the pass's epilogue, no accumulator stored.

use core::arch::asm;
use core::mem::MaybeUninit;

use super::mac::Layer;
use super::{fully_connected_i8_lut, Requant, WORDS};
use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;
use crate::kernels::FusedRequant;

/// Two lanes of one pair in the fused chain: `SMLAD` of the raw weight word `$w` and the
/// activation word `$x` into `S` (r10), `SXTB16`, `SMLAD` into `A_even` (r11).
macro_rules! mac4 {
    ($w:literal, $x:literal) => {
        concat!(
            "smlad r10, ",
            $w,
            ", ",
            $x,
            ", r10\n",
            "sxtb16 ",
            $w,
            ", ",
            $w,
            "\n",
            "smlad r11, ",
            $w,
            ", ",
            $x,
            ", r11\n",
        )
    };
}

/// Two quads of one row pair (16 MACs, 14 instructions, 56 bytes: every one a 32-bit
/// encoding, so [`chain`]'s computed entry can count blocks): one `LDM` of the 4 activation
/// words (r12), one of the pair's 4 weight words (lr).
macro_rules! block {
    () => {
        concat!(
            "ldm.w r12!, {{r0-r3}}\n",
            "ldm.w lr!, {{r4, r5, r8, r9}}\n",
            mac4!("r4", "r0"),
            mac4!("r5", "r1"),
            mac4!("r8", "r2"),
            mac4!("r9", "r3"),
        )
    };
}

/// Four blocks (64 MACs of a row pair).
macro_rules! block4 {
    () => {
        concat!(block!(), block!(), block!(), block!())
    };
}

/// 16 blocks: the widest layer (`MAX_LAYER_WIDTH` = 128 inputs, 32 quads).
macro_rules! chain {
    () => {
        concat!(block4!(), block4!(), block4!(), block4!())
    };
}
const _: () = assert!(MAX_LAYER_WIDTH == 128);

/// The fused layer loop (see [`fused_layer`]): row pair after row pair, the multiply-accumulate
/// chain entered at the block that leaves as many blocks as the layer has quad pairs (after a
/// half block for an odd quad count), then the pair's two requantizations (`r1`, `r0` →
/// output bytes through the table at r9). Registers: the chain takes all twelve (activations
/// r0–r3, weights r4, r5, r8, r9, `S` r10, `A_even` r11, activation pointer r12, weights lr),
/// so the per-pair pointers and constants live in a stack frame that one `LDM` reads and one
/// `STM` writes back: slots 0–7 = multipliers, shifts, output, bias (advanced per pair), `k`,
/// table, output end, activations; slot 8 the pass entry, slot 9 the full-block entry.
macro_rules! fused_loop {
    () => {
        concat!(
            // Entry of the chain for `r0` quads: its end less 56 bytes per quad pair, with the
            // Thumb bit.
            "adr r1, 50f\n",
            "lsr r11, r0, #1\n",
            "sub r1, r1, r11, lsl #6\n",
            "add r1, r1, r11, lsl #3\n",
            "orr r1, r1, #1\n",
            "push {{r1}}\n",
            "tst r0, #1\n",
            "beq 44f\n",
            "adr r1, 45f\n",
            "orr r1, r1, #1\n",
            "44:\n",
            "push {{r1}}\n",
            "push {{r2-r5, r8-r10, r12}}\n",
            "b 55f\n",
            // `adr` computes from the word-aligned PC and the assembler resolves it against
            // the section's start: this makes that start word-aligned (the linker otherwise
            // may put a Thumb function on a halfword; measured: every entry 2 bytes off).
            // The padding after the branch is never executed.
            ".p2align 2\n",
            // The odd quad, then on into the chain.
            "45:\n",
            "ldrd r0, r1, [r12], #8\n",
            "ldrd r4, r5, [lr], #8\n",
            mac4!("r4", "r0"),
            mac4!("r5", "r1"),
            "ldr pc, [sp, #36]\n",
            "46:\n",
            chain!(),
            "50:\n",
            ".if 50b - 46b - 16 * 56\n",
            ".error \"a chain block is not 56 bytes\"\n",
            ".endif\n",
            // 2·acc of both rows: S − A_even = 256·acc_odd (the biases were folded into the
            // sums' start), exact; then the frame.
            "sub r0, r10, r11\n",
            "asr r0, r0, #7\n",
            "lsl r1, r11, #1\n",
            "ldm.w sp, {{r2-r5, r8-r10, r12}}\n",
            // x = SMMULR(2·acc, m) = ⌊(acc·m + 2^30) / 2^31⌋, the doubling high multiply.
            "ldr r11, [r2], #4\n",
            "smmulr r1, r1, r11\n",
            "ldr r11, [r2], #4\n",
            "smmulr r0, r0, r11\n",
            // Both shifts in one halfword: `~s` is e − 1 in each byte, and a register shift
            // reads the low byte only.
            "ldrh r11, [r3], #2\n",
            "mvn r11, r11\n",
            "add r1, r1, r1, asr #31\n",
            "add r0, r0, r0, asr #31\n",
            "asr r1, r1, r11\n",
            "lsr r11, r11, #8\n",
            "asr r0, r0, r11\n",
            "add r1, r1, r8\n",
            "add r0, r0, r8\n",
            "usat r1, #8, r1, asr #1\n",
            "usat r0, #8, r0, asr #1\n",
            "ldrb r1, [r9, r1]\n",
            "ldrb r0, [r9, r0]\n",
            "strb r1, [r4], #1\n",
            "strb r0, [r4], #1\n",
            "cmp r4, r10\n",
            "beq 59f\n",
            // The next pair: its sums start at its biases (`A_even` at b_even, `S` at
            // b_even + 256·b_odd), the pointers back to the frame, into the chain.
            "55:\n",
            "ldr r11, [r5], #4\n",
            "ldr r0, [r5], #4\n",
            "add r10, r11, r0, lsl #8\n",
            "stm.w sp, {{r2-r5}}\n",
            "ldr pc, [sp, #32]\n",
            "59:\n",
            "add sp, sp, #40\n",
        )
    };
}

/// One int8 layer in one `asm!` block, the requantization fused into the multiply-accumulate
/// loop (no accumulator buffer): `out[o]` for `o < out.len()` (even, ≥ 2) as
/// `requant::requantize_to_i8` (then through `lut`), exact when every bias is within
/// [`FUSED_BIAS_LIMIT`](crate::kernels::FUSED_BIAS_LIMIT) and every shift in `[-31, -1]` (the
/// caller's [`FusedRequant`]); for other parameters the results may differ, never the memory
/// touched.
///
/// Why it is exact: the sums start at the biases, so `A_even = acc_even` and `S − A_even =
/// 256·acc_odd`, both far from wrapping; `2·acc` then fits, and `SMMULR(2·acc, m)` is
/// `⌊(acc·m + 2^30) / 2^31⌋`, the reference's doubling high multiply (its one saturation,
/// `acc = m = i32::MIN`, cannot occur); the rest is the short form of `requant::requant_loop`.
///
/// Per pair: 14 instructions per 16 MACs in the chain (none for the loop), 30 for both rows'
/// requantization, stores and the pass (see [`fused_loop`]). A layer without a table goes
/// through `OFFSET_TABLE`: one more load per output than a direct store, and one copy of the
/// loop in flash instead of two (the shipped layers all have tables).
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn fused_layer(
    layer: &Layer<'_>,
    bias: &[[u8; 4]],
    mult: &[[u8; 4]],
    shift: &[u8],
    zero_point: i32,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    let n = out.len();
    let ok = n >= 2
        && n.is_multiple_of(2)
        && bias.len() >= n
        && mult.len() >= n
        && shift.len() >= n
        && layer.quads >= 1
        && layer.quads <= MAX_LAYER_WIDTH / 4;
    if !ok {
        return;
    }
    let po = out.as_mut_ptr();
    // No table: the one that undoes the index offset (one loop in flash, not two).
    let table = lut.unwrap_or(&OFFSET_TABLE);
    // SAFETY: the chain reads `2 · quads` words at `x` (written by `pack`), and, per row pair,
    // its `8 · quads` weight bytes from a word-aligned start (`Layer::new` checked the layer's
    // `packed_len` and alignment; `n / 2` pairs are read); per pair 2 bias words, 2
    // multiplier words (any alignment: `ldr` takes unaligned words on the M4), 2 shift bytes
    // and bytes `0..=255` of `table` (an index from `usat #8`), all within the slices checked
    // above; it writes the `n` bytes of `out` and its 40-byte frame below `sp`, restored.
    unsafe {
        asm!(
            fused_loop!(),
            inout("r0") layer.quads => _,
            out("r1") _,
            inout("r2") mult.as_ptr() => _,
            inout("r3") shift.as_ptr() => _,
            inout("r4") po => _,
            inout("r5") bias.as_ptr() => _,
            inout("r8") 2 * zero_point + 257 => _,
            inout("r9") table.as_ptr() => _,
            inout("r10") po.wrapping_add(n) => _,
            out("r11") _,
            inout("r12") layer.x.as_ptr() => _,
            inout("lr") layer.weights.as_ptr() => _,
        );
    }
}

/// `OFFSET_TABLE[i] = i − 128` as a byte: the activation table of a layer without one.
static OFFSET_TABLE: [u8; LUT_LEN] = {
    let mut t = [0u8; LUT_LEN];
    let mut i = 0;
    while i < LUT_LEN {
        t[i] = (i as u8) ^ 0x80;
        i += 1;
    }
    t
};

/// [`fully_connected_i8_lut`] for a layer whose parameters the caller has checked
/// ([`FusedRequant`]): the fused loop when the shape allows it (an even number of
/// outputs, no fused ReLU), else [`fully_connected_i8_lut`]; bit-identical either way.
pub fn fully_connected_i8_fused(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
    _checked: FusedRequant,
) {
    let n_out = out.len();
    let bias = rq.bias.as_chunks::<4>().0.get(..n_out);
    let mult = rq.multiplier.as_chunks::<4>().0.get(..n_out);
    let shift = rq.shift.get(..n_out);
    let zp = rq.output_zero_point;
    let ok = (-128..=127).contains(&zp) && rq.output_min == -128 && n_out.is_multiple_of(2);
    let mut words = [const { MaybeUninit::uninit() }; WORDS];
    let layer = Layer::new(weights, x, n_out, &mut words).filter(|_| ok && n_out >= 2);
    let (Some(layer), Some(bias), Some(mult), Some(shift)) = (layer, bias, mult, shift) else {
        return fully_connected_i8_lut(weights, x, rq, lut, out);
    };
    fused_layer(&layer, bias, mult, shift, zp, lut, out);
}
