//! Host-side models (feature `std`): an f32 MLP as the trainer holds it, its int8 quantization
//! (TFLite's scheme: per-channel symmetric weights, asymmetric activations calibrated on data),
//! its int16x8 quantization (the same weights, symmetric int16 activations), and heap-owned
//! blobs that serialise through [`ModelBlob::emit`]; and [`upgrade_format_3`], which re-lays a
//! format-3 blob (row-major int8 weights, plain biases) as format 4.
//!
//! The device never needs this module; the trainer and the tests do.

extern crate std;

#[cfg(target_endian = "big")]
compile_error!("owned models borrow f32 buffers as little-endian blob bytes");

use std::vec;
use std::vec::Vec;

use crate::blob::{
    Activation, BlobHeader, EmitError, InputKind, LayerRecord, LoadError, ModelBlob, ModelMeta,
    Numeric, OutputHead, QuantParams, HEADER_LEN, LUT16_LEN, LUT_LEN,
};
use crate::capacity::OUTPUT_DIM;
use crate::encoder::{activate_f32, EncoderInput};
use crate::int8_weights::PackError;
use crate::observation::Observation;
use crate::quant::{quantize_i16, quantize_i8, quantize_multiplier, I16_MAX};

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

/// A tiny deterministic generator (SplitMix64) for synthetic models and inputs.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [−1, 1).
    fn uniform(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// The encoder states of one episode's observations, flattened (`kind.state_len()` values per
/// step), exactly as [`crate::Detector`] builds them: step 0's difference is zero. For
/// calibration sets and host-side cross-checks of an [`InputKind::ObservationDelta`] model;
/// call it once per episode (the difference never spans two episodes).
pub fn episode_states(kind: InputKind, episode: &[Observation]) -> Vec<f32> {
    let mut out = Vec::with_capacity(episode.len() * kind.state_len());
    let (mut previous, mut before_previous) = (None, None);
    for o in episode {
        out.extend_from_slice(
            EncoderInput::from_history(kind, o, previous, before_previous).as_slice(),
        );
        before_previous = previous;
        previous = Some(o);
    }
    out
}

/// `count` synthetic observations of length `dim` (flattened), roughly unit scale.
pub fn random_inputs(dim: usize, count: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix(seed);
    (0..dim * count).map(|_| 1.5 * rng.uniform()).collect()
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

    fn normalise(&self, obs: &[f32]) -> Vec<f32> {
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
fn le_i32(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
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

impl OwnedModel {
    fn new(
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

/// The stored form of an integer blob's last layer, whose accumulators are dequantized rather
/// than requantized (see [`crate::blob`]), and its output scales. `input` is the layer's input
/// quantization (zero point 0 for int16 activations); `int8` lays the weights out as an int8
/// blob stores them.
fn output_layer(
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
struct IntegerLayer {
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
    fn in_int8_layout(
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
    fn stored(self, layer: &FloatLayer, zero_points: (i32, i32), lut: Vec<u8>) -> OwnedLayer {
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
fn integer_layer(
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
fn symmetric16_scale(values: &mut dyn Iterator<Item = f32>) -> f32 {
    let m = values.fold(0.0f32, |m, v| m.max(v.abs()));
    if m > 1e-12 {
        m / I16_MAX as f32
    } else {
        1.0 / I16_MAX as f32
    }
}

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

/// A layer's pre- and post-activation values on every calibration input.
/// A layer record of blob format 3: format 4's without the weights padding, int8 weights
/// row-major and the bias without the input zero point.
#[derive(serde::Deserialize, serde::Serialize)]
struct LayerRecordFormat3<'a> {
    in_dim: u16,
    out_dim: u16,
    activation: Activation,
    input_zero_point: i32,
    output_zero_point: i32,
    #[serde(borrow, with = "serde_bytes")]
    weights: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    bias: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    multiplier: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    shift: &'a [u8],
    #[serde(borrow, with = "serde_bytes")]
    lut: &'a [u8],
}

/// Why a blob could not be upgraded.
#[derive(Debug, Clone, PartialEq)]
pub enum UpgradeError {
    /// Not a blob, or its header or CRC is wrong (as [`ModelBlob::parse`] reports it).
    Header(LoadError),
    /// A version other than 3 (`FORMAT_VERSION` blobs need no upgrade).
    Version(u16),
    /// The payload does not decode as format 3.
    Malformed(&'static str),
    /// An int8 layer's weights cannot be laid out (a weight of −128, or a wrong length).
    Layout { layer: usize, error: PackError },
    /// The upgraded blob fails format 4's checks.
    Emit(EmitError),
}

impl std::fmt::Display for UpgradeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            UpgradeError::Header(e) => write!(f, "{e}"),
            UpgradeError::Version(v) => write!(f, "blob format version {v}, not 3"),
            UpgradeError::Malformed(what) => write!(f, "format-3 payload malformed: {what}"),
            UpgradeError::Layout { layer, error } => write!(f, "layer {layer}: {error}"),
            UpgradeError::Emit(e) => write!(f, "{e}"),
        }
    }
}

/// Re-lays a format-3 blob as format 4 ([`crate::blob`]): every int8 layer's weights in the
/// layout of [`crate::int8_weights`] and its bias with the input zero point folded in
/// ([`crate::int8_weights::folded_bias`]); everything else, f32 and int16x8 layers included,
/// byte for byte. Deterministic, and the encoder computes the same bits from either form: an
/// accumulator is `b + Σ w·(x − zp) = (b − zp·Σ w) + Σ w·x` modulo 2^32.
pub fn upgrade_format_3(bytes: &[u8]) -> Result<Vec<u8>, UpgradeError> {
    let header = BlobHeader::new_checked(bytes).map_err(UpgradeError::Header)?;
    if header.magic() != crate::blob::MAGIC {
        return Err(UpgradeError::Header(LoadError::BadMagic {
            found: header.magic(),
        }));
    }
    if header.version() != 3 {
        return Err(UpgradeError::Version(header.version()));
    }
    let end = HEADER_LEN.saturating_add(header.payload_len() as usize);
    let payload = bytes
        .get(HEADER_LEN..end)
        .ok_or(UpgradeError::Header(LoadError::Truncated {
            needed: end,
            available: bytes.len(),
        }))?;
    let computed = crate::blob::crc32(payload);
    if computed != header.crc() {
        return Err(UpgradeError::Header(LoadError::CrcMismatch {
            expected: header.crc(),
            computed,
        }));
    }
    let (meta, mut rest): (ModelMeta<'_>, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|_| UpgradeError::Malformed("model header"))?;
    let floats = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let mut layers = Vec::new();
    for index in 0..meta.layer_count {
        let (l, tail): (LayerRecordFormat3<'_>, &[u8]) =
            postcard::take_from_bytes(rest).map_err(|_| UpgradeError::Malformed("layer record"))?;
        rest = tail;
        let (n_in, n_out) = (usize::from(l.in_dim), usize::from(l.out_dim));
        let (mut weights, mut bias) = (l.weights.to_vec(), l.bias.to_vec());
        if meta.numeric == Numeric::Int8 {
            let layout = |error| UpgradeError::Layout {
                layer: usize::from(index),
                error,
            };
            weights = vec![0u8; crate::int8_weights::packed_len(n_in, n_out)];
            crate::int8_weights::pack(l.weights, n_in, n_out, &mut weights).map_err(layout)?;
            let rows = l.weights.chunks_exact(n_in.max(1));
            bias = l
                .bias
                .chunks_exact(4)
                .zip(rows)
                .flat_map(|(b, row)| {
                    let b = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                    crate::int8_weights::folded_bias(b, row, l.input_zero_point).to_le_bytes()
                })
                .collect();
        }
        layers.push(OwnedLayer {
            in_dim: l.in_dim,
            out_dim: l.out_dim,
            activation: l.activation,
            input_zero_point: l.input_zero_point,
            output_zero_point: l.output_zero_point,
            weights,
            bias,
            multiplier: l.multiplier.to_vec(),
            shift: l.shift.to_vec(),
            lut: l.lut.to_vec(),
        });
    }
    if !rest.is_empty() {
        return Err(UpgradeError::Malformed("bytes after the last layer"));
    }
    let model = OwnedModel {
        input_kind: meta.input_kind,
        model_id: meta.model_id,
        numeric: meta.numeric,
        head: meta.head,
        window_len: meta.window_len,
        alarm_threshold: meta.alarm_threshold,
        norm_mean: floats(meta.norm_mean),
        norm_std: floats(meta.norm_std),
        input_quant: meta.input_quant,
        output_scale: meta.output_scale,
        layers,
    };
    model.to_bytes().map_err(UpgradeError::Emit)
}

fn pre_and_post(layer: &FloatLayer, xs: &[Vec<f32>]) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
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

fn min_max(values: impl Iterator<Item = f32>) -> (f32, f32) {
    values.fold((0.0f32, 0.0f32), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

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

#[cfg(test)]
mod upgrade_tests {
    use super::*;
    use crate::int8_weights;

    /// The format-3 bytes of a model: int8 weights decoded back to row-major, biases unfolded.
    fn format_3_bytes(m: &OwnedModel) -> Vec<u8> {
        let view = m.view();
        let mut payload = vec![0u8; view.max_emitted_len()];
        let mut used = postcard::to_slice(&view.meta, &mut payload).unwrap().len();
        for l in &m.layers {
            let (n_in, n_out) = (usize::from(l.in_dim), usize::from(l.out_dim));
            let (mut weights, mut bias) = (l.weights.clone(), l.bias.clone());
            if m.numeric == Numeric::Int8 {
                weights = (0..n_out * n_in)
                    .map(|k| {
                        int8_weights::weight(&l.weights, n_in, n_out, k / n_in, k % n_in) as i8
                            as u8
                    })
                    .collect();
                bias = weights
                    .chunks(n_in)
                    .zip(l.bias.chunks(4))
                    .flat_map(|(row, b)| {
                        let sum: i32 = row.iter().map(|w| i32::from(*w as i8)).sum();
                        let b = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                        b.wrapping_add(l.input_zero_point.wrapping_mul(sum))
                            .to_le_bytes()
                    })
                    .collect();
            }
            let record = LayerRecordFormat3 {
                in_dim: l.in_dim,
                out_dim: l.out_dim,
                activation: l.activation,
                input_zero_point: l.input_zero_point,
                output_zero_point: l.output_zero_point,
                weights: &weights,
                bias: &bias,
                multiplier: &l.multiplier,
                shift: &l.shift,
                lut: &l.lut,
            };
            used += postcard::to_slice(&record, &mut payload[used..])
                .unwrap()
                .len();
        }
        payload.truncate(used);
        let mut out = vec![0u8; HEADER_LEN];
        BlobHeader::new_unchecked(&mut out[..]).set_fields(
            3,
            used as u32,
            crate::blob::crc32(&payload),
        );
        out.extend_from_slice(&payload);
        out
    }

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

    #[test]
    fn upgrading_format_3_gives_what_export_writes() {
        let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 42);
        let calib = random_inputs(19, 64, 1);
        let models = [
            OwnedModel::from_f32(&mlp, 7, OutputHead::Beta),
            OwnedModel::quantize_int8(&mlp, 7, OutputHead::Beta, &calib).unwrap(),
            OwnedModel::quantize_int8_with(
                &mlp,
                7,
                OutputHead::Beta,
                &calib,
                WeightScales::PerTensor,
            )
            .unwrap(),
            OwnedModel::quantize_int16x8(
                &mlp,
                7,
                OutputHead::Beta,
                &calib,
                WeightScales::PerChannel,
                4.0,
            )
            .unwrap(),
        ];
        for m in models {
            let v4 = m.to_bytes().unwrap();
            let v3 = format_3_bytes(&m);
            assert_eq!(upgrade_format_3(&v3).unwrap(), v4, "{:?}", m.numeric);
            assert_eq!(upgrade_format_3(&v4), Err(UpgradeError::Version(4)));
        }
        let mut bad = format_3_bytes(&OwnedModel::from_f32(&mlp, 7, OutputHead::Beta));
        let last = bad.len() - 1;
        bad[last] ^= 1;
        assert!(matches!(
            upgrade_format_3(&bad),
            Err(UpgradeError::Header(LoadError::CrcMismatch { .. }))
        ));
    }
}
