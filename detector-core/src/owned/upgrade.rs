//! [`upgrade_format_3`]: a format-3 blob (row-major int8 weights, biases without the input
//! zero point) re-laid as format 4, and why an upgrade can fail ([`UpgradeError`]).

extern crate std;

use std::vec;
use std::vec::Vec;

use super::{OwnedLayer, OwnedModel};
use crate::blob::{Activation, BlobHeader, EmitError, LoadError, ModelMeta, Numeric, HEADER_LEN};
use crate::int8_weights::PackError;

/// A layer record of blob format 3: format 4's without the weights padding, int8 weights
/// row-major and the bias without the input zero point.
#[derive(serde::Deserialize, serde::Serialize)]
struct LayerRecordFormat3<'a> {
    in_dim: u16,
    out_dim: u16,
    activation: Activation,
    input_zero_point: i32,
    output_zero_point: i32,
    #[serde(borrow, with = "serde_bytes")]
    weights: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    bias: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    multiplier: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    shift: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    lut: &'a [u8],
}

/// Why a blob could not be upgraded.
#[derive(Debug, Clone, PartialEq)]
pub enum UpgradeError {
    /// Not a blob, or its header or CRC is wrong (as [`ModelBlob::parse`] reports it).
    Header(LoadError),
    /// A version other than 3 (`FORMAT_VERSION` blobs need no upgrade).
    Version(u16),
    /// The payload does not decode as format 3.
    Malformed(&'static str),
    /// An int8 layer's weights cannot be laid out (a weight of −128, or a wrong length).
    Layout { layer: usize, error: PackError },
    /// The upgraded blob fails format 4's checks.
    Emit(EmitError),
}

impl std::fmt::Display for UpgradeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            UpgradeError::Header(e) => write!(f, "{e}"),
            UpgradeError::Version(v) => write!(f, "blob format version {v}, not 3"),
            UpgradeError::Malformed(what) => write!(f, "format-3 payload malformed: {what}"),
            UpgradeError::Layout { layer, error } => write!(f, "layer {layer}: {error}"),
            UpgradeError::Emit(e) => write!(f, "{e}"),
        }
    }
}

/// Re-lays a format-3 blob as format 4 ([`crate::blob`]): every int8 layer's weights in the
/// layout of [`crate::int8_weights`] and its bias with the input zero point folded in
/// ([`crate::int8_weights::folded_bias`]); everything else, f32 and int16x8 layers included,
/// byte for byte. Deterministic, and the encoder computes the same bits from either form: an
/// accumulator is `b + Σ w·(x − zp) = (b − zp·Σ w) + Σ w·x` modulo 2^32.
pub fn upgrade_format_3(bytes: &[u8]) -> Result<Vec<u8>, UpgradeError> {
    let header = BlobHeader::new_checked(bytes).map_err(UpgradeError::Header)?;
    if header.magic() != crate::blob::MAGIC {
        return Err(UpgradeError::Header(LoadError::BadMagic {
            found: header.magic(),
        }));
    }
    if header.version() != 3 {
        return Err(UpgradeError::Version(header.version()));
    }
    let end = HEADER_LEN.saturating_add(header.payload_len() as usize);
    let payload = bytes
        .get(HEADER_LEN..end)
        .ok_or(UpgradeError::Header(LoadError::Truncated {
            needed: end,
            available: bytes.len(),
        }))?;
    let computed = crate::blob::crc32(payload);
    if computed != header.crc() {
        return Err(UpgradeError::Header(LoadError::CrcMismatch {
            expected: header.crc(),
            computed,
        }));
    }
    let (meta, mut rest): (ModelMeta<'_>, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|_| UpgradeError::Malformed("model header"))?;
    let floats = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let mut layers = Vec::new();
    for index in 0..meta.layer_count {
        let (l, tail): (LayerRecordFormat3<'_>, &[u8]) =
            postcard::take_from_bytes(rest).map_err(|_| UpgradeError::Malformed("layer record"))?;
        rest = tail;
        let (n_in, n_out) = (usize::from(l.in_dim), usize::from(l.out_dim));
        let (mut weights, mut bias) = (l.weights.to_vec(), l.bias.to_vec());
        if meta.numeric == Numeric::Int8 {
            let layout = |error| UpgradeError::Layout {
                layer: usize::from(index),
                error,
            };
            weights = vec![0u8; crate::int8_weights::packed_len(n_in, n_out)];
            crate::int8_weights::pack(l.weights, n_in, n_out, &mut weights).map_err(layout)?;
            let rows = l.weights.chunks_exact(n_in.max(1));
            bias = l
                .bias
                .chunks_exact(4)
                .zip(rows)
                .flat_map(|(b, row)| {
                    let b = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                    crate::int8_weights::folded_bias(b, row, l.input_zero_point).to_le_bytes()
                })
                .collect();
        }
        layers.push(OwnedLayer {
            in_dim: l.in_dim,
            out_dim: l.out_dim,
            activation: l.activation,
            input_zero_point: l.input_zero_point,
            output_zero_point: l.output_zero_point,
            weights,
            bias,
            multiplier: l.multiplier.to_vec(),
            shift: l.shift.to_vec(),
            lut: l.lut.to_vec(),
        });
    }
    if !rest.is_empty() {
        return Err(UpgradeError::Malformed("bytes after the last layer"));
    }
    let model = OwnedModel {
        input_kind: meta.input_kind,
        model_id: meta.model_id,
        numeric: meta.numeric,
        head: meta.head,
        window_len: meta.window_len,
        alarm_threshold: meta.alarm_threshold,
        norm_mean: floats(meta.norm_mean),
        norm_std: floats(meta.norm_std),
        input_quant: meta.input_quant,
        output_scale: meta.output_scale,
        layers,
    };
    model.to_bytes().map_err(UpgradeError::Emit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::OutputHead;
    use crate::int8_weights;
    use crate::owned::{random_inputs, FloatMlp, WeightScales};

    /// The format-3 bytes of a model: int8 weights decoded back to row-major, biases unfolded.
    fn format_3_bytes(m: &OwnedModel) -> Vec<u8> {
        let view = m.view();
        let mut payload = vec![0u8; view.max_emitted_len()];
        let mut used = postcard::to_slice(&view.meta, &mut payload).unwrap().len();
        for l in &m.layers {
            let (n_in, n_out) = (usize::from(l.in_dim), usize::from(l.out_dim));
            let (mut weights, mut bias) = (l.weights.clone(), l.bias.clone());
            if m.numeric == Numeric::Int8 {
                weights = (0..n_out * n_in)
                    .map(|k| {
                        int8_weights::weight(&l.weights, n_in, n_out, k / n_in, k % n_in) as i8
                            as u8
                    })
                    .collect();
                bias = weights
                    .chunks(n_in)
                    .zip(l.bias.chunks(4))
                    .flat_map(|(row, b)| {
                        let sum: i32 = row.iter().map(|w| i32::from(*w as i8)).sum();
                        let b = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                        b.wrapping_add(l.input_zero_point.wrapping_mul(sum))
                            .to_le_bytes()
                    })
                    .collect();
            }
            let record = LayerRecordFormat3 {
                in_dim: l.in_dim,
                out_dim: l.out_dim,
                activation: l.activation,
                input_zero_point: l.input_zero_point,
                output_zero_point: l.output_zero_point,
                weights: &weights,
                bias: &bias,
                multiplier: &l.multiplier,
                shift: &l.shift,
                lut: &l.lut,
            };
            used += postcard::to_slice(&record, &mut payload[used..])
                .unwrap()
                .len();
        }
        payload.truncate(used);
        [&crate::blob::header_for(3, &payload)[..], &payload].concat()
    }

    #[test]
    fn upgrading_format_3_gives_what_export_writes() {
        let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 42);
        let calib = random_inputs(19, 64, 1);
        let models = [
            OwnedModel::from_f32(&mlp, 7, OutputHead::Beta),
            OwnedModel::quantize_int8(&mlp, 7, OutputHead::Beta, &calib).unwrap(),
            OwnedModel::quantize_int8_with(
                &mlp,
                7,
                OutputHead::Beta,
                &calib,
                WeightScales::PerTensor,
            )
            .unwrap(),
            OwnedModel::quantize_int16x8(
                &mlp,
                7,
                OutputHead::Beta,
                &calib,
                WeightScales::PerChannel,
                4.0,
            )
            .unwrap(),
        ];
        for m in models {
            let v4 = m.to_bytes().unwrap();
            let v3 = format_3_bytes(&m);
            assert_eq!(upgrade_format_3(&v3).unwrap(), v4, "{:?}", m.numeric);
            assert_eq!(upgrade_format_3(&v4), Err(UpgradeError::Version(4)));
        }
        let mut bad = format_3_bytes(&OwnedModel::from_f32(&mlp, 7, OutputHead::Beta));
        let last = bad.len() - 1;
        bad[last] ^= 1;
        assert!(matches!(
            upgrade_format_3(&bad),
            Err(UpgradeError::Header(LoadError::CrcMismatch { .. }))
        ));
    }
}
