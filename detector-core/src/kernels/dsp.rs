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

use core::arch::asm;
use core::mem::MaybeUninit;

use super::Requant;
use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;
use crate::int8_weights;

// The packed activations hold whole quads.
const _: () = assert!(MAX_LAYER_WIDTH.is_multiple_of(4));

/// Activation words: two per 4 inputs.
const WORDS: usize = MAX_LAYER_WIDTH / 2;

/// A layer's packed activations (only the words of its quads are written).
type Words = [MaybeUninit<u32>; WORDS];

/// A layer's accumulators (all `n_out` of them written before any is read).
type Accs = [MaybeUninit<i32>; MAX_LAYER_WIDTH];

/// Packs the raw int8 `x` (`x.len()` in 1..=`MAX_LAYER_WIDTH`) for `SMLAD`: per 4 inputs
/// `x0 | x2 << 16` and `x1 | x3 << 16` (sign-extended 16-bit lanes), the last quad
/// zero-padded; returns the quad count.
#[inline(always)]
fn pack(x: &[i8], words: &mut Words) -> usize {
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

/// One input quad of the pair at `{pa}` (and, with `second`, of the pair at `{pb}` into
/// `{sb}`, `{eb}`): the activation words into `$x0`, `$x1`, each pair's 8 bytes into `$w0`,
/// `$w1`, then per word `SMLAD` of the raw lanes into `S` (`$sa`), `SXTB16`, `SMLAD` into
/// `A_even` (`$ea`). The registers are spelled out by the caller: an operand in a fixed
/// register has no name in `asm!`.
macro_rules! quad {
    ($x0:literal, $x1:literal, $w0:literal, $w1:literal, $sa:literal, $ea:literal) => {
        concat!(
            "ldrd ",
            $x0,
            ", ",
            $x1,
            ", [{px}], #8\n",
            "ldrd ",
            $w0,
            ", ",
            $w1,
            ", [{pa}], #8\n",
            "smlad ",
            $sa,
            ", ",
            $w0,
            ", ",
            $x0,
            ", ",
            $sa,
            "\n",
            "sxtb16 ",
            $w0,
            ", ",
            $w0,
            "\n",
            "smlad ",
            $ea,
            ", ",
            $w0,
            ", ",
            $x0,
            ", ",
            $ea,
            "\n",
            "smlad ",
            $sa,
            ", ",
            $w1,
            ", ",
            $x1,
            ", ",
            $sa,
            "\n",
            "sxtb16 ",
            $w1,
            ", ",
            $w1,
            "\n",
            "smlad ",
            $ea,
            ", ",
            $w1,
            ", ",
            $x1,
            ", ",
            $ea,
            "\n",
        )
    };
    (second, $x0:literal, $x1:literal, $w0:literal, $w1:literal, $sa:literal, $ea:literal) => {
        concat!(
            quad!($x0, $x1, $w0, $w1, $sa, $ea),
            "ldrd ",
            $w0,
            ", ",
            $w1,
            ", [{pb}], #8\n",
            "smlad {sb}, ",
            $w0,
            ", ",
            $x0,
            ", {sb}\n",
            "sxtb16 ",
            $w0,
            ", ",
            $w0,
            "\n",
            "smlad {eb}, ",
            $w0,
            ", ",
            $x0,
            ", {eb}\n",
            "smlad {sb}, ",
            $w1,
            ", ",
            $x1,
            ", {sb}\n",
            "sxtb16 ",
            $w1,
            ", ",
            $w1,
            "\n",
            "smlad {eb}, ",
            $w1,
            ", ",
            $x1,
            ", {eb}\n",
        )
    };
}

/// What the 4-row loop reads: `passes` ≥ 1 passes of two row pairs from `weights` (each pair
/// `8 · quads` bytes, word aligned), `quads` ≥ 1 quads of packed activations at `x`, 4 bias
/// words per pass at `bias` (any alignment), 4 accumulators per pass out at `accs`.
struct Job {
    weights: *const u8,
    x: *const MaybeUninit<u32>,
    quads: usize,
    bias: *const u8,
    accs: *mut MaybeUninit<i32>,
    passes: usize,
}

/// Rows `0..4 · passes` of a layer in one `asm!` block: `accs[o] = bias[o] + Σ w[o, i]·x[i]`.
/// Per pass, on top of the quads: zeroing the four sums, the odd-count entry (3), the two odd
/// rows out of `S − A_even` (4), the four biases (10), the accumulators out (4), the pointers
/// moved on and the loop test (8). The activation base, bias and accumulator pointers and the
/// weights' end live in a 16-byte stack frame: twelve registers are all the allocator has.
#[inline(never)]
fn rows4(job: &Job) {
    let stride = 8 * job.quads;
    // SAFETY: `Layer::run` checked that `weights` holds `2 · passes` pairs of `stride` bytes
    // from a word-aligned start, that `x` holds `2 · quads` initialised words, `bias`
    // `4 · passes` words and `accs` room for `4 · passes`. The asm reads and writes only
    // there, its operands, the clobbered registers and its stack frame, and restores `sp`.
    unsafe {
        asm!(
            "sub sp, sp, #16",
            "str {px}, [sp]",
            "str r0, [sp, #4]",
            "str r1, [sp, #8]",
            "str r2, [sp, #12]",
            "30:",
            "mov r4, #0",
            "mov r5, #0",
            "mov {sb}, #0",
            "mov {eb}, #0",
            "sub r2, {xend}, {px}",
            "tst r2, #8",
            "bne 32f",
            "31:",
            quad!(second, "r0", "r1", "r2", "r3", "r4", "r5"),
            "32:",
            quad!(second, "r0", "r1", "r2", "r3", "r4", "r5"),
            "cmp {px}, {xend}",
            "bne 31b",
            "sub r4, r4, r5",
            "asr r4, r4, #8",
            "sub {sb}, {sb}, {eb}",
            "asr {sb}, {sb}, #8",
            "ldr r0, [sp, #4]",
            "ldr r1, [r0], #4",
            "add r5, r5, r1",
            "ldr r1, [r0], #4",
            "add r4, r4, r1",
            "ldr r1, [r0], #4",
            "add {eb}, {eb}, r1",
            "ldr r1, [r0], #4",
            "add {sb}, {sb}, r1",
            "str r0, [sp, #4]",
            "ldr r0, [sp, #8]",
            "strd r5, r4, [r0], #8",
            "strd {eb}, {sb}, [r0], #8",
            "str r0, [sp, #8]",
            "ldr {px}, [sp]",
            "sub r1, {xend}, {px}",
            "mov {pa}, {pb}",
            "add {pb}, {pb}, r1",
            "ldr r1, [sp, #12]",
            "cmp {pa}, r1",
            "bne 30b",
            "add sp, sp, #16",
            pa = inout(reg) job.weights => _,
            pb = inout(reg) job.weights.wrapping_add(stride) => _,
            px = inout(reg) job.x => _,
            xend = in(reg) job.x.wrapping_add(2 * job.quads),
            sb = out(reg) _,
            eb = out(reg) _,
            inout("r0") job.bias => _,
            inout("r1") job.accs => _,
            inout("r2") job.weights.wrapping_add(2 * stride * job.passes) => _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
        );
    }
}

/// One row pair from `p` (`8 · quads` readable bytes, word aligned) over `quads` ≥ 1 quads of
/// packed activations at `x`: `(S, A_even)` as the module header says.
#[inline(never)]
fn pair(p: *const u8, x: *const MaybeUninit<u32>, quads: usize) -> (i32, i32) {
    let (mut sa, mut ea) = (0i32, 0i32);
    // SAFETY: as the caller guarantees above; the asm reads nothing else and writes only its
    // operands and the clobbered registers.
    unsafe {
        asm!(
            "33:",
            quad!("{x0}", "{x1}", "{w0}", "{w1}", "{sa}", "{ea}"),
            "cmp {px}, {xend}",
            "bne 33b",
            pa = inout(reg) p => _,
            px = inout(reg) x => _,
            xend = in(reg) x.wrapping_add(2 * quads),
            sa = inout(reg) sa,
            ea = inout(reg) ea,
            x0 = out(reg) _,
            x1 = out(reg) _,
            w0 = out(reg) _,
            w1 = out(reg) _,
            options(readonly, nostack),
        );
    }
    (sa, ea)
}

/// One layer: its packed weights and its packed activations.
struct Layer<'a> {
    weights: &'a [u8],
    x: &'a Words,
    quads: usize,
}

impl<'a> Layer<'a> {
    /// Packs `x` into `words`; `None` unless `1 ≤ x.len() ≤ MAX_LAYER_WIDTH`,
    /// `n_out ≤ MAX_LAYER_WIDTH` and `weights` holds the layer's packed weights from a
    /// word-aligned address.
    #[inline(always)]
    fn new(weights: &'a [u8], x: &[i8], n_out: usize, words: &'a mut Words) -> Option<Self> {
        let n = x.len();
        let fits = (1..=MAX_LAYER_WIDTH).contains(&n)
            && n_out <= MAX_LAYER_WIDTH
            && weights.len() >= int8_weights::packed_len(n, n_out)
            && (weights.as_ptr() as usize).is_multiple_of(4);
        if !fits {
            return None;
        }
        let quads = pack(x, words);
        Some(Self {
            weights,
            x: words,
            quads,
        })
    }

    /// `accs[o] = bias[o] + Σ_i w[o, i]·x[i]` (mod 2^32) for every `o < n_out`
    /// (`bias.len() ≥ n_out`, `n_out ≤ MAX_LAYER_WIDTH`: checked by the callers).
    #[inline(always)]
    fn run(&self, bias: &[[u8; 4]], n_out: usize, accs: &mut Accs) {
        let stride = 8 * self.quads;
        // Passes of 4 real rows; the last 1..=3 rows (one or two pairs) after them.
        let passes = n_out / 4;
        if passes > 0 && bias.len() >= 4 * passes {
            rows4(&Job {
                weights: self.weights.as_ptr(),
                x: self.x.as_ptr(),
                quads: self.quads,
                bias: bias.as_ptr().cast(),
                accs: accs.as_mut_ptr(),
                passes,
            });
        }
        let le = |o: usize| bias.get(o).map_or(0, |b| i32::from_le_bytes(*b));
        for p in 2 * passes..int8_weights::pairs(n_out) {
            let Some(w) = self.weights.get(p * stride..(p + 1) * stride) else {
                continue;
            };
            let (s, even) = pair(w.as_ptr(), self.x.as_ptr(), self.quads);
            let odd = s.wrapping_sub(even) >> 8;
            if let Some(a) = accs.get_mut(2 * p) {
                a.write(even.wrapping_add(le(2 * p)));
            }
            if let Some(a) = accs.get_mut(2 * p + 1).filter(|_| 2 * p + 1 < n_out) {
                a.write(odd.wrapping_add(le(2 * p + 1)));
            }
        }
    }
}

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
fn requantize_layer(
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
/// [`requantize_to_i8`] (then through `lut`), exact when every bias is within
/// [`super::FUSED_BIAS_LIMIT`] and every shift in `[-31, -1]` (the caller's [`super::FusedRequant`]);
/// for other parameters the results may differ, never the memory touched.
///
/// Why it is exact: the sums start at the biases, so `A_even = acc_even` and `S − A_even =
/// 256·acc_odd`, both far from wrapping; `2·acc` then fits, and `SMMULR(2·acc, m)` is
/// `⌊(acc·m + 2^30) / 2^31⌋`, the reference's doubling high multiply (its one saturation,
/// `acc = m = i32::MIN`, cannot occur); the rest is [`requant_loop`]'s short form.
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
/// ([`super::FusedRequant`]): the fused loop when the shape allows it (an even number of
/// outputs, no fused ReLU), else [`fully_connected_i8_lut`]; bit-identical either way.
pub fn fully_connected_i8_fused(
    weights: &[u8],
    x: &[i8],
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
    _checked: super::FusedRequant,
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
