//! The payload's records as postcard stores them: [`ModelMeta`] (everything but the layers), then
//! `layer_count` × [`LayerRecord`], with the enums and tables they hold. Byte fields borrow the
//! blob, so a blob in flash is never copied.

use serde::{Deserialize, Serialize};

use super::InputKind;
use crate::capacity::OUTPUT_DIM;

/// Smallest normalisation std a blob may hold. A std is a divisor: one below this (a
/// subnormal passes `> 0`) turns a sensor's quantization step into an input of millions and
/// an ordinary reading into infinity. The trainer replaces any std below it by 1.
pub const NORM_STD_FLOOR: f32 = 1e-6;
/// Entries of an int8 activation lookup table (one per int8 input value).
pub const LUT_LEN: usize = 256;
/// Entries of an int16 activation table: 512 segments over the int16 range plus the end
/// point, linearly interpolated (as TFLite's int16 tables).
pub const LUT16_LEN: usize = 513;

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
    /// Zero bytes that put `weights` on a 4-byte boundary of the blob
    /// ([`ModelBlob::emit`](super::ModelBlob::emit) writes them; a view built in memory may
    /// leave it empty).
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
