//! The multiply-accumulate loops over a layer's row pairs (module header: `S` and `A_even` per
//! pair): [`rows4`], two pairs per pass in one `asm!` block, and [`pair`], one pair, for the
//! last rows; and the [`Layer`] that checks a layer's operands, packs its activations and runs
//! both loops into its accumulators.

use core::arch::asm;
use core::mem::MaybeUninit;

use super::pack::pack;
use super::{Accs, Words};
use crate::capacity::MAX_LAYER_WIDTH;
use crate::int8_weights;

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
pub(super) struct Layer<'a> {
    pub(super) weights: &'a [u8],
    pub(super) x: &'a Words,
    pub(super) quads: usize,
}

impl<'a> Layer<'a> {
    /// Packs `x` into `words`; `None` unless `1 ≤ x.len() ≤ MAX_LAYER_WIDTH`,
    /// `n_out ≤ MAX_LAYER_WIDTH` and `weights` holds the layer's packed weights from a
    /// word-aligned address.
    #[inline(always)]
    pub(super) fn new(
        weights: &'a [u8],
        x: &[i8],
        n_out: usize,
        words: &'a mut Words,
    ) -> Option<Self> {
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
    pub(super) fn run(&self, bias: &[[u8; 4]], n_out: usize, accs: &mut Accs) {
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
