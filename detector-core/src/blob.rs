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
//! ```
//! use detector_core::blob::{LoadError, ModelBlob};
//! assert!(matches!(ModelBlob::parse(b"not a blob"), Err(LoadError::Truncated { .. })));
//! assert!(matches!(ModelBlob::parse(&[0u8; 32]), Err(LoadError::BadMagic { .. })));
//! ```

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::capacity::{MAX_INPUT_DIM, MAX_LAYERS, MAX_LAYER_WIDTH, MAX_WINDOW, OUTPUT_DIM};
use crate::observation::OBS_DIM;

/// The four bytes every blob starts with.
pub const MAGIC: [u8; 4] = *b"AVRD";
/// The payload layout this build reads and writes.
pub const FORMAT_VERSION: u16 = 4;
/// Size of the fixed header.
pub const HEADER_LEN: usize = 16;
/// Smallest normalisation std a blob may hold. A std is a divisor: one below this (a
/// subnormal passes `> 0`) turns a sensor's quantization step into an input of millions and
/// an ordinary reading into infinity. The trainer replaces any std below it by 1.
pub const NORM_STD_FLOOR: f32 = 1e-6;
/// Entries of an int8 activation lookup table (one per int8 input value).
pub const LUT_LEN: usize = 256;
/// Entries of an int16 activation table: 512 segments over the int16 range plus the end
/// point, linearly interpolated (as TFLite's int16 tables).
pub const LUT16_LEN: usize = 513;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32 (ISO-HDLC, the zlib/PNG one) of a byte slice.
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC32.checksum(bytes)
}

mod field {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..4;
    pub const VERSION: Range<usize> = 4..6;
    pub const RESERVED: Range<usize> = 6..8;
    pub const PAYLOAD_LEN: Range<usize> = 8..12;
    pub const CRC: Range<usize> = 12..16;
}

/// A byte view of the fixed blob header; accessors cannot panic once [`BlobHeader::new_checked`]
/// has accepted the buffer.
#[derive(Debug, Clone, Copy)]
pub struct BlobHeader<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> BlobHeader<T> {
    /// Wraps a buffer without checking its length.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer that holds at least a whole header.
    pub fn new_checked(buffer: T) -> Result<Self, LoadError> {
        let available = buffer.as_ref().len();
        if available < HEADER_LEN {
            return Err(LoadError::Truncated {
                needed: HEADER_LEN,
                available,
            });
        }
        Ok(Self { buffer })
    }

    fn u16_at(&self, r: core::ops::Range<usize>) -> u16 {
        let b = self.buffer.as_ref();
        u16::from_le_bytes([b[r.start], b[r.start + 1]])
    }

    fn u32_at(&self, r: core::ops::Range<usize>) -> u32 {
        let b = self.buffer.as_ref();
        u32::from_le_bytes([b[r.start], b[r.start + 1], b[r.start + 2], b[r.start + 3]])
    }

    /// The magic bytes.
    pub fn magic(&self) -> [u8; 4] {
        let b = self.buffer.as_ref();
        [b[0], b[1], b[2], b[3]]
    }
    /// The format version.
    pub fn version(&self) -> u16 {
        self.u16_at(field::VERSION)
    }
    /// The reserved field (written as 0).
    pub fn reserved(&self) -> u16 {
        self.u16_at(field::RESERVED)
    }
    /// Declared payload length.
    pub fn payload_len(&self) -> u32 {
        self.u32_at(field::PAYLOAD_LEN)
    }
    /// Declared CRC-32 of the payload.
    pub fn crc(&self) -> u32 {
        self.u32_at(field::CRC)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> BlobHeader<T> {
    /// Writes every header field.
    pub fn set_fields(&mut self, version: u16, payload_len: u32, crc: u32) {
        let b = self.buffer.as_mut();
        b[field::MAGIC].copy_from_slice(&MAGIC);
        b[field::VERSION].copy_from_slice(&version.to_le_bytes());
        b[field::RESERVED].copy_from_slice(&0u16.to_le_bytes());
        b[field::PAYLOAD_LEN].copy_from_slice(&payload_len.to_le_bytes());
        b[field::CRC].copy_from_slice(&crc.to_le_bytes());
    }
}

/// How the network's numbers are stored.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Numeric {
    /// Weights and biases as f32.
    F32,
    /// int8 weights (per-output-channel scales folded into multipliers), int32 biases.
    Int8,
    /// int8 weights and int32 biases as [`Numeric::Int8`], int16 symmetric activations
    /// (TFLite's "16x8" mode): 256 times the activation resolution for a few hundred bytes.
    Int16x8,
}

/// What the reward encoder reads: the state built from the step's observation.
///
/// One observation is not a Markov state: it says where the arm is, not where it is going.
/// [`InputKind::ObservationDelta`] adds the motion since the previous control step. Stored as
/// one byte, the payload's first (codes below); [`crate::encoder::EncoderInput`] builds the
/// state, and [`crate::Detector`] keeps the previous observation for it.
///
/// | kind               | code | state                                   | values |
/// |--------------------|------|-----------------------------------------|--------|
/// | `Observation`      | 0    | o_t                                     | 19     |
/// | `ObservationDelta` | 1    | [o_t, o_t − o_{t−1}] (element-wise, f32) | 38     |
///
/// The difference is taken on the raw (un-normalised) observation as the device receives it;
/// the blob's normalisation then covers the whole state. With no previous observation (the
/// first step of an episode, or the first complete step after a degraded one) the difference
/// is zero: o_{t−1} := o_t.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum InputKind {
    /// The observation o_t alone (every blob before format 3).
    Observation = 0,
    /// The observation and its difference to the previous step's, [o_t, o_t − o_{t−1}].
    ObservationDelta = 1,
}

impl InputKind {
    /// The kind's code in the blob.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The kind of a code; `None` for a code this build does not know.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Observation),
            1 => Some(Self::ObservationDelta),
            _ => None,
        }
    }

    /// Length of the state the encoder reads (the blob's `input_dim`).
    pub const fn state_len(self) -> usize {
        match self {
            Self::Observation => OBS_DIM,
            Self::ObservationDelta => 2 * OBS_DIM,
        }
    }

    /// Whether the state needs the previous observation.
    pub const fn uses_previous(self) -> bool {
        matches!(self, Self::ObservationDelta)
    }

    /// A short name: `observation`, `observation+delta`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Observation => "observation",
            Self::ObservationDelta => "observation+delta",
        }
    }
}

impl fmt::Display for InputKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

// One raw byte on the wire (postcard's u8), so `ModelBlob::parse` can read the code before the
// rest and name an unknown one.
impl Serialize for InputKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_u8(self.code())
    }
}

impl<'de> Deserialize<'de> for InputKind {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let code = u8::deserialize(deserializer)?;
        Self::from_code(code).ok_or_else(|| {
            serde::de::Error::invalid_value(
                serde::de::Unexpected::Unsigned(u64::from(code)),
                &"an input kind code (0 or 1)",
            )
        })
    }
}

/// The activation after a layer.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// No activation (the output layer).
    Identity,
    /// max(0, x); fused into the clamp in int8.
    Relu,
    /// x for x > 0, eˣ − 1 otherwise (AVRIL's choice); a lookup table in int8.
    Elu,
    /// tanh; a lookup table in int8.
    Tanh,
}

impl Activation {
    /// Whether the int8 form of this activation is a 256-entry lookup table.
    pub fn needs_lut(self) -> bool {
        matches!(self, Activation::Elu | Activation::Tanh)
    }
}

/// What the two outputs of the last layer mean.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputHead {
    /// Beta posterior: α = softplus(z₀) + ε, β = softplus(z₁) + ε; reward α / (α + β).
    Beta,
    /// Normal posterior (the N(0, 1) ablation): mean z₀, log-sd z₁; reward z₀.
    Normal,
}

/// Scale and zero point of an int8 tensor (unused, and written as (1, 0), for f32 blobs).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct QuantParams {
    /// Real value of one quantization step.
    pub scale: f32,
    /// The int8 value that stands for real 0.
    pub zero_point: i32,
}

/// Everything in the payload but the layers.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct ModelMeta<'a> {
    /// What the encoder reads (the payload's first byte).
    pub input_kind: InputKind,
    /// Identifies the trained model (reported in the status frame).
    pub model_id: u32,
    /// Length of the state the encoder takes: `input_kind.state_len()`.
    pub input_dim: u16,
    /// f32 or int8.
    pub numeric: Numeric,
    /// Beta or Normal posterior.
    pub head: OutputHead,
    /// Steps averaged by the alarm window (3 in the paper, Eq. 6).
    pub window_len: u8,
    /// Alarm when the window average falls below this.
    pub alarm_threshold: f32,
    /// Per-input mean subtracted before the network (f32 LE × input_dim, over the whole state).
    #[serde(borrow, with = "serde_bytes")]
    pub norm_mean: &'a [u8],
    /// Per-input standard deviation divided out (f32 LE × input_dim, each ≥ [`NORM_STD_FLOOR`]).
    #[serde(borrow, with = "serde_bytes")]
    pub norm_std: &'a [u8],
    /// Quantization of the normalised input (int8 blobs).
    pub input_quant: QuantParams,
    /// Real value of one unit of the last layer's int32 accumulator, per output (integer
    /// blobs: `s_in · s_w[c]`; ones for f32).
    pub output_scale: [f32; OUTPUT_DIM],
    /// Number of [`LayerRecord`]s that follow.
    pub layer_count: u8,
}

/// One fully connected layer as stored. Which byte fields are used depends on [`Numeric`]:
///
/// | field        | f32             | int8                         |
/// |--------------|-----------------|------------------------------|
/// | `weights_padding` | 0–3 zero bytes | 0–3 zero bytes: `weights` starts on a 4-byte boundary of the blob |
/// | `weights`    | f32 × out × in  | [`crate::int8_weights`]: `8 · ⌈out/2⌉ · ⌈in/4⌉` bytes |
/// | `bias`       | f32 × out       | i32 × out, input zero point folded in: `b − zp_in · Σ_i w[o, i]` |
/// | `multiplier` | empty           | i32 × out (Q31, > 0); empty in the last layer |
/// | `shift`      | empty           | i8 × out; empty in the last layer |
/// | `lut`        | empty           | 256 × i8 for Elu/Tanh, else empty |
///
/// int16x8 blobs store the same tables as 513 × i16, and their weights row-major (i8 × out × in,
/// the plain bias: their inputs have no zero point). The last layer of an integer blob has
/// the identity activation and output zero point 0 (its accumulators are the output). Zero
/// points chain: an integer layer's `input_zero_point` is the code the stage before it
/// produces for real 0 (the input quantization's zero point for the first layer; the previous
/// layer's output zero point, through its table if it has one, for the others).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct LayerRecord<'a> {
    /// Inputs of the layer.
    pub in_dim: u16,
    /// Outputs of the layer.
    pub out_dim: u16,
    /// Activation applied to the outputs.
    pub activation: Activation,
    /// Zero point of the layer's int8 input.
    pub input_zero_point: i32,
    /// Zero point of the requantized output, before a lookup-table activation.
    pub output_zero_point: i32,
    /// Zero bytes that put `weights` on a 4-byte boundary of the blob ([`ModelBlob::emit`]
    /// writes them; a view built in memory may leave it empty).
    #[serde(borrow, with = "serde_bytes")]
    pub weights_padding: &'a [u8],
    /// Weight matrix: row-major by output channel (f32, int16x8); int8 in the layout of
    /// [`crate::int8_weights`].
    #[serde(borrow, with = "serde_bytes")]
    pub weights: &'a [u8],
    /// Bias per output channel.
    #[serde(borrow, with = "serde_bytes")]
    pub bias: &'a [u8],
    /// Requantization mantissa per output channel.
    #[serde(borrow, with = "serde_bytes")]
    pub multiplier: &'a [u8],
    /// Requantization shift per output channel.
    #[serde(borrow, with = "serde_bytes")]
    pub shift: &'a [u8],
    /// int8 activation table indexed by `input + 128`.
    #[serde(borrow, with = "serde_bytes")]
    pub lut: &'a [u8],
}

/// A validated model: header checked, CRC matched, every length consistent with its dimensions.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelBlob<'a> {
    /// The model's scalar parameters and normalisation.
    pub meta: ModelMeta<'a>,
    /// The layers, input first.
    pub layers: heapless::Vec<LayerRecord<'a>, MAX_LAYERS>,
}

/// Why a blob was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadError {
    /// The bytes end before the header or the declared payload does.
    Truncated { needed: usize, available: usize },
    /// The blob does not start with [`MAGIC`].
    BadMagic { found: [u8; 4] },
    /// A format version this build does not read.
    UnsupportedVersion { found: u16, supported: u16 },
    /// An [`InputKind`] code this build does not know.
    UnknownInputKind { code: u8 },
    /// The payload's CRC-32 differs from the header's.
    CrcMismatch { expected: u32, computed: u32 },
    /// The payload is not a valid postcard encoding of the model (CRC matched: a writer bug).
    Malformed { what: &'static str },
    /// Bytes left over after the last layer.
    TrailingBytes { count: usize },
    /// A dimension beyond what this build reserves memory for.
    CapacityExceeded {
        what: &'static str,
        value: usize,
        max: usize,
    },
    /// A length that does not agree with the dimensions.
    DimensionMismatch {
        what: &'static str,
        layer: Option<u8>,
        expected: usize,
        found: usize,
    },
    /// A structural rule broken (no layers, a window of 0, an asymmetric int16 zero point, …).
    InvalidParameter { what: &'static str },
    /// A NaN or infinite f32 (weight, bias, normaliser, threshold or scale): the model would
    /// compute NaN, and a NaN reward compares as "not below the threshold".
    NonFinite {
        /// The field, e.g. "weight", "normalisation std", "output scale".
        field: &'static str,
        /// The layer, for a layer's field.
        layer: Option<u8>,
        /// The element within the field (None for a scalar).
        index: Option<usize>,
    },
    /// A finite number outside the domain the kernels rely on: a normalisation std below
    /// [`NORM_STD_FLOOR`], a scale that is not a positive normal f32, a requantization
    /// multiplier that is not positive, a shift out of range.
    OutOfDomain {
        /// The field, e.g. "requantization multiplier".
        field: &'static str,
        /// The layer, for a layer's field.
        layer: Option<u8>,
        /// The element within the field (None for a scalar).
        index: Option<usize>,
        /// What the value must be, e.g. "> 0".
        domain: &'static str,
    },
    /// Integer zero points that do not chain: `layer`'s input zero point (`found`) differs from
    /// the code the stage before it produces for real 0 (`expected`): the input quantization's
    /// zero point for layer 0, else the previous layer's output zero point, passed through its
    /// activation table when it has one (ELU and tanh map 0 to 0).
    ZeroPointMismatch {
        layer: u8,
        expected: i32,
        found: i32,
    },
}

/// Writes "layer L: " for a layer's field.
fn layer_prefix(f: &mut fmt::Formatter<'_>, layer: Option<u8>) -> fmt::Result {
    match layer {
        Some(l) => write!(f, "layer {l}: "),
        None => Ok(()),
    }
}

/// Writes the field's name and, for an element of an array, its index.
fn field_name(f: &mut fmt::Formatter<'_>, field: &str, index: Option<usize>) -> fmt::Result {
    match index {
        Some(i) => write!(f, "{field} [{i}]"),
        None => write!(f, "{field}"),
    }
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LoadError::Truncated { needed, available } => {
                write!(f, "blob truncated: needs {needed} bytes, has {available}")
            }
            LoadError::BadMagic { found } => {
                write!(
                    f,
                    "not a detector blob: magic {found:02x?}, expected \"AVRD\""
                )
            }
            LoadError::UnsupportedVersion { found, supported } => {
                write!(
                    f,
                    "blob format version {found} is not supported (this build reads {supported})"
                )?;
                if found == 3 {
                    f.write_str(
                        "; format 3 stored int8 weights row-major: `host-trainer upgrade-blob` re-lays it",
                    )?;
                }
                Ok(())
            }
            LoadError::CrcMismatch { expected, computed } => {
                write!(
                    f,
                    "blob corrupt: CRC-32 {computed:#010x} does not match header {expected:#010x}"
                )
            }
            LoadError::UnknownInputKind { code } => write!(
                f,
                "blob input kind code {code} is unknown (this build reads 0 = observation, \
                 1 = observation+delta)"
            ),
            LoadError::Malformed { what } => write!(f, "blob payload malformed: {what}"),
            LoadError::TrailingBytes { count } => {
                write!(f, "blob payload has {count} unexpected trailing bytes")
            }
            LoadError::CapacityExceeded { what, value, max } => {
                write!(f, "{what} is {value}, this build supports at most {max}")
            }
            LoadError::DimensionMismatch {
                what,
                layer: Some(l),
                expected,
                found,
            } => {
                write!(f, "layer {l}: {what} is {found}, expected {expected}")
            }
            LoadError::DimensionMismatch {
                what,
                layer: None,
                expected,
                found,
            } => {
                write!(f, "{what} is {found}, expected {expected}")
            }
            LoadError::InvalidParameter { what } => write!(f, "invalid parameter: {what}"),
            LoadError::NonFinite {
                field,
                layer,
                index,
            } => {
                layer_prefix(f, layer)?;
                field_name(f, field, index)?;
                write!(f, " is not finite")
            }
            LoadError::OutOfDomain {
                field,
                layer,
                index,
                domain,
            } => {
                layer_prefix(f, layer)?;
                field_name(f, field, index)?;
                write!(f, " must be {domain}")
            }
            LoadError::ZeroPointMismatch {
                layer,
                expected,
                found,
            } => write!(
                f,
                "layer {layer}: input zero point is {found}, the stage before it produces {expected} for 0"
            ),
        }
    }
}

/// Why a blob could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmitError {
    /// The output buffer is too small.
    BufferTooSmall,
    /// The model itself is inconsistent (the same checks as loading).
    Invalid(LoadError),
}

impl fmt::Display for EmitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EmitError::BufferTooSmall => write!(f, "output buffer too small for the blob"),
            EmitError::Invalid(e) => write!(f, "model is not a valid blob: {e}"),
        }
    }
}

impl<'a> ModelBlob<'a> {
    /// Parses and validates a blob. Never panics, whatever the bytes.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, LoadError> {
        let header = BlobHeader::new_checked(bytes)?;
        if header.magic() != MAGIC {
            return Err(LoadError::BadMagic {
                found: header.magic(),
            });
        }
        if header.version() != FORMAT_VERSION {
            return Err(LoadError::UnsupportedVersion {
                found: header.version(),
                supported: FORMAT_VERSION,
            });
        }
        if header.reserved() != 0 {
            return Err(LoadError::InvalidParameter {
                what: "reserved header field is not 0",
            });
        }
        let payload_len = header.payload_len() as usize;
        let needed = HEADER_LEN.saturating_add(payload_len);
        let payload = bytes.get(HEADER_LEN..needed).ok_or(LoadError::Truncated {
            needed,
            available: bytes.len(),
        })?;
        let computed = crc32(payload);
        if computed != header.crc() {
            return Err(LoadError::CrcMismatch {
                expected: header.crc(),
                computed,
            });
        }
        // The input kind is the payload's first byte: name an unknown one before parsing on.
        if let Some(&code) = payload.first() {
            if InputKind::from_code(code).is_none() {
                return Err(LoadError::UnknownInputKind { code });
            }
        }
        let (meta, mut rest): (ModelMeta<'a>, &'a [u8]) = postcard::take_from_bytes(payload)
            .map_err(|_| LoadError::Malformed {
                what: "model header",
            })?;
        let count = usize::from(meta.layer_count);
        if count > MAX_LAYERS {
            return Err(LoadError::CapacityExceeded {
                what: "layer count",
                value: count,
                max: MAX_LAYERS,
            });
        }
        let mut layers = heapless::Vec::new();
        for _ in 0..count {
            let (layer, tail): (LayerRecord<'a>, &'a [u8]) = postcard::take_from_bytes(rest)
                .map_err(|_| LoadError::Malformed {
                    what: "layer record",
                })?;
            // Cannot fail: count ≤ MAX_LAYERS was checked above.
            layers
                .push(layer)
                .map_err(|_| LoadError::CapacityExceeded {
                    what: "layer count",
                    value: count,
                    max: MAX_LAYERS,
                })?;
            rest = tail;
        }
        if !rest.is_empty() {
            return Err(LoadError::TrailingBytes { count: rest.len() });
        }
        // The weights are sub-slices of `bytes`: their offset is their address difference.
        let base = bytes.as_ptr() as usize;
        if layers.iter().any(|l| {
            !(l.weights.as_ptr() as usize)
                .wrapping_sub(base)
                .is_multiple_of(4)
        }) {
            return Err(LoadError::InvalidParameter {
                what: "layer weights do not start on a 4-byte boundary of the blob",
            });
        }
        let blob = ModelBlob { meta, layers };
        blob.validate()?;
        Ok(blob)
    }

    /// Checks every dimension, byte length and parameter domain.
    ///
    /// Beyond the shapes, every f32 the model computes with must be finite (weights, biases,
    /// normalisers, threshold, scales), a normalisation std at least [`NORM_STD_FLOOR`], and in
    /// an integer blob every scale a positive normal f32, every requantization multiplier
    /// positive with its shift in `[-31, 30]`, and the zero points chained from the input
    /// through every layer ([`LoadError::ZeroPointMismatch`]). `input_dim` must be the state
    /// length of the blob's [`InputKind`]. A blob that breaks one would
    /// not crash the kernels, it would score wrongly: NaN rewards, flipped signs, shifted
    /// activations.
    pub fn validate(&self) -> Result<(), LoadError> {
        let m = &self.meta;
        let input_dim = usize::from(m.input_dim);
        if input_dim == 0 {
            return Err(LoadError::InvalidParameter {
                what: "input dimension is 0",
            });
        }
        if input_dim > MAX_INPUT_DIM {
            return Err(LoadError::CapacityExceeded {
                what: "input dimension",
                value: input_dim,
                max: MAX_INPUT_DIM,
            });
        }
        check_len(
            match m.input_kind {
                InputKind::Observation => "input dimension (input kind observation)",
                InputKind::ObservationDelta => "input dimension (input kind observation+delta)",
            },
            None,
            m.input_kind.state_len(),
            input_dim,
        )?;
        if usize::from(m.window_len) > MAX_WINDOW {
            return Err(LoadError::CapacityExceeded {
                what: "window length",
                value: usize::from(m.window_len),
                max: MAX_WINDOW,
            });
        }
        if m.window_len == 0 {
            return Err(LoadError::InvalidParameter {
                what: "window length is 0",
            });
        }
        check_finite_scalar("alarm threshold", m.alarm_threshold)?;
        if m.layer_count == 0 || self.layers.is_empty() {
            return Err(LoadError::InvalidParameter {
                what: "model has no layers",
            });
        }
        if usize::from(m.layer_count) != self.layers.len() {
            return Err(LoadError::DimensionMismatch {
                what: "layer count",
                layer: None,
                expected: usize::from(m.layer_count),
                found: self.layers.len(),
            });
        }
        check_len(
            "normalisation mean bytes",
            None,
            4 * input_dim,
            m.norm_mean.len(),
        )?;
        check_len(
            "normalisation std bytes",
            None,
            4 * input_dim,
            m.norm_std.len(),
        )?;
        check_finite("normalisation mean", None, m.norm_mean)?;
        check_finite("normalisation std", None, m.norm_std)?;
        if let Some(i) = f32s(m.norm_std).position(|s| s < NORM_STD_FLOOR) {
            return Err(LoadError::OutOfDomain {
                field: "normalisation std",
                layer: None,
                index: Some(i),
                domain: "≥ 1e-6",
            });
        }
        // f32 blobs do not use the scales (written as ones), but a NaN is never a valid value.
        check_finite_scalar("input scale", m.input_quant.scale)?;
        if let Some(i) = m.output_scale.iter().position(|s| !s.is_finite()) {
            return Err(LoadError::NonFinite {
                field: "output scale",
                layer: None,
                index: Some(i),
            });
        }
        if m.numeric != Numeric::F32 {
            let q = m.input_quant;
            check_scale("input scale", None, q.scale)?;
            for (i, s) in m.output_scale.iter().enumerate() {
                check_scale("output scale", Some(i), *s)?;
            }
            if !(-128..=127).contains(&q.zero_point) {
                return Err(LoadError::InvalidParameter {
                    what: "zero point outside int8",
                });
            }
            if m.numeric == Numeric::Int16x8 && q.zero_point != 0 {
                return Err(LoadError::InvalidParameter {
                    what: "int16 activations are symmetric: zero points must be 0",
                });
            }
        }
        let last = self.layers.len().saturating_sub(1);
        let mut expected_in = input_dim;
        // The integer code that stands for real 0 at the current layer's input.
        let mut zero_code = m.input_quant.zero_point;
        for (i, l) in self.layers.iter().enumerate() {
            let li = Some(i as u8);
            let (din, dout) = (usize::from(l.in_dim), usize::from(l.out_dim));
            if dout > MAX_LAYER_WIDTH {
                return Err(LoadError::CapacityExceeded {
                    what: "layer width",
                    value: dout,
                    max: MAX_LAYER_WIDTH,
                });
            }
            if dout == 0 {
                return Err(LoadError::InvalidParameter {
                    what: "layer with no outputs",
                });
            }
            check_len("input dimension", li, expected_in, din)?;
            expected_in = dout;
            if l.weights_padding.len() > 3 || l.weights_padding.iter().any(|b| *b != 0) {
                return Err(LoadError::InvalidParameter {
                    what: "weights padding is not 0 to 3 zero bytes",
                });
            }
            // The last integer layer keeps its accumulators: nothing to requantize.
            let requantized = if i == last { 0 } else { dout };
            let linear = l.activation == Activation::Identity && l.output_zero_point == 0;
            if m.numeric != Numeric::F32 && i == last && !linear {
                return Err(LoadError::InvalidParameter {
                    what: "the last integer layer must be linear with output zero point 0",
                });
            }
            match m.numeric {
                Numeric::F32 => {
                    check_len("weight bytes", li, 4 * din * dout, l.weights.len())?;
                    check_len("bias bytes", li, 4 * dout, l.bias.len())?;
                    check_len("multiplier bytes", li, 0, l.multiplier.len())?;
                    check_len("shift bytes", li, 0, l.shift.len())?;
                    check_len("lookup table bytes", li, 0, l.lut.len())?;
                    check_finite("weight", li, l.weights)?;
                    check_finite("bias", li, l.bias)?;
                    continue;
                }
                Numeric::Int16x8 => {
                    check_len("weight bytes", li, din * dout, l.weights.len())?;
                    check_len("bias bytes", li, 4 * dout, l.bias.len())?;
                    check_len("multiplier bytes", li, 4 * requantized, l.multiplier.len())?;
                    check_len("shift bytes", li, requantized, l.shift.len())?;
                    let lut = if l.activation.needs_lut() {
                        2 * LUT16_LEN
                    } else {
                        0
                    };
                    check_len("lookup table bytes", li, lut, l.lut.len())?;
                    if l.input_zero_point != 0 || l.output_zero_point != 0 {
                        return Err(LoadError::InvalidParameter {
                            what: "int16 activations are symmetric: zero points must be 0",
                        });
                    }
                }
                Numeric::Int8 => {
                    check_len(
                        "weight bytes",
                        li,
                        crate::int8_weights::packed_len(din, dout),
                        l.weights.len(),
                    )?;
                    check_len("bias bytes", li, 4 * dout, l.bias.len())?;
                    check_len("multiplier bytes", li, 4 * requantized, l.multiplier.len())?;
                    check_len("shift bytes", li, requantized, l.shift.len())?;
                    let lut = if l.activation.needs_lut() { LUT_LEN } else { 0 };
                    check_len("lookup table bytes", li, lut, l.lut.len())?;
                    for zp in [l.input_zero_point, l.output_zero_point] {
                        if !(-128..=127).contains(&zp) {
                            return Err(LoadError::InvalidParameter {
                                what: "zero point outside int8",
                            });
                        }
                    }
                }
            }
            check_requantization(li, l)?;
            if l.input_zero_point != zero_code {
                return Err(LoadError::ZeroPointMismatch {
                    layer: i as u8,
                    expected: zero_code,
                    found: l.input_zero_point,
                });
            }
            zero_code = output_zero_code(m.numeric, l);
        }
        check_len("output dimension", None, OUTPUT_DIM, expected_in)?;
        Ok(())
    }

    /// Writes the blob into `buf`, returning its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        self.validate().map_err(EmitError::Invalid)?;
        self.emit_unvalidated(buf)
    }

    /// Writes the blob without validating it, weights padding included: what tests and the
    /// fuzz campaign use to craft invalid blobs that still have the format's layout.
    pub fn emit_unvalidated(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        if buf.len() < HEADER_LEN {
            return Err(EmitError::BufferTooSmall);
        }
        let (head, body) = buf.split_at_mut(HEADER_LEN);
        let mut used = postcard::to_slice(&self.meta, body)
            .map_err(|_| EmitError::BufferTooSmall)?
            .len();
        for layer in &self.layers {
            // Where the weights would start with no padding: after the header, the fields
            // before them, the padding's one-byte length and the weights' own length.
            let fields = (
                layer.in_dim,
                layer.out_dim,
                layer.activation,
                layer.input_zero_point,
                layer.output_zero_point,
            );
            let before = postcard::to_slice(&fields, &mut [0u8; 32])
                .map_err(|_| EmitError::BufferTooSmall)?
                .len();
            let start = HEADER_LEN + used + before + 1 + varint_len(layer.weights.len());
            let record = LayerRecord {
                weights_padding: &[0; 3][..(4 - start % 4) % 4],
                ..*layer
            };
            let tail = body.get_mut(used..).ok_or(EmitError::BufferTooSmall)?;
            used += postcard::to_slice(&record, tail)
                .map_err(|_| EmitError::BufferTooSmall)?
                .len();
        }
        let payload_len = u32::try_from(used).map_err(|_| EmitError::BufferTooSmall)?;
        let crc = crc32(&body[..used]);
        BlobHeader::new_unchecked(head).set_fields(FORMAT_VERSION, payload_len, crc);
        Ok(HEADER_LEN + used)
    }

    /// An upper bound of the emitted size, to size the buffer for [`ModelBlob::emit`].
    pub fn max_emitted_len(&self) -> usize {
        // Each byte field costs at most 5 varint bytes of length; scalars at most 10 bytes each.
        let meta = 64 + self.meta.norm_mean.len() + self.meta.norm_std.len();
        let layers: usize = self
            .layers
            .iter()
            .map(|l| {
                64 + 3
                    + l.weights.len()
                    + l.bias.len()
                    + l.multiplier.len()
                    + l.shift.len()
                    + l.lut.len()
            })
            .sum();
        HEADER_LEN + meta + layers
    }

    /// Multiply-accumulates of one inference.
    pub fn mac_count(&self) -> usize {
        self.layers
            .iter()
            .map(|l| usize::from(l.in_dim) * usize::from(l.out_dim))
            .sum()
    }
}

/// Bytes of postcard's varint encoding of a length.
fn varint_len(n: usize) -> usize {
    let mut len = 1;
    let mut rest = n >> 7;
    while rest > 0 {
        len += 1;
        rest >>= 7;
    }
    len
}

fn check_len(
    what: &'static str,
    layer: Option<u8>,
    expected: usize,
    found: usize,
) -> Result<(), LoadError> {
    if expected == found {
        Ok(())
    } else {
        Err(LoadError::DimensionMismatch {
            what,
            layer,
            expected,
            found,
        })
    }
}

/// The little-endian f32 values of a byte field (lengths are checked before).
fn f32s(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .as_chunks::<4>()
        .0
        .iter()
        .map(|c| f32::from_le_bytes(*c))
}

/// Refuses a NaN or infinite element of an f32 byte field.
fn check_finite(field: &'static str, layer: Option<u8>, bytes: &[u8]) -> Result<(), LoadError> {
    match f32s(bytes).position(|v| !v.is_finite()) {
        Some(i) => Err(LoadError::NonFinite {
            field,
            layer,
            index: Some(i),
        }),
        None => Ok(()),
    }
}

/// Refuses a NaN or infinite scalar.
fn check_finite_scalar(field: &'static str, value: f32) -> Result<(), LoadError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LoadError::NonFinite {
            field,
            layer: None,
            index: None,
        })
    }
}

/// Refuses an integer blob's scale unless it is a positive normal f32 (a subnormal scale is
/// a writer bug: no calibrated range is 1e-38 wide).
fn check_scale(field: &'static str, index: Option<usize>, value: f32) -> Result<(), LoadError> {
    if !value.is_finite() {
        return Err(LoadError::NonFinite {
            field,
            layer: None,
            index,
        });
    }
    if !(value.is_normal() && value > 0.0) {
        return Err(LoadError::OutOfDomain {
            field,
            layer: None,
            index,
            domain: "a normal f32 > 0",
        });
    }
    Ok(())
}

/// Refuses a requantization multiplier ≤ 0 (a negative one flips the sign of every output of
/// its channel, 0 silences it; calibration yields Q31 mantissas in [2³⁰, 2³¹)) and a shift
/// outside [-31, 30] (the range [`crate::quant::multiply_by_quantized_multiplier`] takes).
fn check_requantization(layer: Option<u8>, l: &LayerRecord<'_>) -> Result<(), LoadError> {
    let (multipliers, _) = l.multiplier.as_chunks::<4>();
    if let Some(i) = multipliers.iter().position(|b| i32::from_le_bytes(*b) <= 0) {
        return Err(LoadError::OutOfDomain {
            field: "requantization multiplier",
            layer,
            index: Some(i),
            domain: "> 0",
        });
    }
    if let Some(i) = l
        .shift
        .iter()
        .position(|s| !(-31..=30).contains(&(*s as i8)))
    {
        return Err(LoadError::OutOfDomain {
            field: "requantization shift",
            layer,
            index: Some(i),
            domain: "in [-31, 30]",
        });
    }
    Ok(())
}

/// The code a hidden integer layer hands the next one for real 0: its output zero point,
/// through its activation table when it has one (the kernels' own lookup). ELU and tanh map
/// 0 to 0, so a correct table maps the output zero point to the next input zero point.
fn output_zero_code(numeric: Numeric, l: &LayerRecord<'_>) -> i32 {
    match numeric {
        Numeric::Int8 if l.lut.len() == LUT_LEN => {
            usize::try_from(l.output_zero_point.saturating_add(128))
                .ok()
                .and_then(|i| l.lut.get(i))
                .map_or(l.output_zero_point, |q| i32::from(*q as i8))
        }
        Numeric::Int16x8 if l.lut.len() == 2 * LUT16_LEN => {
            i32::from(crate::quant::lut16_lookup(l.lut, 0))
        }
        _ => l.output_zero_point,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::owned::{random_inputs, FloatMlp, OwnedModel};
    use proptest::prelude::*;

    fn model(numeric: Numeric) -> OwnedModel {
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
    fn delta_model(numeric: Numeric) -> OwnedModel {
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
    fn craft(m: &OwnedModel) -> Vec<u8> {
        let view = m.view();
        let mut buf = vec![0u8; view.max_emitted_len() + 64];
        let n = view.emit_unvalidated(&mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    /// Replaces the payload and fixes length and CRC.
    fn reseal(payload: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; HEADER_LEN];
        BlobHeader::new_unchecked(&mut out[..]).set_fields(
            FORMAT_VERSION,
            payload.len() as u32,
            crc32(payload),
        );
        out.extend_from_slice(payload);
        out
    }

    #[test]
    fn round_trip_every_numeric() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            let m = model(numeric);
            let bytes = m.to_bytes().unwrap();
            let mut blob = ModelBlob::parse(&bytes).unwrap();
            // The view leaves the alignment padding to `emit`.
            for l in blob.layers.iter_mut() {
                l.weights_padding = &[];
            }
            assert_eq!(blob, m.view());
            assert_eq!(blob.meta.model_id, 0xA11CE);
            assert_eq!(blob.meta.window_len, 3);
            assert_eq!(blob.mac_count(), 19 * 64 + 64 * 64 + 64 * 2);
        }
    }

    #[test]
    fn int8_blob_fits_8_kib() {
        let bytes = model(Numeric::Int8).to_bytes().unwrap();
        std::println!("int8 19-64-64-2 blob: {} bytes", bytes.len());
        assert!(bytes.len() <= 8 * 1024, "{} bytes", bytes.len());
    }

    #[test]
    fn int16x8_blob_adds_only_its_tables() {
        let (q8, q16) = (
            model(Numeric::Int8).to_bytes().unwrap(),
            model(Numeric::Int16x8).to_bytes().unwrap(),
        );
        std::println!("int16x8 19-64-64-2 blob: {} bytes", q16.len());
        // Two ELU tables of 513 i16 instead of 256 i8, and a few varint bytes.
        let tables = 2 * (2 * LUT16_LEN - LUT_LEN);
        assert!(
            q16.len() <= q8.len() + tables + 16,
            "{} vs {}",
            q16.len(),
            q8.len()
        );
    }

    #[test]
    fn int16x8_rules() {
        let good = model(Numeric::Int16x8);
        let refuse = |m: &OwnedModel, what: &str| {
            let err = ModelBlob::parse(&craft(m)).unwrap_err();
            assert!(std::format!("{err}").contains(what), "{err}");
        };
        let mut m = good.clone();
        m.layers[0].input_zero_point = 3;
        refuse(&m, "symmetric");
        let mut m = good.clone();
        m.input_quant.zero_point = -1;
        refuse(&m, "symmetric");
        let mut m = good.clone();
        m.layers[1].lut.truncate(LUT_LEN);
        refuse(&m, "lookup table");
        let mut m = good;
        m.layers[1].shift[0] = 40;
        refuse(&m, "shift");
    }

    #[test]
    fn last_integer_layer_keeps_its_accumulators() {
        for numeric in [Numeric::Int8, Numeric::Int16x8] {
            let good = model(numeric);
            let last = good.layers.len() - 1;
            assert!(good.layers[last].multiplier.is_empty() && good.layers[last].shift.is_empty());
            let mut m = good.clone();
            m.layers[last].multiplier = std::vec![0; 8];
            assert!(matches!(
                ModelBlob::parse(&craft(&m)),
                Err(LoadError::DimensionMismatch {
                    what: "multiplier bytes",
                    ..
                })
            ));
            let mut m = good.clone();
            m.layers[last].activation = Activation::Relu;
            assert!(matches!(
                ModelBlob::parse(&craft(&m)),
                Err(LoadError::InvalidParameter { .. })
            ));
            let mut m = good;
            m.output_scale[1] = 0.0;
            assert!(matches!(
                ModelBlob::parse(&craft(&m)),
                Err(LoadError::OutOfDomain {
                    field: "output scale",
                    index: Some(1),
                    ..
                })
            ));
        }
    }

    #[test]
    fn header_golden_bytes() {
        let bytes = model(Numeric::F32).to_bytes().unwrap();
        assert_eq!(
            &bytes[0..8],
            &[b'A', b'V', b'R', b'D', 0x04, 0x00, 0x00, 0x00]
        );
        // The payload opens with the input kind code, then the model id (varint 0xA11CE).
        assert_eq!(
            &bytes[HEADER_LEN..HEADER_LEN + 4],
            &[0x00, 0xCE, 0xA3, 0x28]
        );
        let delta = delta_model(Numeric::F32).to_bytes().unwrap();
        assert_eq!(
            &delta[HEADER_LEN..HEADER_LEN + 4],
            &[0x01, 0xCE, 0xA3, 0x28]
        );
        let h = BlobHeader::new_checked(&bytes[..]).unwrap();
        assert_eq!(h.payload_len() as usize, bytes.len() - HEADER_LEN);
        assert_eq!(h.crc(), crc32(&bytes[HEADER_LEN..]));
        // CRC-32/ISO-HDLC check value.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn truncated() {
        let bytes = model(Numeric::Int8).to_bytes().unwrap();
        assert_eq!(
            ModelBlob::parse(&bytes[..10]),
            Err(LoadError::Truncated {
                needed: 16,
                available: 10
            })
        );
        let cut = bytes.len() - 1;
        assert_eq!(
            ModelBlob::parse(&bytes[..cut]),
            Err(LoadError::Truncated {
                needed: bytes.len(),
                available: cut
            })
        );
    }

    #[test]
    fn bad_magic_and_version() {
        let mut bytes = model(Numeric::F32).to_bytes().unwrap();
        bytes[0] = b'X';
        assert!(matches!(
            ModelBlob::parse(&bytes),
            Err(LoadError::BadMagic {
                found: [b'X', b'V', b'R', b'D']
            })
        ));
        bytes[0] = b'A';
        bytes[4] = 1;
        assert_eq!(
            ModelBlob::parse(&bytes),
            Err(LoadError::UnsupportedVersion {
                found: 1,
                supported: 4
            })
        );
    }

    #[test]
    fn format_3_blob_is_refused_by_version_naming_the_upgrade() {
        // The header of a format-3 blob (row-major int8 weights): magic, version 3, reserved,
        // an empty payload and its CRC (0). Refused by version before the payload is read.
        let v3 = [
            b'A', b'V', b'R', b'D', 0x03, 0x00, 0x00, 0x00, 0, 0, 0, 0, 0, 0, 0, 0,
        ];
        let err = ModelBlob::parse(&v3).unwrap_err();
        assert_eq!(
            err,
            LoadError::UnsupportedVersion {
                found: 3,
                supported: 4
            }
        );
        assert_eq!(
            std::format!("{err}"),
            "blob format version 3 is not supported (this build reads 4); format 3 stored int8 \
             weights row-major: `host-trainer upgrade-blob` re-lays it"
        );
    }

    #[test]
    fn every_layers_weights_start_on_a_word_of_the_blob() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            for m in [model(numeric), delta_model(numeric)] {
                let bytes = m.to_bytes().unwrap();
                let blob = ModelBlob::parse(&bytes).unwrap();
                for l in &blob.layers {
                    let at = l.weights.as_ptr() as usize - bytes.as_ptr() as usize;
                    assert_eq!(at % 4, 0, "{numeric:?}");
                    assert!(l.weights_padding.len() <= 3);
                }
            }
        }
        // A padding byte that is not zero, or four of them, is refused.
        let m = model(Numeric::Int8);
        let mut view = m.view();
        view.layers[0].weights_padding = &[0, 1];
        assert!(matches!(
            view.validate(),
            Err(LoadError::InvalidParameter { what }) if what.contains("padding")
        ));
        view.layers[0].weights_padding = &[0; 4];
        assert!(view.validate().is_err());
        // Weights off a word boundary (the padding dropped and the payload resealed), in the
        // first of these blobs with a padded layer.
        let all = [Numeric::Int8, Numeric::F32, Numeric::Int16x8]
            .into_iter()
            .flat_map(|n| [model(n), delta_model(n)])
            .map(|m| m.to_bytes().unwrap());
        let padded = |bytes: &Vec<u8>| {
            let blob = ModelBlob::parse(bytes).unwrap();
            blob.layers.iter().any(|l| !l.weights_padding.is_empty())
        };
        let bytes = all
            .into_iter()
            .find(padded)
            .expect("a blob with a padded layer");
        let blob = ModelBlob::parse(&bytes).unwrap();
        let l = blob
            .layers
            .iter()
            .find(|l| !l.weights_padding.is_empty())
            .unwrap();
        let k = l.weights_padding.len();
        let at = l.weights.as_ptr() as usize - bytes.as_ptr() as usize;
        // The padding is the k bytes before the weights' length varint, preceded by its own
        // length byte k.
        let pad_len_at = at - varint_len(l.weights.len()) - k - 1;
        assert_eq!(bytes[pad_len_at], k as u8);
        let mut shifted = bytes[HEADER_LEN..pad_len_at].to_vec();
        shifted.push(0);
        shifted.extend_from_slice(&bytes[pad_len_at + 1 + k..]);
        assert_eq!(
            ModelBlob::parse(&reseal(&shifted)),
            Err(LoadError::InvalidParameter {
                what: "layer weights do not start on a 4-byte boundary of the blob"
            })
        );
    }

    #[test]
    fn format_2_blob_is_refused_by_version() {
        // A format-2 blob: the same payload without the input kind byte, version 2.
        let v3 = model(Numeric::Int8).to_bytes().unwrap();
        let payload = &v3[HEADER_LEN + 1..];
        let mut v2 = std::vec![b'A', b'V', b'R', b'D', 0x02, 0x00, 0x00, 0x00];
        v2.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        v2.extend_from_slice(&crc32(payload).to_le_bytes());
        v2.extend_from_slice(payload);
        let err = ModelBlob::parse(&v2).unwrap_err();
        assert_eq!(
            err,
            LoadError::UnsupportedVersion {
                found: 2,
                supported: 4
            }
        );
        assert_eq!(
            std::format!("{err}"),
            "blob format version 2 is not supported (this build reads 4)"
        );
        // Even the smallest format-2 header is refused by version, before the payload.
        let header = [b'A', b'V', b'R', b'D', 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(matches!(
            ModelBlob::parse(&header),
            Err(LoadError::UnsupportedVersion { found: 2, .. })
        ));
    }

    #[test]
    fn unknown_input_kind_is_refused_naming_it() {
        let bytes = model(Numeric::F32).to_bytes().unwrap();
        for code in [2u8, 0x7F, 0x80, 0xFF] {
            let mut payload = bytes[HEADER_LEN..].to_vec();
            payload[0] = code;
            let err = ModelBlob::parse(&reseal(&payload)).unwrap_err();
            assert_eq!(err, LoadError::UnknownInputKind { code });
            assert!(
                std::format!("{err}").starts_with(&std::format!("blob input kind code {code} ")),
                "{err}"
            );
        }
        // The serde path refuses it too (for callers that deserialise the meta themselves).
        let mut payload = bytes[HEADER_LEN..].to_vec();
        payload[0] = 2;
        assert!(postcard::take_from_bytes::<ModelMeta<'_>>(&payload).is_err());
        for kind in [InputKind::Observation, InputKind::ObservationDelta] {
            assert_eq!(InputKind::from_code(kind.code()), Some(kind));
        }
        assert_eq!(InputKind::from_code(2), None);
    }

    #[test]
    fn input_dim_must_be_the_kinds_state_length() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            let delta = delta_model(numeric);
            let bytes = delta.to_bytes().unwrap();
            let blob = ModelBlob::parse(&bytes).unwrap();
            assert_eq!(
                (blob.meta.input_kind, blob.meta.input_dim),
                (InputKind::ObservationDelta, 38)
            );
            assert_eq!(blob.mac_count(), 38 * 64 + 64 * 64 + 64 * 2);
            // A 38-input model that says it reads the observation alone…
            let wrong = delta.clone().with_input_kind(InputKind::Observation);
            let err = ModelBlob::parse(&craft(&wrong)).unwrap_err();
            assert_eq!(
                err,
                LoadError::DimensionMismatch {
                    what: "input dimension (input kind observation)",
                    layer: None,
                    expected: 19,
                    found: 38
                }
            );
            assert!(matches!(wrong.to_bytes(), Err(EmitError::Invalid(e)) if e == err));
            // … and a 19-input one that says it reads the difference too.
            let wrong = model(numeric).with_input_kind(InputKind::ObservationDelta);
            assert_eq!(
                ModelBlob::parse(&craft(&wrong)),
                Err(LoadError::DimensionMismatch {
                    what: "input dimension (input kind observation+delta)",
                    layer: None,
                    expected: 38,
                    found: 19
                })
            );
        }
    }

    #[test]
    fn delta_blob_sizes() {
        let (f, q8, q16) = (
            delta_model(Numeric::F32).to_bytes().unwrap(),
            delta_model(Numeric::Int8).to_bytes().unwrap(),
            delta_model(Numeric::Int16x8).to_bytes().unwrap(),
        );
        std::println!(
            "38-64-64-2 blobs: f32 {}, int8 {}, int16x8 {} bytes",
            f.len(),
            q8.len(),
            q16.len()
        );
        // 19 more inputs: 19 × 64 weights (4 bytes each in f32; in int8 20 × 64, the inputs
        // padded to whole quads) and 19 × 2 normalisers, up to 3 padding bytes per layer.
        let (q8_19, f_19) = (
            model(Numeric::Int8).to_bytes().unwrap().len(),
            model(Numeric::F32).to_bytes().unwrap().len(),
        );
        assert!(q8.len() <= q8_19 + 20 * 64 + 19 * 8 + 8 + 9, "{}", q8.len());
        assert!(
            f.len() <= f_19 + 19 * 64 * 4 + 19 * 8 + 8 + 9,
            "{}",
            f.len()
        );
        assert!(q8.len() <= 9 * 1024, "{}", q8.len());
    }

    #[test]
    fn crc_mismatch() {
        let mut bytes = model(Numeric::Int8).to_bytes().unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x40;
        assert!(matches!(
            ModelBlob::parse(&bytes),
            Err(LoadError::CrcMismatch { .. })
        ));
    }

    #[test]
    fn malformed_and_trailing() {
        assert_eq!(
            ModelBlob::parse(&reseal(&[0x00, 0xFF, 0xFF])),
            Err(LoadError::Malformed {
                what: "model header"
            })
        );
        assert_eq!(
            ModelBlob::parse(&reseal(&[])),
            Err(LoadError::Malformed {
                what: "model header"
            })
        );
        let bytes = model(Numeric::F32).to_bytes().unwrap();
        let mut payload = bytes[HEADER_LEN..].to_vec();
        payload.extend_from_slice(&[1, 2, 3]);
        assert_eq!(
            ModelBlob::parse(&reseal(&payload)),
            Err(LoadError::TrailingBytes { count: 3 })
        );
        // Cut inside the last layer: the layer record no longer parses.
        let short = &bytes[HEADER_LEN..bytes.len() - 10];
        assert_eq!(
            ModelBlob::parse(&reseal(short)),
            Err(LoadError::Malformed {
                what: "layer record"
            })
        );
    }

    #[test]
    fn capacity_exceeded() {
        let mut m = model(Numeric::F32);
        m.layers.push(m.layers[2].clone());
        m.layers.push(m.layers[2].clone());
        let view_count = m.layers.len();
        let mut bytes = craft(&m);
        // `view` stops at MAX_LAYERS; declare all five in the header to hit the count check.
        assert_eq!(view_count, 5);
        let count_pos = {
            let (meta, _): (ModelMeta<'_>, _) =
                postcard::take_from_bytes(&bytes[HEADER_LEN..]).unwrap();
            let mut tmp = [0u8; 512];
            postcard::to_slice(&meta, &mut tmp).unwrap().len() + HEADER_LEN - 1
        };
        bytes[count_pos] = 5;
        let bytes = reseal(&bytes[HEADER_LEN..]);
        assert_eq!(
            ModelBlob::parse(&bytes),
            Err(LoadError::CapacityExceeded {
                what: "layer count",
                value: 5,
                max: MAX_LAYERS
            })
        );

        let wide = OwnedModel::from_f32(
            &FloatMlp::random(19, &[129], Activation::Relu, 1),
            1,
            OutputHead::Beta,
        );
        assert_eq!(
            ModelBlob::parse(&craft(&wide)),
            Err(LoadError::CapacityExceeded {
                what: "layer width",
                value: 129,
                max: MAX_LAYER_WIDTH
            })
        );
        let big_in = OwnedModel::from_f32(
            &FloatMlp::random(MAX_INPUT_DIM + 1, &[8], Activation::Relu, 1),
            1,
            OutputHead::Beta,
        )
        .with_input_kind(InputKind::ObservationDelta);
        assert_eq!(
            ModelBlob::parse(&craft(&big_in)),
            Err(LoadError::CapacityExceeded {
                what: "input dimension",
                value: MAX_INPUT_DIM + 1,
                max: MAX_INPUT_DIM
            })
        );
        let long_window = model(Numeric::F32).with_alarm(9, 0.5);
        assert_eq!(
            ModelBlob::parse(&craft(&long_window)),
            Err(LoadError::CapacityExceeded {
                what: "window length",
                value: 9,
                max: MAX_WINDOW
            })
        );
    }

    #[test]
    fn dimension_mismatch() {
        let mut m = model(Numeric::Int8);
        m.layers[1].weights.pop();
        assert_eq!(
            ModelBlob::parse(&craft(&m)),
            Err(LoadError::DimensionMismatch {
                what: "weight bytes",
                layer: Some(1),
                expected: 4096,
                found: 4095
            })
        );
        let mut m = model(Numeric::F32);
        m.layers[1].in_dim = 63;
        assert!(matches!(
            ModelBlob::parse(&craft(&m)),
            Err(LoadError::DimensionMismatch {
                what: "input dimension",
                layer: Some(1),
                expected: 64,
                found: 63
            })
        ));
        let three = OwnedModel::from_f32(
            &FloatMlp::random(19, &[8], Activation::Relu, 1),
            1,
            OutputHead::Beta,
        );
        let mut three = three;
        three.layers.pop();
        assert_eq!(
            ModelBlob::parse(&craft(&three)),
            Err(LoadError::DimensionMismatch {
                what: "output dimension",
                layer: None,
                expected: 2,
                found: 8
            })
        );
        let mut m = model(Numeric::Int8);
        m.layers[0].lut.clear();
        assert!(matches!(
            ModelBlob::parse(&craft(&m)),
            Err(LoadError::DimensionMismatch {
                what: "lookup table bytes",
                ..
            })
        ));
    }

    #[test]
    fn invalid_parameters() {
        let mut m = model(Numeric::F32);
        m.norm_std[3] = 0.0;
        let fixed = OwnedModel::from_f32(
            &FloatMlp {
                norm_std: m.norm_std.clone(),
                ..FloatMlp::random(19, &[64, 64], Activation::Elu, 42)
            },
            1,
            OutputHead::Beta,
        );
        assert!(matches!(
            ModelBlob::parse(&craft(&fixed)),
            Err(LoadError::OutOfDomain {
                field: "normalisation std",
                index: Some(3),
                ..
            })
        ));
        let nan = model(Numeric::F32).with_alarm(3, f32::NAN);
        assert_eq!(
            ModelBlob::parse(&craft(&nan)),
            Err(LoadError::NonFinite {
                field: "alarm threshold",
                layer: None,
                index: None
            })
        );
        let zero = model(Numeric::F32).with_alarm(0, 0.5);
        assert_eq!(
            ModelBlob::parse(&craft(&zero)),
            Err(LoadError::InvalidParameter {
                what: "window length is 0"
            })
        );
        let mut q = model(Numeric::Int8);
        q.input_quant.scale = -1.0;
        assert!(matches!(
            ModelBlob::parse(&craft(&q)),
            Err(LoadError::OutOfDomain {
                field: "input scale",
                ..
            })
        ));
        let mut q = model(Numeric::Int8);
        q.layers[0].shift[0] = 40;
        assert!(matches!(
            ModelBlob::parse(&craft(&q)),
            Err(LoadError::OutOfDomain {
                field: "requantization shift",
                layer: Some(0),
                index: Some(0),
                ..
            })
        ));
        // And emit refuses what parse would refuse.
        assert!(matches!(nan.to_bytes(), Err(EmitError::Invalid(_))));
    }

    /// The bytes of a blob shipped in `models/detector/`.
    fn shipped(name: &str) -> Vec<u8> {
        let path = std::format!("{}/../models/detector/{name}", env!("CARGO_MANIFEST_DIR"));
        std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// A shipped blob and a freshly built one of the same scheme: the corruptions below run
    /// on both.
    fn sources(numeric: Numeric) -> [Vec<u8>; 2] {
        let name = match numeric {
            Numeric::F32 => "door_f32.blob",
            Numeric::Int8 => "door_int8.blob",
            Numeric::Int16x8 => "door_int16x8.blob",
        };
        [shipped(name), model(numeric).to_bytes().unwrap()]
    }

    /// Serialises an edited blob view, unvalidated, with a correct header and CRC.
    fn seal(blob: &ModelBlob<'_>) -> Vec<u8> {
        let mut buf = vec![0u8; blob.max_emitted_len()];
        let n = blob.emit_unvalidated(&mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    /// A copy of `bytes` with element `i` (4 bytes wide) replaced.
    fn with_word(bytes: &[u8], i: usize, word: [u8; 4]) -> Vec<u8> {
        let mut out = bytes.to_vec();
        out[4 * i..4 * i + 4].copy_from_slice(&word);
        out
    }

    fn i32_at(bytes: &[u8], i: usize) -> i32 {
        crate::kernels::i32_at(bytes, i)
    }

    #[test]
    fn shipped_blobs_pass_validation() {
        let dir = std::format!("{}/../models/detector", env!("CARGO_MANIFEST_DIR"));
        let mut names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.ends_with(".blob"))
            .collect();
        names.sort();
        assert!(names.len() >= 6, "{names:?}");
        for name in &names {
            let bytes = shipped(name);
            let parsed = ModelBlob::parse(&bytes).map(|_| ());
            assert_eq!(parsed, Ok(()), "{name}");
        }
    }

    #[test]
    fn f32_blob_refuses_non_finite_values_naming_the_field() {
        for bytes in sources(Numeric::F32) {
            let good = ModelBlob::parse(&bytes).unwrap();
            let nan = f32::NAN.to_le_bytes();
            let refused = |blob: &ModelBlob<'_>| ModelBlob::parse(&seal(blob)).unwrap_err();
            let non_finite = |field, layer, index| LoadError::NonFinite {
                field,
                layer,
                index,
            };

            let w = with_word(good.layers[1].weights, 17, nan);
            let mut b = good.clone();
            b.layers[1].weights = &w;
            assert_eq!(refused(&b), non_finite("weight", Some(1), Some(17)));

            let bias = with_word(good.layers[2].bias, 1, f32::INFINITY.to_le_bytes());
            let mut b = good.clone();
            b.layers[2].bias = &bias;
            assert_eq!(refused(&b), non_finite("bias", Some(2), Some(1)));

            let mean = with_word(good.meta.norm_mean, 4, f32::NEG_INFINITY.to_le_bytes());
            let mut b = good.clone();
            b.meta.norm_mean = &mean;
            assert_eq!(refused(&b), non_finite("normalisation mean", None, Some(4)));

            let std_nan = with_word(good.meta.norm_std, 3, nan);
            let mut b = good.clone();
            b.meta.norm_std = &std_nan;
            assert_eq!(refused(&b), non_finite("normalisation std", None, Some(3)));

            let mut b = good.clone();
            b.meta.alarm_threshold = f32::INFINITY;
            assert_eq!(refused(&b), non_finite("alarm threshold", None, None));

            let mut b = good.clone();
            b.meta.output_scale[0] = f32::NAN;
            assert_eq!(refused(&b), non_finite("output scale", None, Some(0)));

            let mut b = good.clone();
            b.meta.input_quant.scale = f32::NAN;
            assert_eq!(refused(&b), non_finite("input scale", None, None));
        }
    }

    #[test]
    fn norm_std_below_the_floor_is_refused_in_every_scheme() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            for bytes in sources(numeric) {
                let good = ModelBlob::parse(&bytes).unwrap();
                // A subnormal passes `> 0`; 5e-7 is normal but below the floor.
                for tiny in [1e-40f32, 5e-7, 0.0, -1.0] {
                    let std_tiny = with_word(good.meta.norm_std, 11, tiny.to_le_bytes());
                    let mut b = good.clone();
                    b.meta.norm_std = &std_tiny;
                    assert_eq!(
                        ModelBlob::parse(&seal(&b)),
                        Err(LoadError::OutOfDomain {
                            field: "normalisation std",
                            layer: None,
                            index: Some(11),
                            domain: "≥ 1e-6"
                        }),
                        "{numeric:?} std {tiny}"
                    );
                }
                let at_floor = with_word(good.meta.norm_std, 11, NORM_STD_FLOOR.to_le_bytes());
                let mut b = good.clone();
                b.meta.norm_std = &at_floor;
                assert!(ModelBlob::parse(&seal(&b)).is_ok());
            }
        }
    }

    #[test]
    fn int8_blob_refuses_bad_scales_multipliers_and_unchained_zero_points() {
        for bytes in sources(Numeric::Int8) {
            let good = ModelBlob::parse(&bytes).unwrap();
            let refused = |blob: &ModelBlob<'_>| ModelBlob::parse(&seal(blob)).unwrap_err();
            let domain = |field, layer, index, domain| LoadError::OutOfDomain {
                field,
                layer,
                index,
                domain,
            };
            let scale = "a normal f32 > 0";

            let mut b = good.clone();
            b.meta.input_quant.scale = f32::INFINITY;
            assert_eq!(
                refused(&b),
                LoadError::NonFinite {
                    field: "input scale",
                    layer: None,
                    index: None
                }
            );
            let mut b = good.clone();
            b.meta.input_quant.scale = 1e-40; // subnormal
            assert_eq!(refused(&b), domain("input scale", None, None, scale));
            let mut b = good.clone();
            b.meta.output_scale[1] = f32::NAN;
            assert_eq!(
                refused(&b),
                LoadError::NonFinite {
                    field: "output scale",
                    layer: None,
                    index: Some(1)
                }
            );
            let mut b = good.clone();
            b.meta.output_scale[0] = -1e-4;
            assert_eq!(refused(&b), domain("output scale", None, Some(0), scale));

            // Multipliers: negative (sign flip) and zero (dead channel).
            let m0 = i32_at(good.layers[0].multiplier, 5);
            let neg = with_word(good.layers[0].multiplier, 5, (-m0).to_le_bytes());
            let mut b = good.clone();
            b.layers[0].multiplier = &neg;
            let multiplier = "requantization multiplier";
            assert_eq!(refused(&b), domain(multiplier, Some(0), Some(5), "> 0"));
            let zero = with_word(good.layers[1].multiplier, 0, [0; 4]);
            let mut b = good.clone();
            b.layers[1].multiplier = &zero;
            assert_eq!(refused(&b), domain(multiplier, Some(1), Some(0), "> 0"));
            let mut shift = good.layers[1].shift.to_vec();
            shift[2] = 31;
            let mut b = good.clone();
            b.layers[1].shift = &shift;
            let shift_rule = domain("requantization shift", Some(1), Some(2), "in [-31, 30]");
            assert_eq!(refused(&b), shift_rule);

            // Zero points: each layer's input must be what the stage before produces for 0.
            let zp = |i: usize| good.layers[i].input_zero_point;
            let mut b = good.clone();
            b.layers[0].input_zero_point = good.meta.input_quant.zero_point + 1;
            assert_eq!(
                refused(&b),
                LoadError::ZeroPointMismatch {
                    layer: 0,
                    expected: good.meta.input_quant.zero_point,
                    found: good.meta.input_quant.zero_point + 1
                }
            );
            for layer in [1u8, 2] {
                let mut b = good.clone();
                let wrong = zp(layer.into()).wrapping_add(1);
                b.layers[usize::from(layer)].input_zero_point = wrong;
                assert_eq!(
                    refused(&b),
                    LoadError::ZeroPointMismatch {
                        layer,
                        expected: zp(layer.into()),
                        found: wrong
                    }
                );
            }
            // Through the table: layer 0's ELU table no longer maps its zero to layer 1's.
            let at = (good.layers[0].output_zero_point + 128) as usize;
            let mut lut = good.layers[0].lut.to_vec();
            lut[at] = (lut[at] as i8).wrapping_add(1) as u8;
            let mut b = good.clone();
            b.layers[0].lut = &lut;
            assert_eq!(
                refused(&b),
                LoadError::ZeroPointMismatch {
                    layer: 1,
                    expected: zp(1).wrapping_add(1),
                    found: zp(1)
                }
            );
        }
    }

    #[test]
    fn int16x8_blob_refuses_bad_scales_multipliers_and_tables() {
        for bytes in sources(Numeric::Int16x8) {
            let good = ModelBlob::parse(&bytes).unwrap();
            let refused = |blob: &ModelBlob<'_>| ModelBlob::parse(&seal(blob)).unwrap_err();

            let mut b = good.clone();
            b.meta.input_quant.scale = f32::NEG_INFINITY;
            assert_eq!(
                refused(&b),
                LoadError::NonFinite {
                    field: "input scale",
                    layer: None,
                    index: None
                }
            );
            let mut b = good.clone();
            b.meta.output_scale[1] = 1e-39; // subnormal
            assert_eq!(
                refused(&b),
                LoadError::OutOfDomain {
                    field: "output scale",
                    layer: None,
                    index: Some(1),
                    domain: "a normal f32 > 0"
                }
            );

            let m = i32_at(good.layers[1].multiplier, 3);
            let neg = with_word(good.layers[1].multiplier, 3, (-m).to_le_bytes());
            let mut b = good.clone();
            b.layers[1].multiplier = &neg;
            assert_eq!(
                refused(&b),
                LoadError::OutOfDomain {
                    field: "requantization multiplier",
                    layer: Some(1),
                    index: Some(3),
                    domain: "> 0"
                }
            );

            // Symmetric activations: real 0 is code 0 everywhere, so each table maps 0 to 0.
            let mut lut = good.layers[0].lut.to_vec();
            lut[2 * 256..2 * 256 + 2].copy_from_slice(&7i16.to_le_bytes());
            let mut b = good.clone();
            b.layers[0].lut = &lut;
            assert_eq!(
                refused(&b),
                LoadError::ZeroPointMismatch {
                    layer: 1,
                    expected: 7,
                    found: 0
                }
            );
        }
    }

    #[test]
    fn errors_display_their_cause() {
        let e = LoadError::DimensionMismatch {
            what: "weight bytes",
            layer: Some(1),
            expected: 4096,
            found: 4095,
        };
        assert_eq!(
            std::format!("{e}"),
            "layer 1: weight bytes is 4095, expected 4096"
        );
        let e = LoadError::CrcMismatch {
            expected: 1,
            computed: 2,
        };
        assert!(std::format!("{e}").contains("corrupt"));
        let e = LoadError::NonFinite {
            field: "weight",
            layer: Some(1),
            index: Some(17),
        };
        assert_eq!(std::format!("{e}"), "layer 1: weight [17] is not finite");
        let e = LoadError::NonFinite {
            field: "alarm threshold",
            layer: None,
            index: None,
        };
        assert_eq!(std::format!("{e}"), "alarm threshold is not finite");
        let e = LoadError::OutOfDomain {
            field: "normalisation std",
            layer: None,
            index: Some(3),
            domain: "≥ 1e-6",
        };
        assert_eq!(std::format!("{e}"), "normalisation std [3] must be ≥ 1e-6");
        let e = LoadError::ZeroPointMismatch {
            layer: 2,
            expected: -94,
            found: -93,
        };
        assert_eq!(
            std::format!("{e}"),
            "layer 2: input zero point is -93, the stage before it produces -94 for 0"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(10_000))]

        /// Arbitrary bytes, behind a valid header or not, never panic the loader.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600), seal in any::<bool>()) {
            let input = if seal { reseal(&bytes) } else { bytes };
            let _ = ModelBlob::parse(&input);
        }

        /// Single-byte corruption of a real blob is always caught (CRC) or harmless.
        #[test]
        fn corrupting_a_real_blob_is_refused(pos in 0usize..6000, bit in 0u8..8) {
            let bytes = model(Numeric::Int8).to_bytes().unwrap();
            let mut bad = bytes.clone();
            let pos = pos % bad.len();
            bad[pos] ^= 1 << bit;
            prop_assert!(ModelBlob::parse(&bad).is_err());
        }

        /// A resealed payload with random edits never panics (it may parse, but then it validated).
        #[test]
        fn resealed_edits_never_panic(pos in 0usize..6000, val in any::<u8>()) {
            let bytes = model(Numeric::F32).to_bytes().unwrap();
            let mut payload = bytes[HEADER_LEN..].to_vec();
            let pos = pos % payload.len();
            payload[pos] = val;
            if let Ok(blob) = ModelBlob::parse(&reseal(&payload)) {
                prop_assert!(blob.validate().is_ok());
                let enc = crate::encoder::RewardEncoder::new(blob);
                let _ = enc.infer(&[0.5; 19]);
            }
        }
    }
}
