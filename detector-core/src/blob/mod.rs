//! The model blob: the trained reward encoder as the device stores it.
//!
//! ```text
//! offset  size  field
//!      0     4  magic "AVRD"
//!      4     2  format version (u16 LE), currently 4
//!      6     2  reserved, must be 0
//!      8     4  payload length in bytes (u32 LE)
//!     12     4  CRC-32/ISO-HDLC of the payload (u32 LE)
//!     16     n  payload: postcard(ModelMeta), then `layer_count` × postcard(LayerRecord)
//! ```
//!
//! The fixed header is a checked byte view ([`BlobHeader`]) so a wrong file is refused before the
//! payload is touched. The payload borrows weights in place: loading a blob from flash copies no
//! weight into RAM. [`ModelBlob::parse`] validates every dimension and byte length against the
//! compile-time capacities, and every value the kernels rely on (finite f32s, positive scales
//! and multipliers, chained zero points: [`ModelBlob::validate`]), and returns a typed
//! [`LoadError`] naming the field; once parsed, the kernels can index the weights without
//! further checks failing. Writing ([`ModelBlob::emit`]) needs no heap either.
//!
//! All multi-byte numbers inside byte fields are little-endian.
//!
//! The payload's first byte is the [`InputKind`] code: what the encoder reads, the observation
//! alone or the observation and its difference to the previous step's (a Markov state). An
//! unknown code is refused by name ([`LoadError::UnknownInputKind`]) before anything else is
//! read, and `input_dim` must be that kind's state length. Version 2 had no input kind (its
//! encoders read the observation) and is refused by version.
//!
//! In an integer blob the last layer is not requantized: its int32 accumulators times
//! [`ModelMeta::output_scale`] are the network's outputs. A fault drives the outputs beyond
//! anything calibration saw; an int8 output would saturate there and turn the most anomalous
//! steps into ties, and the head after it (softplus, a division) is float anyway. Version 1
//! requantized the last layer to int8 and is no longer read.
//!
//! Since version 4 an int8 layer's weights are stored in the layout of [`crate::int8_weights`]
//! (row pairs in 16-bit lanes, blocks of four rows, input quads: what the Cortex-M4's `SMLAD`
//! and x86's `pmaddwd` read without unpacking) and its bias has the input zero point folded in
//! (`b − zp_in · Σ w`), and every layer's weights start on a 4-byte boundary of the blob (the
//! `weights_padding` field before them holds 0 to 3 zero bytes; the DSP kernel loads words).
//! Version 3 stored int8 weights row-major with the plain bias: it is refused by version, and
//! `host-trainer upgrade-blob` re-lays a version-3 blob (deterministic, every result the same).
//!
//! **Invariant**: a [`ModelBlob`] returned by [`ModelBlob::parse`] has passed
//! [`ModelBlob::validate`], so every byte field holds exactly what its dimensions say and the
//! kernels index it without a bounds check failing. One assembled by hand (its fields are
//! public) promises nothing until `validate` accepts it; [`ModelBlob::emit`] validates first.
//!
//! | file            | holds                                                              |
//! |-----------------|--------------------------------------------------------------------|
//! | `header.rs`     | the 16-byte header: [`BlobHeader`] over `mod field` ranges, [`crc32`] |
//! | `records.rs`    | the payload's records: [`ModelMeta`], [`LayerRecord`] and their enums |
//! | `input_kind.rs` | [`InputKind`], the payload's first byte                            |
//! | `repr.rs`       | [`ModelBlob`]: `parse` (header, CRC, postcard, alignment), `emit`  |
//! | `validate.rs`   | [`ModelBlob::validate`]: every dimension, byte length and domain   |
//! | `error.rs`      | [`LoadError`], [`EmitError`] and their messages                    |
//!
//! ```
//! use detector_core::blob::{LoadError, ModelBlob};
//! assert!(matches!(ModelBlob::parse(b"not a blob"), Err(LoadError::Truncated { .. })));
//! assert!(matches!(ModelBlob::parse(&[0u8; 32]), Err(LoadError::BadMagic { .. })));
//! ```

mod error;
mod header;
mod input_kind;
mod records;
mod repr;
mod validate;

pub use error::{EmitError, LoadError};
pub use header::{crc32, header_for, BlobHeader, FORMAT_VERSION, HEADER_LEN, MAGIC};
pub use input_kind::InputKind;
pub use records::{
    Activation, LayerRecord, ModelMeta, Numeric, OutputHead, QuantParams, LUT16_LEN, LUT_LEN,
    NORM_STD_FLOOR,
};
pub use repr::ModelBlob;

/// Models and byte edits the blob tests share (test builds only).
#[cfg(test)]
mod fixtures {

    use super::*;
    use crate::owned::{random_inputs, FloatMlp, OwnedModel};

    pub(super) fn model(numeric: Numeric) -> OwnedModel {
        let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 42);
        match numeric {
            Numeric::F32 => OwnedModel::from_f32(&mlp, 0xA11CE, OutputHead::Beta),
            Numeric::Int8 => OwnedModel::quantize_int8(
                &mlp,
                0xA11CE,
                OutputHead::Beta,
                &random_inputs(19, 64, 1),
            )
            .unwrap(),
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
        [&header_for(FORMAT_VERSION, payload)[..], payload].concat()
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
}
