//! How the blob target mutates a seed blob: byte edits on the sealed blob, payload edits and
//! splices resealed, and field-aware edits of the decoded model serialised by the blob's own
//! writer (unvalidated) and resealed, so the edit reaches postcard and `validate`.

use detector_core::blob::{Activation, InputKind, Numeric, OutputHead, HEADER_LEN};
use detector_core::owned::OwnedModel;
use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{seal, BlobTarget, MAX_BLOB};
use crate::corpus::SeedBlob;
use crate::mutate::{any_f32, byte_edits, interesting_i32, special_f32};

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
                InputKind::ObservationDelta => InputKind::ObservationDelta2,
                InputKind::ObservationDelta2 => InputKind::Observation,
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

impl BlobTarget {
    pub(super) fn mutated_blob(&self, rng: &mut ChaCha8Rng, seed: &SeedBlob) -> Vec<u8> {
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
