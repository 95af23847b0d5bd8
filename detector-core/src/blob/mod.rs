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
#[cfg(test)]
mod fixtures;
mod header;
mod input_kind;
mod records;
mod repr;
mod validate;

pub use error::{EmitError, LoadError};
pub use header::{crc32, BlobHeader, FORMAT_VERSION, HEADER_LEN, MAGIC};
pub use input_kind::InputKind;
pub use records::{
    Activation, LayerRecord, ModelMeta, Numeric, OutputHead, QuantParams, LUT16_LEN, LUT_LEN,
    NORM_STD_FLOOR,
};
pub use repr::ModelBlob;
