//! int8 quantization of an MLP (TFLite's scheme): asymmetric int8 activations calibrated on
//! normal data, int8 weights, ELU/tanh by 256-entry tables, ReLU fused into the clamp.

extern crate std;

use std::vec::Vec;

use super::float::pre_and_post;
use super::quantize::{integer_layer, min_max, output_layer};
use super::{asymmetric_params, FloatMlp, OwnedModel, QuantizeError, WeightScales};
use crate::blob::{Activation, Numeric, OutputHead, LUT_LEN};
use crate::encoder::activate_f32;
use crate::quant::quantize_i8;

impl OwnedModel {
    /// Quantizes an MLP to int8 with per-output-channel weight scales (TFLite's default),
    /// calibrating activation ranges on `calibration` (flattened raw encoder inputs of
    /// `mlp.input_dim()` values each, normal operation only: observations, or the states of
    /// [`episode_states`] for a delta model).
    pub fn quantize_int8(
        mlp: &FloatMlp,
        model_id: u32,
        head: OutputHead,
        calibration: &[f32],
    ) -> Result<Self, QuantizeError> {
        Self::quantize_int8_with(mlp, model_id, head, calibration, WeightScales::PerChannel)
    }

    /// [`OwnedModel::quantize_int8`] with a choice of weight-scale granularity.
    pub fn quantize_int8_with(
        mlp: &FloatMlp,
        model_id: u32,
        head: OutputHead,
        calibration: &[f32],
        scales: WeightScales,
    ) -> Result<Self, QuantizeError> {
        mlp.check_shape()?;
        let dim = mlp.input_dim().max(1);
        let mut xs: Vec<Vec<f32>> = calibration
            .chunks_exact(dim)
            .map(|o| mlp.normalise(o))
            .collect();
        let (lo, hi) = min_max(xs.iter().flatten().copied());
        let input_quant = asymmetric_params(lo, hi);
        let mut in_q = input_quant;
        let mut layers = Vec::with_capacity(mlp.layers.len());
        let Some((last, hidden)) = mlp.layers.split_last() else {
            return Ok(Self::new(model_id, Numeric::Int8, head, mlp, layers));
        };
        for (i, layer) in hidden.iter().enumerate() {
            let (pre, post) = pre_and_post(layer, &xs);
            let (plo, phi) = min_max(pre.iter().flatten().copied());
            let (alo, ahi) = min_max(post.iter().flatten().copied());
            // ReLU is fused: requantize straight to the post-activation range and clamp at its zero.
            let pre_q = if layer.activation == Activation::Relu {
                asymmetric_params(alo, ahi)
            } else {
                asymmetric_params(plo, phi)
            };
            let post_q = if layer.activation.needs_lut() {
                asymmetric_params(alo, ahi)
            } else {
                pre_q
            };
            let parts = integer_layer(layer, scales, in_q.scale, Some(pre_q.scale));
            let lut = if layer.activation.needs_lut() {
                (0..LUT_LEN)
                    .map(|i| {
                        let x = (i as i32 - 128 - pre_q.zero_point) as f32 * pre_q.scale;
                        quantize_i8(
                            activate_f32(layer.activation, x),
                            post_q.scale,
                            post_q.zero_point,
                        ) as u8
                    })
                    .collect()
            } else {
                Vec::new()
            };
            let parts = parts
                .in_int8_layout(layer, in_q.zero_point)
                .map_err(|error| QuantizeError::Layout { layer: i, error })?;
            layers.push(parts.stored(layer, (in_q.zero_point, pre_q.zero_point), lut));
            in_q = post_q;
            xs = post;
        }
        let (output, output_scale) =
            output_layer(last, scales, in_q, true).map_err(|error| QuantizeError::Layout {
                layer: hidden.len(),
                error,
            })?;
        layers.push(output);
        let mut m = Self::new(model_id, Numeric::Int8, head, mlp, layers);
        m.input_quant = input_quant;
        m.output_scale = output_scale;
        Ok(m)
    }
}
