//! What the int8 and int16x8 quantizations share: the weight-scale choice ([`WeightScales`]),
//! why an MLP could not be quantized ([`QuantizeError`]), activation ranges, and one layer's
//! integer parts (int8 weights, int32 biases, the per-channel requantization) in stored form.

extern crate std;

use std::vec;
use std::vec::Vec;

use super::model::le_i32;
use super::{FloatLayer, OwnedLayer};
use crate::blob::QuantParams;
use crate::capacity::OUTPUT_DIM;
use crate::int8_weights::PackError;
use crate::quant::{quantize_multiplier, I16_MAX};

/// Why an MLP could not be quantized.
#[derive(Debug, Clone, PartialEq)]
pub enum QuantizeError {
    /// `norm_mean` and `norm_std` differ in length.
    Normalisation { mean: usize, std: usize },
    /// A layer's size disagrees with its neighbours or with its own dimensions.
    Shape {
        layer: usize,
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// A layer's int8 weights could not be laid out as the blob stores them.
    Layout { layer: usize, error: PackError },
}

impl std::fmt::Display for QuantizeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            QuantizeError::Normalisation { mean, std } => write!(
                f,
                "the normalisation has {mean} means but {std} standard deviations"
            ),
            QuantizeError::Shape {
                layer,
                what,
                expected,
                found,
            } => write!(f, "layer {layer}: {found} {what}, expected {expected}"),
            QuantizeError::Layout { layer, error } => write!(f, "layer {layer}: {error}"),
        }
    }
}

impl std::error::Error for QuantizeError {}

/// How int8 weight scales are shared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightScales {
    /// One scale per output channel (TFLite and CMSIS-NN's default for fully connected layers).
    PerChannel,
    /// One scale per layer (simpler, usually less accurate).
    PerTensor,
}

/// Asymmetric int8 parameters covering `[lo, hi]` (widened to contain 0, as TFLite does).
pub fn asymmetric_params(lo: f32, hi: f32) -> QuantParams {
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = if hi - lo > 1e-12 {
        (hi - lo) / 255.0
    } else {
        1.0 / 255.0
    };
    let zero_point = (libm::roundf(-128.0 - lo / scale) as i32).clamp(-128, 127);
    QuantParams { scale, zero_point }
}

pub(super) fn min_max(values: impl Iterator<Item = f32>) -> (f32, f32) {
    values.fold((0.0f32, 0.0f32), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

/// The stored form of an integer blob's last layer, whose accumulators are dequantized rather
/// than requantized (see [`crate::blob`]), and its output scales. `input` is the layer's input
/// quantization (zero point 0 for int16 activations); `int8` lays the weights out as an int8
/// blob stores them.
pub(super) fn output_layer(
    layer: &FloatLayer,
    scales: WeightScales,
    input: QuantParams,
    int8: bool,
) -> Result<(OwnedLayer, [f32; OUTPUT_DIM]), PackError> {
    let mut parts = integer_layer(layer, scales, input.scale, None);
    if int8 {
        parts = parts.in_int8_layout(layer, input.zero_point)?;
    }
    let mut output_scale = [1.0; OUTPUT_DIM];
    for (o, s) in output_scale.iter_mut().zip(&parts.accumulator_scales) {
        *o = *s as f32;
    }
    Ok((
        parts.stored(layer, (input.zero_point, 0), Vec::new()),
        output_scale,
    ))
}

/// The quantized parts of one layer.
pub(super) struct IntegerLayer {
    /// int8 weights as stored.
    weights: Vec<u8>,
    /// int32 biases at the accumulator scale.
    bias: Vec<i32>,
    /// Q31 requantization multipliers to the output scale (empty for an unrequantized layer).
    multiplier: Vec<i32>,
    /// Requantization shifts as stored (empty for an unrequantized layer).
    shift: Vec<u8>,
    /// Each channel's accumulator scale `s_in · s_w[c]`.
    accumulator_scales: Vec<f64>,
}

impl IntegerLayer {
    /// The layer as an int8 blob stores it: the input zero point folded into the bias and the
    /// weights in the layout of [`crate::int8_weights`].
    pub(super) fn in_int8_layout(
        mut self,
        layer: &FloatLayer,
        input_zero_point: i32,
    ) -> Result<Self, PackError> {
        let n = layer.in_dim.max(1);
        for (b, row) in self.bias.iter_mut().zip(self.weights.chunks_exact(n)) {
            *b = crate::int8_weights::folded_bias(*b, row, input_zero_point);
        }
        let mut packed = vec![0u8; crate::int8_weights::packed_len(layer.in_dim, layer.out_dim)];
        crate::int8_weights::pack(&self.weights, layer.in_dim, layer.out_dim, &mut packed)?;
        self.weights = packed;
        Ok(self)
    }

    /// The stored layer, with its (input, output) zero points and activation table.
    pub(super) fn stored(
        self,
        layer: &FloatLayer,
        zero_points: (i32, i32),
        lut: Vec<u8>,
    ) -> OwnedLayer {
        OwnedLayer {
            in_dim: layer.in_dim as u16,
            out_dim: layer.out_dim as u16,
            activation: layer.activation,
            input_zero_point: zero_points.0,
            output_zero_point: zero_points.1,
            weights: self.weights,
            bias: le_i32(&self.bias),
            multiplier: le_i32(&self.multiplier),
            shift: self.shift,
            lut,
        }
    }
}

/// A layer's int8 weights and int32 biases, with the per-channel requantization from the input
/// scale `s_in` to the output scale `s_out` (none without one).
pub(super) fn integer_layer(
    layer: &FloatLayer,
    scales: WeightScales,
    s_in: f32,
    s_out: Option<f32>,
) -> IntegerLayer {
    let mut weights = Vec::with_capacity(layer.weights.len());
    let mut bias = Vec::with_capacity(layer.out_dim);
    let mut mult = Vec::with_capacity(layer.out_dim);
    let mut shift = Vec::with_capacity(layer.out_dim);
    let mut accumulator_scales = Vec::with_capacity(layer.out_dim);
    let layer_max = layer.weights.iter().fold(0.0f32, |m, w| m.max(w.abs()));
    for (c, row) in layer.weights.chunks_exact(layer.in_dim.max(1)).enumerate() {
        let max_abs = match scales {
            WeightScales::PerChannel => row.iter().fold(0.0f32, |m, w| m.max(w.abs())),
            WeightScales::PerTensor => layer_max,
        };
        let s_w = if max_abs > 0.0 { max_abs / 127.0 } else { 1.0 };
        weights.extend(
            row.iter()
                .map(|w| (libm::roundf(w / s_w) as i32).clamp(-127, 127) as i8 as u8),
        );
        let s_acc = f64::from(s_in) * f64::from(s_w);
        let b =
            libm::round(f64::from(layer.bias[c]) / s_acc).clamp(i32::MIN as f64, i32::MAX as f64);
        bias.push(b as i32);
        accumulator_scales.push(s_acc);
        if let Some(s_out) = s_out {
            let (m, s) = quantize_multiplier(s_acc / f64::from(s_out));
            mult.push(m);
            shift.push(s.clamp(-31, 30) as i8 as u8);
        }
    }
    IntegerLayer {
        weights,
        bias,
        multiplier: mult,
        shift,
        accumulator_scales,
    }
}

/// The symmetric int16 scale covering `values` (max |v| maps to 32767).
pub(super) fn symmetric16_scale(values: &mut dyn Iterator<Item = f32>) -> f32 {
    let m = values.fold(0.0f32, |m, v| m.max(v.abs()));
    if m > 1e-12 {
        m / I16_MAX as f32
    } else {
        1.0 / I16_MAX as f32
    }
}
