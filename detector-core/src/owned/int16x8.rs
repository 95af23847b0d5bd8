//! int16x8 quantization of an MLP (TFLite's 16x8 mode): the int8 weights, symmetric int16
//! activations with headroom above what calibration saw, ELU/tanh by 513-entry interpolated
//! tables.

extern crate std;

use std::vec::Vec;

use super::float::pre_and_post;
use super::quantize::{integer_layer, output_layer, symmetric16_scale};
use super::{FloatMlp, OwnedModel, QuantizeError, WeightScales};
use crate::blob::{Numeric, OutputHead, QuantParams, LUT16_LEN};
use crate::encoder::activate_f32;
use crate::quant::quantize_i16;

impl OwnedModel {
    /// Quantizes an MLP to int16 activations with int8 weights (TFLite's 16x8): symmetric
    /// activation scales covering `headroom` times the largest magnitude seen on `calibration`
    /// (normal operation only), int8 weights with `scales`, ELU/tanh by 513-entry interpolated
    /// tables. A fault detector is fed exactly the inputs calibration never saw; int16 has the
    /// bits to spare to represent them instead of saturating (headroom 16 keeps 11 bits for
    /// the normal range, against int8's 8).
    pub fn quantize_int16x8(
        mlp: &FloatMlp,
        model_id: u32,
        head: OutputHead,
        calibration: &[f32],
        scales: WeightScales,
        headroom: f32,
    ) -> Result<Self, QuantizeError> {
        mlp.check_shape()?;
        let headroom = if headroom.is_finite() && headroom >= 1.0 {
            headroom
        } else {
            1.0
        };
        let symmetric16_scale = |v: &mut dyn Iterator<Item = f32>| symmetric16_scale(v) * headroom;
        let dim = mlp.input_dim().max(1);
        let mut xs: Vec<Vec<f32>> = calibration
            .chunks_exact(dim)
            .map(|o| mlp.normalise(o))
            .collect();
        let input_scale = symmetric16_scale(&mut xs.iter().flatten().copied());
        let mut s_in = input_scale;
        let mut layers = Vec::with_capacity(mlp.layers.len());
        let Some((last, hidden)) = mlp.layers.split_last() else {
            return Ok(Self::new(model_id, Numeric::Int16x8, head, mlp, layers));
        };
        for layer in hidden {
            let (pre, post) = pre_and_post(layer, &xs);
            let s_post = symmetric16_scale(&mut post.iter().flatten().copied());
            // ReLU is fused into the clamp, so its output is requantized straight to s_post.
            let s_pre = if layer.activation.needs_lut() {
                symmetric16_scale(&mut pre.iter().flatten().copied())
            } else {
                s_post
            };
            let parts = integer_layer(layer, scales, s_in, Some(s_pre));
            let lut = if layer.activation.needs_lut() {
                (0..LUT16_LEN)
                    .flat_map(|k| {
                        let x = (128 * k as i32 - 32768) as f32 * s_pre;
                        quantize_i16(activate_f32(layer.activation, x), s_post).to_le_bytes()
                    })
                    .collect()
            } else {
                Vec::new()
            };
            layers.push(parts.stored(layer, (0, 0), lut));
            s_in = s_post;
            xs = post;
        }
        let symmetric = QuantParams {
            scale: s_in,
            zero_point: 0,
        };
        let (output, output_scale) =
            output_layer(last, scales, symmetric, false).map_err(|error| {
                QuantizeError::Layout {
                    layer: hidden.len(),
                    error,
                }
            })?;
        layers.push(output);
        let mut m = Self::new(model_id, Numeric::Int16x8, head, mlp, layers);
        m.input_quant = QuantParams {
            scale: input_scale,
            zero_point: 0,
        };
        m.output_scale = output_scale;
        Ok(m)
    }
}
