//! `blob`: `ModelBlob::parse` on mutated real blobs of every numeric scheme, then, for every
//! blob that parses, the encoder and the `Detector` on observations that include NaN, ±∞,
//! subnormals and magnitudes that overflow.
//!
//! Input: `[u32 LE blob length][blob][script]`, the script a sequence of operations on a
//! `Detector` built over the blob (see [`Op`]).
//!
//! Mutations: byte edits on a sealed blob (header, CRC); byte edits inside the payload with
//! the CRC resealed, so postcard decoding and `validate` see them; splices of two payloads;
//! field-aware edits of the decoded model (non-finite and subnormal floats in weights, biases,
//! normalisers, threshold and scales; multipliers, shifts, zero points and tables at their
//! edges; dimensions, layer counts, schemes, heads and activations swapped; layers dropped or
//! duplicated; extreme but valid values that make a parsed model overflow at run time), each
//! serialised with postcard and resealed.
//!
//! Oracle: no panic; a parsed blob re-validates and re-emits to a blob that parses to the
//! same model; every inference on a wrong-length or non-finite state is refused; every
//! `StepReport` passes [`super::check_report`] (no `Normal` on a non-finite value).
//!
//! `mutations.rs` holds the blob mutations; this file the target, its script and its oracle.

mod mutations;

use detector_core::blob::{header_for, LoadError, ModelBlob, Numeric, FORMAT_VERSION};
use detector_core::encoder::InferenceError;
use detector_core::owned::OwnedModel;
use detector_core::{DegradedReason, Detector, RewardEncoder, OBS_DIM};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{check_report, f32s, About, Reader, StepInput, Target, Violation};
use crate::corpus::{realistic_observation, seed_blobs, SeedBlob};
use crate::mutate::{any_f32, special_f32};

/// Longest blob generated (the largest seed is ~60 kB: 4 layers of 128).
pub const MAX_BLOB: usize = 96 * 1024;
/// Most script operations per case.
const MAX_OPS: usize = 8;

/// The blob target.
pub struct BlobTarget {
    seeds: &'static [SeedBlob],
}

impl BlobTarget {
    /// Builds the seed corpus (shipped and synthetic blobs).
    pub fn new() -> Self {
        Self {
            seeds: seed_blobs(),
        }
    }
}

impl Default for BlobTarget {
    fn default() -> Self {
        Self::new()
    }
}

/// The target; its outcome classes: where `parse` stopped, or that the blob ran.
static ABOUT: About = About {
    name: "blob",
    description: "ModelBlob::parse + RewardEncoder + Detector on mutated shipped/synthetic blobs (f32, int8, int16x8)",
    outcomes: &[
    "refused: truncated",
    "refused: bad magic",
    "refused: version",
    "refused: CRC mismatch",
    "refused: unknown input kind",
    "refused: malformed postcard",
    "refused: trailing bytes",
    "refused: capacity",
    "refused: dimension mismatch",
    "refused: invalid parameter",
    "refused: non-finite",
    "refused: out of domain",
    "refused: zero point chain",
    "parsed, ran: no non-finite reward",
    "parsed, ran: a non-finite reward/mean failed closed",
],
};

fn outcome_of(e: &LoadError) -> usize {
    match e {
        LoadError::Truncated { .. } => 0,
        LoadError::BadMagic { .. } => 1,
        LoadError::UnsupportedVersion { .. } => 2,
        LoadError::CrcMismatch { .. } => 3,
        LoadError::UnknownInputKind { .. } => 4,
        LoadError::Malformed { .. } => 5,
        LoadError::TrailingBytes { .. } => 6,
        LoadError::CapacityExceeded { .. } => 7,
        LoadError::DimensionMismatch { .. } => 8,
        LoadError::InvalidParameter { .. } => 9,
        LoadError::NonFinite { .. } => 10,
        LoadError::OutOfDomain { .. } => 11,
        LoadError::ZeroPointMismatch { .. } => 12,
    }
}

/// A header and CRC for `payload`.
pub fn seal(payload: &[u8]) -> Vec<u8> {
    [&header_for(FORMAT_VERSION, payload)[..], payload].concat()
}

/// One script operation on the `Detector` built over a parsed blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
enum Op {
    /// `step(None)`.
    Missing = 0,
    /// `step(Some(19 values))`, then 19 f32.
    Step = 1,
    /// `reset()`.
    Reset = 2,
    /// `set_threshold(f32)`, then one f32.
    Threshold = 3,
    /// `encoder.infer(state)` directly, then a length byte and that many f32.
    Infer = 4,
    /// `step(Some(slice))` with a length byte and that many f32 (wrong lengths).
    StepSlice = 5,
}

/// An observation for `seed`'s model: near its normalisation, far from it, or with special
/// values in a few places.
fn observation_for(rng: &mut ChaCha8Rng, model: &OwnedModel, len: usize) -> Vec<f32> {
    let mut o: Vec<f32> = match rng.random_range(0..4) {
        0 => realistic_observation(rng).to_vec(),
        1 => (0..OBS_DIM)
            .map(|i| {
                let mean = model.norm_mean.get(i).copied().unwrap_or(0.0);
                let std = model.norm_std.get(i).copied().unwrap_or(1.0);
                let k = [1.0f32, 10.0, 1e3, 1e6][rng.random_range(0..4)];
                mean + std * k * rng.random_range(-1.0f32..1.0)
            })
            .collect(),
        2 => (0..OBS_DIM).map(|_| any_f32(rng)).collect(),
        _ => vec![0.0; OBS_DIM],
    };
    o.resize(len, 0.0);
    if rng.random_bool(0.35) && !o.is_empty() {
        for _ in 0..rng.random_range(1..=3) {
            let i = rng.random_range(0..o.len());
            o[i] = special_f32(rng);
        }
    }
    o
}

fn push_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

impl Target for BlobTarget {
    fn about(&self) -> &'static About {
        &ABOUT
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        let seed = &self.seeds[rng.random_range(0..self.seeds.len())];
        // One case in eight runs an unmutated seed: their inference on odd inputs.
        let blob = if rng.random_bool(0.125) {
            seed.bytes.clone()
        } else {
            self.mutated_blob(rng, seed)
        };
        out.extend_from_slice(&(blob.len() as u32).to_le_bytes());
        out.extend_from_slice(&blob);
        for _ in 0..rng.random_range(1..=MAX_OPS) {
            let op = match rng.random_range(0..20) {
                0..2 => Op::Missing,
                2..14 => Op::Step,
                14 => Op::Reset,
                15 => Op::Threshold,
                16..18 => Op::Infer,
                _ => Op::StepSlice,
            };
            out.push(op as u8);
            match op {
                Op::Missing | Op::Reset => {}
                Op::Step => push_f32s(out, &observation_for(rng, &seed.model, OBS_DIM)),
                Op::Threshold => push_f32s(
                    out,
                    &[if rng.random_bool(0.5) {
                        special_f32(rng)
                    } else {
                        rng.random_range(-1.0..1.0)
                    }],
                ),
                Op::Infer | Op::StepSlice => {
                    let n = if rng.random_bool(0.5) {
                        seed.model.norm_mean.len()
                    } else {
                        rng.random_range(0..=40)
                    };
                    out.push(n as u8);
                    push_f32s(out, &observation_for(rng, &seed.model, n));
                }
            }
        }
    }

    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        let mut r = Reader::new(input);
        let len = r.u32().unwrap_or(0) as usize;
        let blob_bytes = r.take(len.min(r.remaining())).unwrap_or(&[]);
        let blob = match ModelBlob::parse(blob_bytes) {
            Ok(b) => b,
            Err(e) => {
                // The error's text is what an operator sees: it must format.
                let _ = e.to_string();
                return Ok(outcome_of(&e));
            }
        };
        blob.validate()
            .map_err(|e| format!("a parsed blob fails validate: {e}"))?;
        let mut buf = vec![0u8; blob.max_emitted_len()];
        let n = blob
            .emit(&mut buf)
            .map_err(|e| format!("a parsed blob does not re-emit: {e}"))?;
        match ModelBlob::parse(&buf[..n]) {
            Ok(again) if again == blob => {}
            Ok(_) => {
                return Err(Violation::from(
                    "a re-emitted blob parses to a different model",
                ))
            }
            Err(e) => return Err(Violation(format!("a re-emitted blob is refused: {e}"))),
        }
        let encoder = RewardEncoder::new(blob);
        let input_dim = encoder.input_dim();
        let numeric = encoder.blob().meta.numeric;
        let mut detector = Detector::new(encoder.clone());
        let mut latched = false;
        let mut failed_closed = false;
        let mut note = |report: &detector_core::StepReport| {
            failed_closed |= matches!(
                report.degraded,
                Some(DegradedReason::NonFiniteReward | DegradedReason::NonFiniteWindow)
            );
        };
        while let Some(op) = r.u8() {
            match op % 6 {
                0 => {
                    let report = detector.step(None);
                    check_report(&report, StepInput::Missing, detector.threshold(), latched)?;
                    latched = report.alarm_latched;
                    note(&report);
                }
                1 => {
                    let Some(bytes) = r.take(4 * OBS_DIM) else {
                        break;
                    };
                    let obs: Vec<f32> = f32s(bytes).collect();
                    let report = detector.step(Some(&obs));
                    check_report(
                        &report,
                        StepInput::of(Some(&obs)),
                        detector.threshold(),
                        latched,
                    )?;
                    latched = report.alarm_latched;
                    note(&report);
                }
                2 => {
                    detector.reset();
                    latched = false;
                }
                3 => {
                    let Some(t) = r.f32() else { break };
                    let before = detector.threshold();
                    detector.set_threshold(t);
                    let after = detector.threshold();
                    if !after.is_finite() || (!t.is_finite() && after.to_bits() != before.to_bits())
                    {
                        return Err(Violation(format!(
                            "set_threshold({t}) left threshold {after}"
                        )));
                    }
                }
                op => {
                    let Some(n) = r.u8() else { break };
                    let Some(bytes) = r.take(4 * usize::from(n)) else {
                        break;
                    };
                    let values: Vec<f32> = f32s(bytes).collect();
                    if op == 4 {
                        let result = encoder.infer(&values);
                        let acc = encoder.infer_accumulators(&values);
                        let finite = values.iter().all(|v| v.is_finite());
                        match result {
                            Err(InferenceError::WrongInputLength { .. })
                                if values.len() != input_dim => {}
                            Err(InferenceError::NonFiniteInput { index })
                                if values.len() == input_dim
                                    && !values.get(index).is_some_and(|v| v.is_finite()) => {}
                            Ok(_) if values.len() == input_dim && finite => {
                                if (numeric == Numeric::F32) != acc.is_none() {
                                    return Err(Violation::from(
                                        "infer_accumulators disagrees with infer",
                                    ));
                                }
                            }
                            other => {
                                return Err(Violation(format!(
                                    "infer on {} values (model takes {input_dim}, finite: \
                                     {finite}) gave {other:?}",
                                    values.len()
                                )))
                            }
                        }
                    } else {
                        let report = detector.step(Some(&values));
                        check_report(
                            &report,
                            StepInput::of(Some(&values)),
                            detector.threshold(),
                            latched,
                        )?;
                        latched = report.alarm_latched;
                        note(&report);
                    }
                }
            }
        }
        Ok(ABOUT.outcomes.len() - if failed_closed { 1 } else { 2 })
    }
}
