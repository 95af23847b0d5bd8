//! A blob's contents on the heap ([`OwnedModel`], [`OwnedLayer`]): built from an f32 MLP as is
//! ([`OwnedModel::from_f32`]; the integer forms are in `int8` and `int16x8`), borrowed as a
//! [`ModelBlob`] and serialised through its `emit`.

extern crate std;

use std::vec;
use std::vec::Vec;

use super::FloatMlp;
use crate::blob::{
    Activation, EmitError, InputKind, LayerRecord, ModelBlob, ModelMeta, Numeric, OutputHead,
    QuantParams,
};
use crate::capacity::OUTPUT_DIM;

/// A blob's contents held on the heap; [`OwnedModel::view`] borrows it as a [`ModelBlob`].
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedModel {
    /// What the encoder reads ([`InputKind::Observation`] unless set by
    /// [`OwnedModel::with_input_kind`]); the MLP's input dimension must be its state length.
    pub input_kind: InputKind,
    /// Model id.
    pub model_id: u32,
    /// f32 or int8.
    pub numeric: Numeric,
    /// Beta or Normal.
    pub head: OutputHead,
    /// Alarm window length.
    pub window_len: u8,
    /// Alarm threshold on the window mean.
    pub alarm_threshold: f32,
    /// Normalisation mean.
    pub norm_mean: Vec<f32>,
    /// Normalisation std.
    pub norm_std: Vec<f32>,
    /// Input quantization (int8).
    pub input_quant: QuantParams,
    /// Real value of one unit of each output accumulator (integer blobs; ones for f32).
    pub output_scale: [f32; OUTPUT_DIM],
    /// Layers in stored form.
    pub layers: Vec<OwnedLayer>,
}

/// A layer in stored form (see [`LayerRecord`] for what each byte field holds).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedLayer {
    pub in_dim: u16,
    pub out_dim: u16,
    pub activation: Activation,
    pub input_zero_point: i32,
    pub output_zero_point: i32,
    pub weights: Vec<u8>,
    pub bias: Vec<u8>,
    pub multiplier: Vec<u8>,
    pub shift: Vec<u8>,
    pub lut: Vec<u8>,
}

fn le_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
pub(super) fn le_i32(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl OwnedModel {
    pub(super) fn new(
        model_id: u32,
        numeric: Numeric,
        head: OutputHead,
        mlp: &FloatMlp,
        layers: Vec<OwnedLayer>,
    ) -> Self {
        let unit = QuantParams {
            scale: 1.0,
            zero_point: 0,
        };
        Self {
            input_kind: InputKind::Observation,
            model_id,
            numeric,
            head,
            window_len: 3,
            alarm_threshold: 0.0,
            norm_mean: mlp.norm_mean.clone(),
            norm_std: mlp.norm_std.clone(),
            input_quant: unit,
            output_scale: [1.0; OUTPUT_DIM],
            layers,
        }
    }

    /// The f32 blob of an MLP.
    pub fn from_f32(mlp: &FloatMlp, model_id: u32, head: OutputHead) -> Self {
        let layers = mlp
            .layers
            .iter()
            .map(|l| OwnedLayer {
                in_dim: l.in_dim as u16,
                out_dim: l.out_dim as u16,
                activation: l.activation,
                input_zero_point: 0,
                output_zero_point: 0,
                weights: le_f32(&l.weights),
                bias: le_f32(&l.bias),
                multiplier: Vec::new(),
                shift: Vec::new(),
                lut: Vec::new(),
            })
            .collect();
        Self::new(model_id, Numeric::F32, head, mlp, layers)
    }

    /// Sets what the encoder reads (the default is [`InputKind::Observation`]). The MLP and
    /// its normalisation must take `kind.state_len()` inputs, and an integer model's
    /// calibration set must be states ([`episode_states`]), not bare observations.
    pub fn with_input_kind(mut self, kind: InputKind) -> Self {
        self.input_kind = kind;
        self
    }

    /// Sets the alarm window and threshold.
    pub fn with_alarm(mut self, window_len: u8, threshold: f32) -> Self {
        self.window_len = window_len;
        self.alarm_threshold = threshold;
        self
    }

    /// Borrows the model as a blob view.
    pub fn view(&self) -> ModelBlob<'_> {
        let meta = ModelMeta {
            input_kind: self.input_kind,
            model_id: self.model_id,
            input_dim: self.norm_mean.len() as u16,
            numeric: self.numeric,
            head: self.head,
            window_len: self.window_len,
            alarm_threshold: self.alarm_threshold,
            // The blob is little-endian, like every host this builds for (checked below).
            norm_mean: bytemuck::cast_slice(&self.norm_mean),
            norm_std: bytemuck::cast_slice(&self.norm_std),
            input_quant: self.input_quant,
            output_scale: self.output_scale,
            layer_count: self.layers.len().min(255) as u8,
        };
        let mut layers = heapless::Vec::new();
        for l in &self.layers {
            // Models with more layers than the device reserves fail `validate` in `emit`.
            if layers
                .push(LayerRecord {
                    in_dim: l.in_dim,
                    out_dim: l.out_dim,
                    activation: l.activation,
                    input_zero_point: l.input_zero_point,
                    output_zero_point: l.output_zero_point,
                    weights_padding: &[],
                    weights: &l.weights,
                    bias: &l.bias,
                    multiplier: &l.multiplier,
                    shift: &l.shift,
                    lut: &l.lut,
                })
                .is_err()
            {
                break;
            }
        }
        ModelBlob { meta, layers }
    }

    /// Serialises the blob.
    pub fn to_bytes(&self) -> Result<Vec<u8>, EmitError> {
        let view = self.view();
        let mut buf = vec![0u8; view.max_emitted_len()];
        let n = view.emit(&mut buf)?;
        buf.truncate(n);
        Ok(buf)
    }
}
