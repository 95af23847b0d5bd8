//! The int8 kernels' bit-exactness check, run on the emulated core by `scripts/mcu.sh`.
//!
//! Holds the kernel the int8 encoder runs on this target (`kernels::*_on_target`: the DSP
//! extension's SXTB16/SMLAD kernel on the Cortex-M4F, the portable one on a Cortex-M0) to the
//! portable kernel (`fully_connected_i8`, `accumulate_i8`) and to the plain `i64` references,
//! output for output. The kernels read the blob's layout (`detector_core::int8_weights`: row
//! pairs in 16-bit lanes, the input zero point folded into the bias); the reference of a
//! random layer reads it as calibrated (row-major weights, the plain bias and zero point), so
//! the layout and the folding (done here by `int8_weights::pack` and `folded_bias`) are
//! checked with the kernels; a shipped layer's reference decodes its lanes one by one
//! (`fully_connected_i8_packed_reference`). The cases:
//! - random layers from a xorshift RNG: 1..=128 inputs (odd widths, fewer than 4, every
//!   remainder mod 4 and 8), 1..=70 outputs (every remainder mod 4: the DSP kernel's 4-row
//!   passes and its last 1–3 rows), weights in [-127, 127] packed at every alignment (a
//!   misaligned one takes the portable path) with and without bytes after the last pair, any
//!   input zero point, biases small or anywhere in `i32`, multipliers and shifts in the blob
//!   loader's range or anywhere in `i32` / `i8`, ReLU or not;
//! - edge layers whose accumulator is a chosen value (`i32::MIN`, `−1`, `2^30`, …) against edge
//!   multipliers and shifts (the requantization's saturation and rounding corners);
//! - every layer of the shipped int8 blobs, on random inputs;
//!
//! each case also through the activation-table variant (`fully_connected_i8_lut_on_target`,
//! whose DSP path applies the table in its requantization loop) against the reference followed
//! by the table: a random table per random layer, the blob layers' own tables; and, wherever
//! `FusedRequant::check` admits the case, through the fused loop the encoder's hidden layers
//! take (`fully_connected_i8_fused_on_target`), with and without the table, into buffers that
//! start as the complement of the expected outputs. Two more sets: the fused loop's corners
//! (biases at its limit against the largest sums, every shift it takes, edge multipliers), and
//! the whole encoder on this target (`infer_accumulators`) against the same pass through the
//! portable kernels, on random observations of each shipped int8 blob.
//!
//! Prints `#kernel-check dsp=<0|1> cases=<n> outputs=<n> mismatches=<n> fused=<n>` (and the
//! first mismatches) and exits through semihosting with status 0 only if there were none.
//!
//! One file each: `check` (one layer through every kernel against its reference), `layers`
//! (the random, edge and fused-loop corner layers), `blobs` (the shipped int8 blobs' layers and
//! whole encoders); the harness is here.
#![no_std]
#![no_main]

use core::fmt::Write as _;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use detector_core::int8_weights;
use detector_core::kernels::DSP_KERNELS;

mod blobs;
mod check;
mod layers;
#[path = "../../panic.rs"]
mod panic;

include!("../../common.rs");

/// The panic handler prints where (src/panic.rs).
const PANIC_LOCATION: bool = true;

/// 4-byte alignment for the embedded blobs.
#[repr(C, align(4))]
struct Aligned<T: ?Sized>(T);

const RANDOM_LAYERS: u32 = 1500;
const INPUTS_PER_BLOB_LAYER: u32 = 40;
const MAX_IN: usize = 128;
const MAX_OUT: usize = 70;
/// Room for the largest packed layer, 3 bytes of misalignment and 16 bytes after the last pair.
const WEIGHT_BYTES: usize = int8_weights::packed_len(MAX_IN, MAX_OUT) + 3 + 16;

/// xorshift32.
struct Rng(u32);

impl Rng {
    fn next(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }
    /// Uniform in `lo..=hi` (small ranges; the modulo bias does not matter here).
    fn range(&mut self, lo: i32, hi: i32) -> i32 {
        lo + (self.next() % (hi - lo + 1) as u32) as i32
    }
    fn coin(&mut self) -> bool {
        self.next() & 1 == 1
    }
}

struct Tally {
    cases: u32,
    outputs: u32,
    mismatches: u32,
    /// Cases whose parameters pass `FusedRequant::check`, so also run through the fused loop.
    fused: u32,
}

#[entry]
fn main() -> ! {
    let ok = match hio::hstdout() {
        Ok(mut out) => {
            let mut tally = Tally {
                cases: 0,
                outputs: 0,
                mismatches: 0,
                fused: 0,
            };
            let mut rng = Rng(0x2545_F491);
            layers::random_layers(&mut out, &mut tally, &mut rng);
            layers::edge_layers(&mut out, &mut tally);
            layers::fused_edge_layers(&mut out, &mut tally);
            let blobs_ok = blobs::blob_layers(&mut out, &mut tally, &mut rng);
            blobs::blob_encoders(&mut out, &mut tally, &mut rng);
            let _ = writeln!(
                out,
                "#kernel-check dsp={} cases={} outputs={} mismatches={} fused={}",
                u8::from(DSP_KERNELS),
                tally.cases,
                tally.outputs,
                tally.mismatches,
                tally.fused
            );
            blobs_ok && tally.mismatches == 0
        }
        Err(()) => false,
    };
    exit(ok)
}
