//! The f32 model as the trainer exports it ([`FloatMlp`]: input normalisation and
//! [`FloatLayer`]s), its shape check, and the f32 forward pass that calibration runs on it.

extern crate std;

use std::vec;
use std::vec::Vec;

use super::inputs::SplitMix;
use super::QuantizeError;
use crate::blob::Activation;
use crate::encoder::activate_f32;

/// One f32 fully connected layer, weights row-major by output.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatLayer {
    /// Inputs.
    pub in_dim: usize,
    /// Outputs.
    pub out_dim: usize,
    /// `out_dim × in_dim` weights.
    pub weights: Vec<f32>,
    /// `out_dim` biases.
    pub bias: Vec<f32>,
    /// Activation after the layer.
    pub activation: Activation,
}

/// An f32 MLP with its input normalisation, as the trainer exports it.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatMlp {
    /// Subtracted from each input.
    pub norm_mean: Vec<f32>,
    /// Divides each centred input.
    pub norm_std: Vec<f32>,
    /// Layers, input first; the last has 2 outputs and no activation.
    pub layers: Vec<FloatLayer>,
}

impl FloatMlp {
    /// A He-initialised random MLP `input → hidden… → 2` (for tests and benchmarks).
    pub fn random(input_dim: usize, hidden: &[usize], activation: Activation, seed: u64) -> Self {
        let mut rng = SplitMix(seed);
        let mut dims = vec![input_dim];
        dims.extend_from_slice(hidden);
        dims.push(2);
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, d)| {
                let gain = libm::sqrtf(6.0 / d[0] as f32);
                FloatLayer {
                    in_dim: d[0],
                    out_dim: d[1],
                    weights: (0..d[0] * d[1]).map(|_| gain * rng.uniform()).collect(),
                    bias: (0..d[1]).map(|_| 0.1 * rng.uniform()).collect(),
                    activation: if i + 2 == dims.len() {
                        Activation::Identity
                    } else {
                        activation
                    },
                }
            })
            .collect();
        let norm_mean = (0..input_dim).map(|_| 0.2 * rng.uniform()).collect();
        let norm_std = (0..input_dim).map(|_| 1.0 + 0.5 * rng.uniform()).collect();
        Self {
            norm_mean,
            norm_std,
            layers,
        }
    }

    /// Input dimension.
    pub fn input_dim(&self) -> usize {
        self.norm_mean.len()
    }

    pub(super) fn normalise(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .zip(&self.norm_mean)
            .zip(&self.norm_std)
            .map(|((o, m), s)| (o - m) / s)
            .collect()
    }

    /// Checks that the normalisation and every layer agree in size, as quantization needs
    /// (the fields are public, so nothing else guarantees it).
    pub fn check_shape(&self) -> Result<(), QuantizeError> {
        if self.norm_std.len() != self.norm_mean.len() {
            return Err(QuantizeError::Normalisation {
                mean: self.norm_mean.len(),
                std: self.norm_std.len(),
            });
        }
        let mut inputs = self.input_dim();
        for (i, l) in self.layers.iter().enumerate() {
            let shape = |what, expected, found| QuantizeError::Shape {
                layer: i,
                what,
                expected,
                found,
            };
            if l.in_dim != inputs {
                return Err(shape("inputs", inputs, l.in_dim));
            }
            if l.weights.len() != l.in_dim * l.out_dim {
                return Err(shape("weights", l.in_dim * l.out_dim, l.weights.len()));
            }
            if l.bias.len() != l.out_dim {
                return Err(shape("biases", l.out_dim, l.bias.len()));
            }
            inputs = l.out_dim;
        }
        Ok(())
    }
}

/// A layer's pre- and post-activation values on every calibration input.
pub(super) fn pre_and_post(layer: &FloatLayer, xs: &[Vec<f32>]) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    let pre: Vec<Vec<f32>> = xs.iter().map(|x| linear(layer, x)).collect();
    let post = pre
        .iter()
        .map(|p| {
            p.iter()
                .map(|v| activate_f32(layer.activation, *v))
                .collect()
        })
        .collect();
    (pre, post)
}

fn linear(layer: &FloatLayer, x: &[f32]) -> Vec<f32> {
    layer
        .weights
        .chunks_exact(layer.in_dim.max(1))
        .zip(&layer.bias)
        .map(|(row, b)| row.iter().zip(x).map(|(w, v)| w * v).sum::<f32>() + b)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::OutputHead;
    use crate::owned::{random_inputs, OwnedModel, WeightScales};

    #[test]
    fn a_malformed_mlp_is_refused_naming_the_layer() {
        let good = FloatMlp::random(19, &[8], Activation::Elu, 3);
        let calib = random_inputs(19, 16, 4);
        let mut short_bias = good.clone();
        short_bias.layers[1].bias.pop();
        let mut wrong_inputs = good.clone();
        wrong_inputs.layers[1].in_dim = 9;
        let mut short_std = good.clone();
        short_std.norm_std.pop();
        for (mlp, want) in [
            (&short_bias, "layer 1: 1 biases, expected 2"),
            (&wrong_inputs, "layer 1: 9 inputs, expected 8"),
            (
                &short_std,
                "the normalisation has 19 means but 18 standard deviations",
            ),
        ] {
            let int8 = OwnedModel::quantize_int8(mlp, 1, OutputHead::Beta, &calib);
            assert_eq!(
                int8.map(|_| ()).map_err(|e| e.to_string()),
                Err(want.into())
            );
            let int16 = OwnedModel::quantize_int16x8(
                mlp,
                1,
                OutputHead::Beta,
                &calib,
                WeightScales::PerChannel,
                1.0,
            );
            assert_eq!(
                int16.map(|_| ()).map_err(|e| e.to_string()),
                Err(want.into())
            );
        }
        assert!(OwnedModel::quantize_int8(&good, 1, OutputHead::Beta, &calib).is_ok());
    }
}
