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

use detector_core::blob::{
    crc32, Activation, BlobHeader, InputKind, LoadError, ModelBlob, Numeric, OutputHead,
    FORMAT_VERSION, HEADER_LEN,
};
use detector_core::encoder::InferenceError;
use detector_core::owned::OwnedModel;
use detector_core::{DegradedReason, Detector, RewardEncoder, OBS_DIM};
use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{check_report, f32s, Reader, StepInput, Target};
use crate::corpus::{realistic_observation, seed_blobs, SeedBlob};
use crate::mutate::{any_f32, byte_edits, interesting_i32, special_f32};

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

/// Outcome classes: where `parse` stopped, or that the blob ran.
const OUTCOMES: [&str; 15] = [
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
];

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
    let mut out = vec![0u8; HEADER_LEN];
    BlobHeader::new_unchecked(&mut out[..]).set_fields(
        FORMAT_VERSION,
        payload.len() as u32,
        crc32(payload),
    );
    out.extend_from_slice(payload);
    out
}

/// An editable model with the two counts `OwnedModel::view` derives, so they can disagree
/// with the contents.
struct Editable {
    model: OwnedModel,
    input_dim: Option<u16>,
    layer_count: Option<u8>,
}

impl Editable {
    /// The payload, postcard, without validation (the point is to write invalid models).
    fn payload(&self) -> Vec<u8> {
        let mut view = self.model.view();
        if let Some(d) = self.input_dim {
            view.meta.input_dim = d;
        }
        if let Some(c) = self.layer_count {
            view.meta.layer_count = c;
        }
        // The blob's own writer, unvalidated: the weights padding it computes keeps the
        // edited blob's layers word-aligned, so the checks after the alignment one see it.
        let mut buf = vec![0u8; view.max_emitted_len() + 64];
        match view.emit_unvalidated(&mut buf) {
            Ok(n) => buf[HEADER_LEN..n].to_vec(),
            Err(_) => Vec::new(),
        }
    }
}

fn random_layer_index(rng: &mut ChaCha8Rng, m: &OwnedModel) -> Option<usize> {
    (!m.layers.is_empty()).then(|| rng.random_range(0..m.layers.len()))
}

/// Writes `value` over a random 4-byte element of a byte field.
fn set_word(rng: &mut ChaCha8Rng, field: &mut [u8], value: [u8; 4]) {
    let n = field.len() / 4;
    if n > 0 {
        let i = 4 * rng.random_range(0..n);
        field[i..i + 4].copy_from_slice(&value);
    }
}

/// A float for a parameter: special, arbitrary bits, or a huge-but-finite scale-up.
fn float_for(rng: &mut ChaCha8Rng, old: f32) -> f32 {
    match rng.random_range(0..4) {
        0 | 1 => special_f32(rng),
        2 => any_f32(rng),
        _ => old * [1e10f32, 1e30, -1e20, 1e-30][rng.random_range(0..4)],
    }
}

/// One field-aware edit of the decoded model.
fn field_edit(rng: &mut ChaCha8Rng, e: &mut Editable) {
    let m = &mut e.model;
    let float_f = m.numeric == Numeric::F32;
    match rng.random_range(0..20) {
        0 => {
            if let Some(v) = pick_mut(rng, &mut m.norm_mean) {
                *v = float_for(rng, *v);
            }
        }
        1 => {
            if let Some(v) = pick_mut(rng, &mut m.norm_std) {
                *v = match rng.random_range(0..3) {
                    0 => special_f32(rng),
                    // At the floor: valid, and turns a reading into a huge input.
                    1 => 1e-6,
                    _ => *v * 1e-6,
                };
            }
        }
        2 => m.alarm_threshold = float_for(rng, m.alarm_threshold),
        3 => {
            let i = rng.random_range(0..2);
            m.output_scale[i] = float_for(rng, m.output_scale[i]);
        }
        4 => m.input_quant.scale = float_for(rng, m.input_quant.scale),
        5 => {
            m.input_quant.zero_point = if rng.random_bool(0.5) {
                rng.random_range(-130..=130)
            } else {
                interesting_i32(rng)
            }
        }
        6 => {
            if let Some(l) = random_layer_index(rng, m) {
                let layer = &mut m.layers[l];
                let w = if float_f {
                    float_for(rng, 1.0).to_le_bytes()
                } else {
                    interesting_i32(rng).to_le_bytes()
                };
                if float_f || rng.random_bool(0.5) {
                    set_word(rng, &mut layer.weights, w);
                } else {
                    // int8 weights at their extremes, the whole matrix: the accumulators'
                    // largest magnitude.
                    let b = *[0x7Fu8, 0x80, 0x81].choose(rng).unwrap_or(&0x7F);
                    layer.weights.iter_mut().for_each(|x| *x = b);
                }
            }
        }
        7 => {
            if let Some(l) = random_layer_index(rng, m) {
                let b = if float_f {
                    float_for(rng, 1.0).to_le_bytes()
                } else {
                    interesting_i32(rng).to_le_bytes()
                };
                set_word(rng, &mut m.layers[l].bias, b);
            }
        }
        8 => {
            if let Some(l) = random_layer_index(rng, m) {
                let v = interesting_i32(rng).to_le_bytes();
                set_word(rng, &mut m.layers[l].multiplier, v);
            }
        }
        9 => {
            if let Some(l) = random_layer_index(rng, m) {
                if let Some(s) = pick_mut(rng, &mut m.layers[l].shift) {
                    *s = if rng.random_bool(0.5) {
                        rng.random()
                    } else {
                        *[30u8, 31, 0xE1, 0xE0, 0x7F, 0x80].choose(rng).unwrap_or(&0)
                    };
                }
            }
        }
        10 => {
            if let Some(l) = random_layer_index(rng, m) {
                let layer = &mut m.layers[l];
                if rng.random_bool(0.5) {
                    layer.input_zero_point = rng.random_range(-130..=130);
                } else {
                    layer.output_zero_point = rng.random_range(-130..=130);
                }
            }
        }
        11 => {
            if let Some(l) = random_layer_index(rng, m) {
                let lut = &mut m.layers[l].lut;
                let n = rng.random_range(1..=8);
                for _ in 0..n {
                    if let Some(b) = pick_mut(rng, lut) {
                        *b = *[0u8, 0x7F, 0x80, 0xFF].choose(rng).unwrap_or(&0);
                    }
                }
            }
        }
        12 => {
            if let Some(l) = random_layer_index(rng, m) {
                let layer = &mut m.layers[l];
                if rng.random_bool(0.5) {
                    layer.in_dim = random_dim(rng, layer.in_dim);
                } else {
                    layer.out_dim = random_dim(rng, layer.out_dim);
                }
            }
        }
        13 => e.input_dim = Some(random_dim(rng, m.norm_mean.len() as u16)),
        14 => {
            e.layer_count = Some(if rng.random_bool(0.5) {
                rng.random()
            } else {
                rng.random_range(0..=6)
            })
        }
        15 => {
            m.numeric = *[Numeric::F32, Numeric::Int8, Numeric::Int16x8]
                .choose(rng)
                .unwrap_or(&Numeric::F32);
        }
        16 => {
            if rng.random_bool(0.5) {
                m.head = if m.head == OutputHead::Beta {
                    OutputHead::Normal
                } else {
                    OutputHead::Beta
                };
            } else if let Some(l) = random_layer_index(rng, m) {
                m.layers[l].activation = *[
                    Activation::Identity,
                    Activation::Relu,
                    Activation::Elu,
                    Activation::Tanh,
                ]
                .choose(rng)
                .unwrap_or(&Activation::Elu);
            }
        }
        17 => {
            // Drop or duplicate a layer.
            if let Some(l) = random_layer_index(rng, m) {
                if rng.random_bool(0.5) || m.layers.len() >= 5 {
                    m.layers.remove(l);
                } else {
                    let copy = m.layers[l].clone();
                    m.layers.insert(l, copy);
                }
            }
        }
        18 => {
            // Switch the input kind: with the normalisation resized to match (a valid state
            // length whose first layer disagrees) or not.
            m.input_kind = match m.input_kind {
                InputKind::Observation => InputKind::ObservationDelta,
                InputKind::ObservationDelta => InputKind::Observation,
            };
            if rng.random_bool(0.5) {
                let n = m.input_kind.state_len();
                m.norm_mean.resize(n, 0.0);
                m.norm_std.resize(n, 1.0);
            }
        }
        _ => {
            // Resize a byte field by a few bytes.
            if let Some(l) = random_layer_index(rng, m) {
                let layer = &mut m.layers[l];
                let field = match rng.random_range(0..5) {
                    0 => &mut layer.weights,
                    1 => &mut layer.bias,
                    2 => &mut layer.multiplier,
                    3 => &mut layer.shift,
                    _ => &mut layer.lut,
                };
                let delta = rng.random_range(1..=8usize);
                if rng.random_bool(0.5) {
                    field.truncate(field.len().saturating_sub(delta));
                } else {
                    field.extend(std::iter::repeat_n(0u8, delta));
                }
            }
            m.window_len = rng.random_range(0..=10);
        }
    }
}

fn random_dim(rng: &mut ChaCha8Rng, old: u16) -> u16 {
    match rng.random_range(0..4) {
        0 => 0,
        1 => old.wrapping_add(rng.random_range(1..=3)),
        2 => old.saturating_sub(1),
        _ => rng.random_range(0..=300),
    }
}

fn pick_mut<'a, T>(rng: &mut ChaCha8Rng, v: &'a mut [T]) -> Option<&'a mut T> {
    if v.is_empty() {
        None
    } else {
        let i = rng.random_range(0..v.len());
        v.get_mut(i)
    }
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

impl BlobTarget {
    fn mutated_blob(&self, rng: &mut ChaCha8Rng, seed: &SeedBlob) -> Vec<u8> {
        let other = &self.seeds[rng.random_range(0..self.seeds.len())];
        match rng.random_range(0..100) {
            // Byte edits anywhere, the CRC left alone: the header and CRC checks.
            0..10 => {
                let mut b = seed.bytes.clone();
                byte_edits(rng, &mut b, &other.bytes, 4, MAX_BLOB);
                b
            }
            // Header fields with a correct CRC: version, reserved, payload length.
            10..15 => {
                let mut b = seed.bytes.clone();
                match rng.random_range(0..3) {
                    0 => b[4..6].copy_from_slice(&rng.random::<u16>().to_le_bytes()),
                    1 => b[6..8].copy_from_slice(&rng.random::<u16>().to_le_bytes()),
                    _ => {
                        let len = match rng.random_range(0..3) {
                            0 => rng.random::<u32>(),
                            1 => u32::MAX,
                            _ => (b.len() - HEADER_LEN) as u32 - rng.random_range(0..8),
                        };
                        b[8..12].copy_from_slice(&len.to_le_bytes());
                    }
                }
                b
            }
            // Payload byte edits, resealed: postcard and validate see them.
            15..35 => {
                let mut p = seed.bytes[HEADER_LEN..].to_vec();
                byte_edits(rng, &mut p, &other.bytes[HEADER_LEN..], 6, MAX_BLOB);
                seal(&p)
            }
            // Splice two payloads at random points, resealed.
            35..42 => {
                let (a, b) = (&seed.bytes[HEADER_LEN..], &other.bytes[HEADER_LEN..]);
                let cut_a = rng.random_range(0..=a.len());
                let cut_b = rng.random_range(0..=b.len());
                let mut p = a[..cut_a].to_vec();
                p.extend_from_slice(&b[cut_b..]);
                p.truncate(MAX_BLOB);
                seal(&p)
            }
            // Random bytes after a valid header.
            42..44 => {
                let n = rng.random_range(0..512);
                let p: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                seal(&p)
            }
            // Field-aware edits of the decoded model, serialised and resealed.
            _ => {
                let mut e = Editable {
                    model: seed.model.clone(),
                    input_dim: None,
                    layer_count: None,
                };
                let edits = 1 + rng.random_range(0..3) * rng.random_range(0..2);
                for _ in 0..edits {
                    field_edit(rng, &mut e);
                }
                let mut p = e.payload();
                if rng.random_bool(0.15) {
                    byte_edits(rng, &mut p, &other.bytes[HEADER_LEN..], 2, MAX_BLOB);
                }
                p.truncate(MAX_BLOB);
                seal(&p)
            }
        }
    }
}

impl Target for BlobTarget {
    fn name(&self) -> &'static str {
        "blob"
    }

    fn describe(&self) -> &'static str {
        "ModelBlob::parse + RewardEncoder + Detector on mutated shipped/synthetic blobs (f32, int8, int16x8)"
    }

    fn outcomes(&self) -> &'static [&'static str] {
        &OUTCOMES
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

    fn check(&self, input: &[u8]) -> Result<usize, String> {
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
            Ok(_) => return Err("a re-emitted blob parses to a different model".into()),
            Err(e) => return Err(format!("a re-emitted blob is refused: {e}")),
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
                        return Err(format!("set_threshold({t}) left threshold {after}"));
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
                                    return Err("infer_accumulators disagrees with infer".into());
                                }
                            }
                            other => {
                                return Err(format!(
                                    "infer on {} values (model takes {input_dim}, finite: \
                                     {finite}) gave {other:?}",
                                    values.len()
                                ))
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
        Ok(OUTCOMES.len() - if failed_closed { 1 } else { 2 })
    }
}
