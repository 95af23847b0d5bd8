//! int8 fully connected layers on the Cortex-M DSP extension (SXTB16 / SMLAD), after the idea of
//! CMSIS-NN's `arm_fully_connected_s8`: two 16-bit multiply-accumulates per instruction.
//!
//! **Invariant: every result is bit-identical to the portable kernels'** ([`super::fully_connected_i8`]
//! and [`super::accumulate`] on the input minus its zero point), for every input; shapes and
//! parameters outside what these kernels take (widths above `MAX_LAYER_WIDTH`, short parameter
//! slices, zero points outside `[-128, 127]`) go to the portable kernels. The accumulators are
//! exact sums of integer products taken modulo 2^32, as the portable kernel's (wrapping) and the
//! reference's (`i64`, then `as i32`) are, and modular addition does not depend on the order of
//! its terms: pairing lanes differently cannot change a bit. Nor do the sums come near wrapping:
//! |w| ≤ 128 and |x − zp| ≤ 255 over at most `MAX_LAYER_WIDTH` = 128 inputs is < 2^22 in
//! magnitude; only the blob's arbitrary `i32` bias can wrap the sum, identically on both paths.
//! The requantization is TFLite's double rounding in 18 instructions ([`requantize`]).
//!
//! No blob format change: the weights stay row-major int8 in flash, read in place. One `u32`
//! load takes 4 weights of a row; `SXTB16` sign-extends bytes (0, 2) into two 16-bit lanes and
//! `SXTB16 …, ROR #8` bytes (1, 3). The activations are offset by their zero point and packed
//! once per layer into a stack buffer in the same order (`SXTB16` and `SSUB16` again): words
//! `(x0, x2)` and `(x1, x3)` per 4 inputs, so each `SMLAD` pairs matching lanes. The loop takes
//! two output rows at a time, sharing the activation loads, and 8 inputs per step (`LDM` of 4
//! activation words; one `LDRD` of 8 weights per row when rows are word-aligned, two unaligned
//! `LDR`s otherwise): 19 (21) instructions per 16 MACs, 4 steps per loop turn, the whole layer
//! in one `asm!` block, with a closing half step of 4 inputs for widths 8k + 1 ..= 8k + 4.
//! The packed inputs are zero-padded to whole steps; a row's padded tail reads up to 7 bytes of
//! the next row (multiplied by zero), and the rows too close to the end of `weights` for that
//! take their last step from a zero-padded 8-byte copy: nothing outside the slice is read.

use core::arch::asm;
use core::mem::MaybeUninit;

use super::Requant;
use crate::blob::LUT_LEN;
use crate::capacity::MAX_LAYER_WIDTH;

// The packed activations and the tail rows hold whole 8-input steps.
const _: () = assert!(MAX_LAYER_WIDTH.is_multiple_of(8));

/// Activation words: two per 4 inputs.
const WORDS: usize = MAX_LAYER_WIDTH / 2;

/// A layer's packed activations (only the words of its steps are written).
type Words = [MaybeUninit<u32>; WORDS];

/// A layer's accumulators (all `n_out` of them written before any is read).
type Accs = [MaybeUninit<i32>; MAX_LAYER_WIDTH];

/// Packs `x − zero_point` (`x.len()` in 1..=`MAX_LAYER_WIDTH`) for `SMLAD`: per 4 inputs
/// `x0 | x2 << 16` and `x1 | x3 << 16` (16-bit lanes, each `(x − zp) as i16` as the portable
/// path computes it), zero-padded to whole 8-input steps; returns the step count.
#[inline(always)]
fn pack(x: &[i8], zero_point: i32, words: &mut Words) -> usize {
    let steps = x.len().div_ceil(8);
    let (quads, tail) = x.as_chunks::<4>();
    let pairs = words.as_chunks_mut::<2>().0;
    if !quads.is_empty() && quads.len() <= pairs.len() {
        let zz = (zero_point as u32 & 0xFFFF) * 0x0001_0001;
        // SAFETY: reads the `4 · quads.len()` bytes of `quads` (any alignment: `ldr` takes
        // unaligned words on the M4) and writes `quads.len()` word pairs into `pairs` (word
        // aligned, long enough: checked above); nothing else.
        unsafe {
            asm!(
                "7:",
                "ldr {e}, [{src}], #4",
                "sxtb16 {o}, {e}, ror #8",
                "sxtb16 {e}, {e}",
                "ssub16 {e}, {e}, {zz}",
                "ssub16 {o}, {o}, {zz}",
                "strd {e}, {o}, [{dst}], #8",
                "subs {n}, {n}, #1",
                "bne 7b",
                src = inout(reg) quads.as_ptr() => _,
                dst = inout(reg) pairs.as_mut_ptr() => _,
                n = inout(reg) quads.len() => _,
                zz = in(reg) zz,
                e = out(reg) _,
                o = out(reg) _,
                options(nostack),
            );
        }
    }
    // The partial quad, then a zero quad if the last step still lacks one.
    let off = |v: i8| u32::from((i32::from(v) - zero_point) as i16 as u16);
    let mut last = [0u32; 4];
    for (l, v) in last.iter_mut().zip(tail) {
        *l = off(*v);
    }
    for (k, w) in pairs
        .iter_mut()
        .enumerate()
        .take(2 * steps)
        .skip(quads.len())
    {
        let q = if k == quads.len() { last } else { [0; 4] };
        w[0].write(q[0] | q[2] << 16);
        w[1].write(q[1] | q[3] << 16);
    }
    steps
}

/// One 8-input step of two rows: `ldm` of 4 activation words into r0–r3, then per row 8
/// weights into r4/r5 (`$load0` / `$load1`), extended by `sxtb16` (`{t}` holds the spare
/// lanes) and accumulated by `smlad`. 19 instructions for 16 MACs with the `ldrd` loads.
macro_rules! step {
    ($load0:expr, $load1:expr) => {
        concat!(
            "ldm {px}!, {{r0, r1, r2, r3}}\n",
            $load0,
            "sxtb16 {t}, r4\n",
            "sxtb16 r4, r4, ror #8\n",
            "smlad {a0}, {t}, r0, {a0}\n",
            "smlad {a0}, r4, r1, {a0}\n",
            "sxtb16 {t}, r5\n",
            "sxtb16 r5, r5, ror #8\n",
            "smlad {a0}, {t}, r2, {a0}\n",
            "smlad {a0}, r5, r3, {a0}\n",
            $load1,
            "sxtb16 {t}, r4\n",
            "sxtb16 r4, r4, ror #8\n",
            "smlad {a1}, {t}, r0, {a1}\n",
            "smlad {a1}, r4, r1, {a1}\n",
            "sxtb16 {t}, r5\n",
            "sxtb16 r5, r5, ror #8\n",
            "smlad {a1}, {t}, r2, {a1}\n",
            "smlad {a1}, r5, r3, {a1}\n",
        )
    };
}

/// The step loop, 4 steps per turn, entered Duff-style by `tbb` on r4 = `steps % 4` so that the
/// odd steps run first. Thirteen registers are live in a step and the allocator has twelve to
/// give, so the end of the activations lives at `[sp]` (checked once per turn: `ldr`, `cmp`,
/// `bne`) and the register that brought the step count serves as the spare `{t}`.
macro_rules! step_loop {
    ($load0:expr, $load1:expr) => {
        concat!(
            "tbb [pc, r4]\n",
            "6:\n",
            ".byte (22f - 6b) / 2\n",
            ".byte (25f - 6b) / 2\n",
            ".byte (24f - 6b) / 2\n",
            ".byte (23f - 6b) / 2\n",
            "22:\n",
            step!($load0, $load1),
            "23:\n",
            step!($load0, $load1),
            "24:\n",
            step!($load0, $load1),
            "25:\n",
            step!($load0, $load1),
            "ldr r4, [sp]\n",
            "cmp {px}, r4\n",
            "bne 22b\n",
        )
    };
}

/// Loads of 8 weights per row: one `ldrd` (rows word aligned) or two unaligned `ldr`.
macro_rules! load_aligned {
    ($p:literal) => {
        concat!("ldrd r4, r5, [{", $p, "}], #8\n")
    };
}
macro_rules! load_unaligned {
    ($p:literal) => {
        concat!("ldr r4, [{", $p, "}], #4\nldr r5, [{", $p, "}], #4\n")
    };
}

/// One pair of rows: `(a0 + Σ w0·x, a1 + Σ w1·x)` (mod 2^32) over `steps` 8-input steps, the
/// rows at any address (the rows near the end of `weights`, see [`Layer::run`]).
///
/// Callers guarantee `steps` ≥ 1, `8 · steps` readable bytes at `p0` and at `p1` and
/// `4 · steps` initialised words at `x`.
#[inline(never)]
fn dot2(
    p0: *const u8,
    p1: *const u8,
    x: *const MaybeUninit<u32>,
    steps: usize,
    a0: i32,
    a1: i32,
) -> (i32, i32) {
    let (mut a0, mut a1) = (a0, a1);
    // SAFETY: as the caller guarantees above; the asm reads nothing else, writes only its
    // operands, the clobbered registers and one stack word below `sp`, and restores `sp`.
    unsafe {
        asm!(
            "and r4, {t}, #3",
            "add {t}, {px}, {t}, lsl #4",
            "push {{{t}}}",
            step_loop!(load_unaligned!("p0"), load_unaligned!("p1")),
            "add sp, sp, #4",
            p0 = inout(reg) p0 => _,
            p1 = inout(reg) p1 => _,
            px = inout(reg) x => _,
            t = inout(reg) steps => _,
            a0 = inout(reg) a0,
            a1 = inout(reg) a1,
            out("r0") _,
            out("r1") _,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            options(readonly),
        );
    }
    (a0, a1)
}

/// The row pairs `0..fast` of a layer in one `asm!` block: `accs[o] = bias[o] + Σ w[o, i]·x[i]`.
/// Per pair, on top of the steps: the two biases (unaligned `ldr`), the two accumulators out
/// (`strd`), the rows' pointers moved on, the loop test: 16 instructions; the loop state lives
/// in a 32-byte stack frame.
macro_rules! layer_rows {
    ($name:ident, $load:ident, $half:expr) => {
        /// See [`layer_rows`]: `job` is in bounds as [`Layer::new`] checked.
        #[inline(never)]
        fn $name(job: &Job) {
            // SAFETY: for pairs k < fast, `Layer::new` checked `(2k + 1)·n + 8·steps ≤
            // weights.len()`, so both rows' reads (8·steps bytes from 2k·n and (2k + 1)·n) are
            // in `weights`; `x` holds 4·steps initialised words, `bias` 2·fast words (any
            // alignment), `accs` room for 2·fast (word aligned). The asm writes only there, its
            // operands, the clobbered registers and its stack frame, and restores `sp`.
            unsafe {
                asm!(
                    "sub sp, sp, #32",
                    "and r4, {t}, #3",
                    "str r4, [sp, #20]",
                    "add {t}, {px}, {t}, lsl #4",
                    "str {t}, [sp]",
                    "str r3, [sp, #4]",
                    "str {px}, [sp, #8]",
                    "str r0, [sp, #12]",
                    "str r1, [sp, #16]",
                    "str r2, [sp, #24]",
                    "30:",
                    "ldr r4, [sp, #12]",
                    "ldr {a0}, [r4], #4",
                    "ldr {a1}, [r4], #4",
                    "str r4, [sp, #12]",
                    "ldr r4, [sp, #20]",
                    step_loop!($load!("p0"), $load!("p1")),
                    $half,
                    "ldr r4, [sp, #16]",
                    "strd {a0}, {a1}, [r4], #8",
                    "str r4, [sp, #16]",
                    "ldr r4, [sp, #4]",
                    "add {p0}, {p0}, r4",
                    "add {p1}, {p1}, r4",
                    "ldr {px}, [sp, #8]",
                    "ldr r4, [sp, #24]",
                    "cmp {p0}, r4",
                    "bne 30b",
                    "add sp, sp, #32",
                    p0 = inout(reg) job.p0 => _,
                    p1 = inout(reg) job.p0.wrapping_add(job.n) => _,
                    px = inout(reg) job.x => _,
                    t = inout(reg) job.steps => _,
                    a0 = out(reg) _,
                    a1 = out(reg) _,
                    inout("r0") job.bias => _,
                    inout("r1") job.accs => _,
                    inout("r2") job.p0.wrapping_add(2 * job.n * job.pairs) => _,
                    inout("r3") (2 * job.n).wrapping_sub(job.span) => _,
                    out("r4") _,
                    out("r5") _,
                );
            }
        }
    };
}

/// What the layer loop reads: `pairs` ≥ 1 row pairs from `p0` (row stride `n`), `steps` ≥ 1
/// whole steps of activations at `x` (and a half step for `rows_unaligned_half`: `span` bytes of
/// each row in all), a bias word per row at `bias`, accumulators out at `accs`.
struct Job {
    p0: *const u8,
    n: usize,
    x: *const MaybeUninit<u32>,
    steps: usize,
    span: usize,
    bias: *const [u8; 4],
    accs: *mut MaybeUninit<i32>,
    pairs: usize,
}

/// A half step after the whole ones: 4 more inputs (`px` is at the end of the whole steps' words),
/// one unaligned `ldr` per row, 11 instructions; for widths 8k + 1 ..= 8k + 4 (the 19-input
/// layer: 2.5 steps, not 3).
macro_rules! half_step {
    () => {
        concat!(
            "ldrd r0, r1, [{px}]\n",
            "ldr r4, [{p0}], #4\n",
            "sxtb16 {t}, r4\n",
            "sxtb16 r4, r4, ror #8\n",
            "smlad {a0}, {t}, r0, {a0}\n",
            "smlad {a0}, r4, r1, {a0}\n",
            "ldr r4, [{p1}], #4\n",
            "sxtb16 {t}, r4\n",
            "sxtb16 r4, r4, ror #8\n",
            "smlad {a1}, {t}, r0, {a1}\n",
            "smlad {a1}, r4, r1, {a1}\n",
        )
    };
}

layer_rows!(rows_aligned, load_aligned, "");
layer_rows!(rows_unaligned, load_unaligned, "");
layer_rows!(rows_unaligned_half, load_unaligned, half_step!());

/// The last `1..=8` weights of a row from `from`, zero-padded to one 8-input step.
#[inline(always)]
fn last_step(row: Option<&[u8]>, from: usize) -> [u32; 2] {
    let mut b = [0u8; 8];
    for (d, s) in b
        .iter_mut()
        .zip(row.and_then(|r| r.get(from..)).unwrap_or(&[]))
    {
        *d = *s;
    }
    [
        u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
    ]
}

/// One layer: its weights and its packed activations.
struct Layer<'a> {
    weights: &'a [u8],
    n: usize,
    x: &'a Words,
    steps: usize,
}

impl<'a> Layer<'a> {
    /// Packs `x − zero_point` into `words`; `None` unless `1 ≤ x.len() ≤ MAX_LAYER_WIDTH`,
    /// `n_out ≤ MAX_LAYER_WIDTH` and `weights` holds `n_out` rows.
    #[inline(always)]
    fn new(
        weights: &'a [u8],
        x: &[i8],
        zero_point: i32,
        n_out: usize,
        words: &'a mut Words,
    ) -> Option<Self> {
        let n = x.len();
        if n == 0 || n > MAX_LAYER_WIDTH || n_out > MAX_LAYER_WIDTH || weights.len() / n < n_out {
            return None;
        }
        let steps = pack(x, zero_point, words);
        Some(Self {
            weights,
            n,
            x: words,
            steps,
        })
    }

    /// `accs[o] = bias[o] + Σ_i w[o, i]·x[i]` (mod 2^32) for every `o < n_out`
    /// (`bias.len() ≥ n_out`, `n_out ≤ MAX_LAYER_WIDTH`: checked by the callers).
    #[inline(always)]
    fn run(&self, bias: &[[u8; 4]], n_out: usize, accs: &mut Accs) {
        let (n, span) = (self.n, 8 * self.steps);
        // Pairs k < fast read their rows in place: (2k + 1)·n + span ≤ weights.len().
        let fast = match self.weights.len().checked_sub(span + n) {
            Some(room) => (room / (2 * n) + 1).min(n_out / 2),
            None => 0,
        };
        if fast > 0 && bias.len() >= 2 * fast {
            // Widths 8k + 1 ..= 8k + 4 (k ≥ 1) end on a half step; the packed words hold whole
            // steps either way (the last one zero-padded).
            let half = n > 8 && (1..=4).contains(&(n % 8));
            let job = Job {
                p0: self.weights.as_ptr(),
                n,
                x: self.x.as_ptr(),
                steps: if half { n / 8 } else { self.steps },
                span: if half { 8 * (n / 8) + 4 } else { span },
                bias: bias.as_ptr(),
                accs: accs.as_mut_ptr(),
                pairs: fast,
            };
            // Every row starts on a word when the first does and rows are whole words long.
            if half {
                rows_unaligned_half(&job);
            } else if (self.weights.as_ptr() as usize).is_multiple_of(4) && n.is_multiple_of(4) {
                rows_aligned(&job);
            } else {
                rows_unaligned(&job);
            }
        }
        // The rest (the last pair or few, and an odd last row): all but the last step in place
        // (8·(steps − 1) ≤ n bytes of each row), the last one from a zero-padded copy.
        let le = |o: usize| bias.get(o).map_or(0, |b| i32::from_le_bytes(*b));
        let row = |r: usize| self.weights.get(r * n..r * n + n);
        let head = self.steps - 1;
        for r in (2 * fast..n_out).step_by(2) {
            let r1 = (r + 1).min(n_out - 1);
            let (mut a0, mut a1) = (le(r), le(r1));
            if let (Some(w0), Some(w1)) = (row(r), row(r1)) {
                if head > 0 {
                    (a0, a1) = dot2(w0.as_ptr(), w1.as_ptr(), self.x.as_ptr(), head, a0, a1);
                }
            }
            let (c0, c1) = (last_step(row(r), 8 * head), last_step(row(r1), 8 * head));
            let x_last = self.x.as_ptr().wrapping_add(4 * head);
            (a0, a1) = dot2(c0.as_ptr().cast(), c1.as_ptr().cast(), x_last, 1, a0, a1);
            if let Some(a) = accs.get_mut(r) {
                a.write(a0);
            }
            if let Some(a) = accs.get_mut(r + 1).filter(|_| r + 1 < n_out) {
                a.write(a1);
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

/// int8 fully connected on the DSP extension: [`super::fully_connected_i8`] of `x − zp`
/// (`zp` = `input_zero_point`), bit-identical outputs.
pub fn fully_connected_i8(
    weights: &[u8],
    x: &[i8],
    input_zero_point: i32,
    rq: &Requant<'_>,
    out: &mut [i8],
) {
    fully_connected_i8_lut(weights, x, input_zero_point, rq, None, out);
}

/// [`fully_connected_i8`], then the activation table `lut` (`out[o] = lut[out[o] + 128]`) when
/// given: bit-identical to the portable kernel followed by the table, the table applied in
/// the requantization loop.
pub fn fully_connected_i8_lut(
    weights: &[u8],
    x: &[i8],
    input_zero_point: i32,
    rq: &Requant<'_>,
    lut: Option<&[u8; LUT_LEN]>,
    out: &mut [i8],
) {
    let n_out = out.len();
    let bias = rq.bias.as_chunks::<4>().0.get(..n_out);
    let mult = rq.multiplier.as_chunks::<4>().0.get(..n_out);
    let shift = rq.shift.get(..n_out);
    let in_range = |v: i32| (-128..=127).contains(&v);
    let ok =
        in_range(input_zero_point) && in_range(rq.output_zero_point) && in_range(rq.output_min);
    let mut words = [const { MaybeUninit::uninit() }; WORDS];
    let layer = Layer::new(weights, x, input_zero_point, n_out, &mut words).filter(|_| ok);
    let (Some(layer), Some(bias), Some(mult), Some(shift)) = (layer, bias, mult, shift) else {
        super::fully_connected_i8_offset(weights, x, input_zero_point, rq, out);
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

/// The int32 accumulators on the DSP extension: [`super::accumulate`] of `x − zp`
/// (`zp` = `input_zero_point`), bit-identical.
pub fn accumulate(weights: &[u8], bias: &[u8], x: &[i8], input_zero_point: i32, out: &mut [i32]) {
    let n_out = out.len();
    let init = bias.as_chunks::<4>().0.get(..n_out);
    let mut words = [const { MaybeUninit::uninit() }; WORDS];
    let layer = Layer::new(weights, x, input_zero_point, n_out, &mut words)
        .filter(|_| (-128..=127).contains(&input_zero_point));
    let (Some(layer), Some(init)) = (layer, init) else {
        return super::accumulate_offset(weights, bias, x, input_zero_point, out);
    };
    let mut accs = [const { MaybeUninit::uninit() }; MAX_LAYER_WIDTH];
    layer.run(init, n_out, &mut accs);
    for (y, a) in out.iter_mut().zip(&accs) {
        // SAFETY: `run` wrote `accs[o]` for every `o < n_out`.
        *y = unsafe { a.assume_init() };
    }
}
