//! Host-side models (feature `std`): an f32 MLP as the trainer holds it, its int8 quantization
//! (TFLite's scheme: per-channel symmetric weights, asymmetric activations calibrated on data),
//! its int16x8 quantization (the same weights, symmetric int16 activations), and heap-owned
//! blobs that serialise through [`ModelBlob::emit`](crate::blob::ModelBlob::emit); and
//! [`upgrade_format_3`], which re-lays a format-3 blob (row-major int8 weights, plain biases)
//! as format 4.
//!
//! The device never needs this module; the trainer and the tests do. One file each:
//!
//! | module | holds |
//! |---|---|
//! | `float` | [`FloatMlp`] and [`FloatLayer`], the f32 model as the trainer exports it, and its f32 forward pass for calibration |
//! | `inputs` | [`episode_states`] (an episode's encoder states, as the `Detector` builds them) and [`random_inputs`] (synthetic observations) |
//! | `model` | [`OwnedModel`] and [`OwnedLayer`], a blob's contents on the heap: the f32 blob, the blob view, serialisation |
//! | `quantize` | what int8 and int16x8 share: [`WeightScales`], [`QuantizeError`], the integer layer (int8 weights, int32 biases, requantization), the output layer |
//! | `int8` | [`OwnedModel::quantize_int8`]: asymmetric int8 activations, the ELU/tanh tables |
//! | `int16x8` | [`OwnedModel::quantize_int16x8`]: symmetric int16 activations with headroom, the interpolated tables |
//! | `upgrade` | [`upgrade_format_3`]: a format-3 blob re-laid as format 4 |

extern crate std;

#[cfg(target_endian = "big")]
compile_error!("owned models borrow f32 buffers as little-endian blob bytes");

mod float;
mod inputs;
mod int16x8;
mod int8;
mod model;
mod quantize;
mod upgrade;

pub use float::{FloatLayer, FloatMlp};
pub use inputs::{episode_states, random_inputs};
pub use model::{OwnedLayer, OwnedModel};
pub use quantize::{asymmetric_params, QuantizeError, WeightScales};
pub use upgrade::{upgrade_format_3, UpgradeError};

/// A test model whose reward is `obs[0]` exactly: one identity f32 layer, the Normal head,
/// window 3 and alarm below `threshold` (the detector's and the monitor's tests share it).
#[cfg(test)]
pub(crate) fn identity_reward_model(model_id: u32, threshold: f32) -> OwnedModel {
    use crate::blob::{Activation, OutputHead};
    let mut mlp = FloatMlp::random(19, &[], Activation::Identity, 0);
    mlp.norm_mean = vec![0.0; 19];
    mlp.norm_std = vec![1.0; 19];
    let l = &mut mlp.layers[0];
    l.weights = vec![0.0; 38];
    l.weights[0] = 1.0;
    l.bias = vec![0.0; 2];
    OwnedModel::from_f32(&mlp, model_id, OutputHead::Normal).with_alarm(3, threshold)
}
