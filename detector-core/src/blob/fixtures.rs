//! Models and byte edits the blob tests share.
#![cfg(test)]

use super::*;
use crate::owned::{random_inputs, FloatMlp, OwnedModel};

pub(super) fn model(numeric: Numeric) -> OwnedModel {
    let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 42);
    match numeric {
        Numeric::F32 => OwnedModel::from_f32(&mlp, 0xA11CE, OutputHead::Beta),
        Numeric::Int8 => {
            OwnedModel::quantize_int8(&mlp, 0xA11CE, OutputHead::Beta, &random_inputs(19, 64, 1))
                .unwrap()
        }
        Numeric::Int16x8 => OwnedModel::quantize_int16x8(
            &mlp,
            0xA11CE,
            OutputHead::Beta,
            &random_inputs(19, 64, 1),
            crate::owned::WeightScales::PerChannel,
            1.0,
        )
        .unwrap(),
    }
    .with_alarm(3, 0.42)
}

/// The same shape reading [o_t, o_t − o_{t−1}]: 38 inputs, calibrated on episode states.
pub(super) fn delta_model(numeric: Numeric) -> OwnedModel {
    let mlp = FloatMlp::random(38, &[64, 64], Activation::Elu, 42);
    let calib = random_inputs(38, 64, 1);
    match numeric {
        Numeric::F32 => OwnedModel::from_f32(&mlp, 0xA11CE, OutputHead::Beta),
        Numeric::Int8 => {
            OwnedModel::quantize_int8(&mlp, 0xA11CE, OutputHead::Beta, &calib).unwrap()
        }
        Numeric::Int16x8 => OwnedModel::quantize_int16x8(
            &mlp,
            0xA11CE,
            OutputHead::Beta,
            &calib,
            crate::owned::WeightScales::PerChannel,
            1.0,
        )
        .unwrap(),
    }
    .with_input_kind(InputKind::ObservationDelta)
    .with_alarm(3, 0.42)
}

/// Serialises a possibly invalid model, with a correct header and CRC.
pub(super) fn craft(m: &OwnedModel) -> Vec<u8> {
    let view = m.view();
    let mut buf = vec![0u8; view.max_emitted_len() + 64];
    let n = view.emit_unvalidated(&mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Replaces the payload and fixes length and CRC.
pub(super) fn reseal(payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; HEADER_LEN];
    BlobHeader::new_unchecked(&mut out[..]).set_fields(
        FORMAT_VERSION,
        payload.len() as u32,
        crc32(payload),
    );
    out.extend_from_slice(payload);
    out
}

/// The bytes of a blob shipped in `models/detector/`.
pub(super) fn shipped(name: &str) -> Vec<u8> {
    let path = std::format!("{}/../models/detector/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A shipped blob and a freshly built one of the same scheme: the corruptions below run
/// on both.
pub(super) fn sources(numeric: Numeric) -> [Vec<u8>; 2] {
    let name = match numeric {
        Numeric::F32 => "door_f32.blob",
        Numeric::Int8 => "door_int8.blob",
        Numeric::Int16x8 => "door_int16x8.blob",
    };
    [shipped(name), model(numeric).to_bytes().unwrap()]
}

/// Serialises an edited blob view, unvalidated, with a correct header and CRC.
pub(super) fn seal(blob: &ModelBlob<'_>) -> Vec<u8> {
    let mut buf = vec![0u8; blob.max_emitted_len()];
    let n = blob.emit_unvalidated(&mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// A copy of `bytes` with element `i` (4 bytes wide) replaced.
pub(super) fn with_word(bytes: &[u8], i: usize, word: [u8; 4]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    out[4 * i..4 * i + 4].copy_from_slice(&word);
    out
}

pub(super) fn i32_at(bytes: &[u8], i: usize) -> i32 {
    crate::kernels::i32_at(bytes, i)
}
