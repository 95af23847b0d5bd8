//! The reward encoder: normalised observation → MLP → posterior parameters → reward R_AVRIL.
//!
//! Two forward passes over the same blob layout, chosen by the blob's [`Numeric`]:
//! - **f32**: plain float MLP; `exp`, `expm1`, `tanh`, `log1p` from `libm` (a port of musl's
//!   correctly-rounded-or-close routines), so the device and the host trainer compute the same
//!   bits wherever both use `libm`; `micromath`'s approximations would be faster on an FPU-less
//!   core but differ from the training graph by ~1e-3, more than the 1e-5 we promise.
//! - **int8**: TFLite-style quantized layers ([`crate::kernels`]), ELU/tanh by 256-entry lookup
//!   tables; the last layer's two int32 accumulators are scaled to floats for the head (never
//!   saturated to int8: see [`crate::blob`]).
//! - **int16x8**: the same int8 weights with symmetric int16 activations, ELU/tanh by 513-entry
//!   interpolated tables: for encoders whose decisions ride on reward differences finer than
//!   int8 activations resolve.
//!
//! The encoder reads a state built from the observation, as the blob's [`InputKind`] says:
//! [`EncoderInput`] builds it ([`RewardEncoder::infer_observation`] does both), and
//! [`RewardEncoder::infer`] takes a state that is already built.
//!
//! Scratch activations live on the stack (`MAX_LAYER_WIDTH` × 4 bytes × 2 at most), never in the
//! encoder, so the encoder itself is a few pointers into the blob.

use core::fmt;

use crate::blob::{
    Activation, InputKind, LayerRecord, LoadError, ModelBlob, Numeric, OutputHead, LUT16_LEN,
};
use crate::capacity::{MAX_INPUT_DIM, MAX_LAYERS, MAX_LAYER_WIDTH};
use crate::kernels::{
    accumulate, accumulate_i8_on_target, f32_at, fully_connected_f32, fully_connected_i16x8,
    fully_connected_i8_fused_on_target, FusedRequant, Requant,
};
use crate::observation::{Observation, OBS_DIM};
use crate::quant::{lut16_lookup, quantize_i16, quantize_i8, I16_MAX};

/// Added to each Beta concentration so α/(α+β) stays defined when both softplus outputs vanish.
/// The trainer's graph uses the same constant.
pub const BETA_EPSILON: f32 = 1e-4;

/// The reward posterior for one observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posterior {
    /// Beta or Normal.
    pub head: OutputHead,
    /// (α, β) for Beta, (mean, log-sd) for Normal.
    pub params: [f32; 2],
    /// The posterior mean, R_AVRIL.
    pub reward: f32,
}

/// Why one inference was refused (the encoder's state is untouched).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InferenceError {
    /// The observation's (or state's) length differs from what the model takes.
    WrongInputLength { expected: usize, found: usize },
    /// A NaN or infinite input (a sensor fault, not a robot fault); the index is in the state.
    NonFiniteInput { index: usize },
}

impl fmt::Display for InferenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InferenceError::WrongInputLength { expected, found } => {
                write!(
                    f,
                    "observation has {found} values, the model takes {expected}"
                )
            }
            InferenceError::NonFiniteInput { index } => {
                write!(f, "observation value {index} is not finite")
            }
        }
    }
}

/// The state an encoder reads, built from one observation ([`InputKind`]); a fixed buffer of
/// [`MAX_INPUT_DIM`] values, `kind.state_len()` of them used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderInput {
    values: [f32; MAX_INPUT_DIM],
    len: usize,
}

impl EncoderInput {
    /// The state of `kind` for observation `o_t` after `previous` (o_{t−1}); `None` (an
    /// episode's first step, or the first complete step after a degraded one) gives a zero
    /// difference, o_{t−1} := o_t. The difference is `o_t[i] − o_{t−1}[i]` in f32 on the raw
    /// observation, exactly what the trainer computes.
    pub fn from_observation(
        kind: InputKind,
        observation: &Observation,
        previous: Option<&Observation>,
    ) -> Self {
        Self::from_history(kind, observation, previous, None)
    }

    /// [`EncoderInput::from_observation`] with o_{t−2} as well (`before_previous`), which
    /// [`InputKind::ObservationDelta2`] reads: its second difference
    /// `(o_t[i] − o_{t−1}[i]) − (o_{t−1}[i] − o_{t−2}[i])`, in f32 in that order as the
    /// trainer computes it, is zero unless both previous observations are known.
    pub fn from_history(
        kind: InputKind,
        observation: &Observation,
        previous: Option<&Observation>,
        before_previous: Option<&Observation>,
    ) -> Self {
        let mut values = [0.0f32; MAX_INPUT_DIM];
        let (head, rest) = values.split_at_mut(OBS_DIM);
        head.copy_from_slice(observation);
        if kind.uses_previous() {
            let (delta, rest) = rest.split_at_mut(OBS_DIM);
            let p = previous.unwrap_or(observation);
            for ((d, o), p) in delta.iter_mut().zip(observation).zip(p) {
                *d = o - p;
            }
            if let (true, Some(p), Some(pp)) = (kind.uses_two_previous(), previous, before_previous)
            {
                for (((d, o), p), pp) in rest.iter_mut().zip(observation).zip(p).zip(pp) {
                    *d = (o - p) - (p - pp);
                }
            }
        }
        Self {
            values,
            len: kind.state_len(),
        }
    }

    /// [`EncoderInput::from_observation`] for an observation as a slice; refused unless it
    /// holds [`OBS_DIM`] values.
    pub fn new(
        kind: InputKind,
        observation: &[f32],
        previous: Option<&Observation>,
    ) -> Result<Self, InferenceError> {
        Self::with_history(kind, observation, previous, None)
    }

    /// [`EncoderInput::from_history`] for an observation as a slice; refused unless it holds
    /// [`OBS_DIM`] values.
    pub fn with_history(
        kind: InputKind,
        observation: &[f32],
        previous: Option<&Observation>,
        before_previous: Option<&Observation>,
    ) -> Result<Self, InferenceError> {
        let observation: &Observation =
            observation
                .try_into()
                .map_err(|_| InferenceError::WrongInputLength {
                    expected: OBS_DIM,
                    found: observation.len(),
                })?;
        Ok(Self::from_history(
            kind,
            observation,
            previous,
            before_previous,
        ))
    }

    /// The state's values.
    pub fn as_slice(&self) -> &[f32] {
        self.values.get(..self.len).unwrap_or(&self.values)
    }
}

/// A reward encoder over a validated blob.
#[derive(Debug, Clone)]
pub struct RewardEncoder<'a> {
    blob: ModelBlob<'a>,
    /// Per int8 hidden layer, whether its requantization parameters are in the fused DSP
    /// loop's range ([`FusedRequant::check`]), checked here once rather than per inference.
    fused: [Option<FusedRequant>; MAX_LAYERS],
}

impl<'a> RewardEncoder<'a> {
    /// Wraps an already validated blob.
    pub fn new(blob: ModelBlob<'a>) -> Self {
        let mut fused = [None; MAX_LAYERS];
        if blob.meta.numeric == Numeric::Int8 {
            for (f, layer) in fused.iter_mut().zip(blob.layers.iter()) {
                *f = FusedRequant::check(&requant_of(layer), usize::from(layer.out_dim));
            }
        }
        Self { blob, fused }
    }

    /// Parses and validates blob bytes.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, LoadError> {
        ModelBlob::parse(bytes).map(Self::new)
    }

    /// The blob the encoder runs.
    pub fn blob(&self) -> &ModelBlob<'a> {
        &self.blob
    }

    /// Length of the state the encoder takes (`input_kind().state_len()`).
    pub fn input_dim(&self) -> usize {
        usize::from(self.blob.meta.input_dim)
    }

    /// What the encoder reads.
    pub fn input_kind(&self) -> InputKind {
        self.blob.meta.input_kind
    }

    /// Builds the state of one observation ([`EncoderInput`]) and runs one inference:
    /// `previous` is the step before's observation, `None` at an episode's first step (zero
    /// difference). An [`InputKind::Observation`] encoder ignores `previous`. A non-finite
    /// value is refused with its index in the state: ≥ [`OBS_DIM`] for the difference (two
    /// finite observations can still differ by more than `f32::MAX`).
    pub fn infer_observation(
        &self,
        observation: &[f32],
        previous: Option<&Observation>,
    ) -> Result<Posterior, InferenceError> {
        self.infer_history(observation, previous, None)
    }

    /// [`RewardEncoder::infer_observation`] with o_{t−2} as well, for an
    /// [`InputKind::ObservationDelta2`] encoder (the other kinds ignore it).
    pub fn infer_history(
        &self,
        observation: &[f32],
        previous: Option<&Observation>,
        before_previous: Option<&Observation>,
    ) -> Result<Posterior, InferenceError> {
        match self.input_kind() {
            // The state is the observation: no copy.
            InputKind::Observation => self.infer(observation),
            kind => self.infer(
                EncoderInput::with_history(kind, observation, previous, before_previous)?
                    .as_slice(),
            ),
        }
    }

    /// Runs one inference on a state already built ([`EncoderInput`]; for an
    /// [`InputKind::Observation`] encoder, the observation itself).
    pub fn infer(&self, observation: &[f32]) -> Result<Posterior, InferenceError> {
        let n = self.input_dim();
        if observation.len() != n {
            return Err(InferenceError::WrongInputLength {
                expected: n,
                found: observation.len(),
            });
        }
        if let Some(index) = observation.iter().position(|v| !v.is_finite()) {
            return Err(InferenceError::NonFiniteInput { index });
        }
        let meta = &self.blob.meta;
        let z = match meta.numeric {
            Numeric::F32 => self.forward_f32(&self.normalise(observation)[..n]),
            // The int8 path normalises and quantizes each input in one pass.
            Numeric::Int8 => self.forward_i8(observation).1,
            Numeric::Int16x8 => self.forward_i16x8(&self.normalise(observation)[..n]).1,
        };
        Ok(head(meta.head, z))
    }

    /// The last layer's int32 accumulators (before the output scales), for host cross-checks.
    /// `None` for an f32 blob or a refused observation.
    pub fn infer_accumulators(&self, observation: &[f32]) -> Option<[i32; 2]> {
        let x = self.normalised(observation)?;
        match self.blob.meta.numeric {
            Numeric::F32 => None,
            Numeric::Int8 => Some(self.forward_i8(observation).0),
            Numeric::Int16x8 => Some(self.forward_i16x8(&x[..self.input_dim()]).0),
        }
    }

    /// The normalised observation, when it is acceptable.
    fn normalised(&self, observation: &[f32]) -> Option<[f32; MAX_INPUT_DIM]> {
        let acceptable =
            observation.len() == self.input_dim() && observation.iter().all(|v| v.is_finite());
        acceptable.then(|| self.normalise(observation))
    }

    /// `(o − mean) / std` per input (the first `input_dim` entries; the rest stay 0).
    fn normalise(&self, observation: &[f32]) -> [f32; MAX_INPUT_DIM] {
        let meta = &self.blob.meta;
        let mut x = [0.0f32; MAX_INPUT_DIM];
        for (i, (xi, o)) in x.iter_mut().zip(observation).enumerate() {
            *xi = (o - f32_at(meta.norm_mean, i)) / f32_at(meta.norm_std, i);
        }
        x
    }

    /// The network's outputs from the last layer's accumulators.
    fn dequantized(&self, acc: [i32; 2]) -> ([i32; 2], [f32; 2]) {
        let s = self.blob.meta.output_scale;
        (acc, [acc[0] as f32 * s[0], acc[1] as f32 * s[1]])
    }

    fn forward_i16x8(&self, input: &[f32]) -> ([i32; 2], [f32; 2]) {
        let meta = &self.blob.meta;
        let mut a = [0i16; MAX_LAYER_WIDTH];
        let mut b = [0i16; MAX_LAYER_WIDTH];
        let mut width = input.len();
        for (q, v) in a.iter_mut().zip(input) {
            *q = quantize_i16(*v, meta.input_quant.scale);
        }
        let Some((last, hidden)) = self.blob.layers.split_last() else {
            return ([0; 2], [0.0; 2]);
        };
        for layer in hidden {
            let out = usize::from(layer.out_dim);
            let rq = Requant {
                output_zero_point: 0,
                output_min: if layer.activation == Activation::Relu {
                    0
                } else {
                    -I16_MAX
                },
                ..requant_of(layer)
            };
            fully_connected_i16x8(layer.weights, &a[..width], &rq, &mut b[..out]);
            if layer.lut.len() == 2 * LUT16_LEN {
                for v in &mut b[..out] {
                    *v = lut16_lookup(layer.lut, *v);
                }
            }
            core::mem::swap(&mut a, &mut b);
            width = out;
        }
        let mut acc = [0i32; 2];
        accumulate(last.weights, last.bias, &a[..width], &mut acc);
        self.dequantized(acc)
    }

    fn forward_f32(&self, input: &[f32]) -> [f32; 2] {
        let mut a = [0.0f32; MAX_LAYER_WIDTH];
        let mut b = [0.0f32; MAX_LAYER_WIDTH];
        let mut width = input.len();
        a[..width].copy_from_slice(input);
        for layer in &self.blob.layers {
            let out = usize::from(layer.out_dim);
            fully_connected_f32(layer.weights, layer.bias, &a[..width], &mut b[..out]);
            for v in &mut b[..out] {
                *v = activate_f32(layer.activation, *v);
            }
            core::mem::swap(&mut a, &mut b);
            width = out;
        }
        [a[0], a[1]]
    }

    /// The int8 forward pass of an acceptable observation (length `input_dim`, finite): each
    /// input normalised as [`Self::normalise`] does and quantized, with no normalised copy.
    fn forward_i8(&self, observation: &[f32]) -> ([i32; 2], [f32; 2]) {
        let meta = &self.blob.meta;
        let mut a = [0i8; MAX_LAYER_WIDTH];
        let mut b = [0i8; MAX_LAYER_WIDTH];
        // Ping-pong by reference: swapping the arrays themselves cost 128 B of copying per layer.
        let (mut a, mut b) = (&mut a, &mut b);
        let mut width = observation.len().min(MAX_INPUT_DIM);
        let (mean, std) = (
            meta.norm_mean.as_chunks::<4>().0,
            meta.norm_std.as_chunks::<4>().0,
        );
        for (q, ((o, m), s)) in a.iter_mut().zip(observation.iter().zip(mean).zip(std)) {
            let x = (o - f32::from_le_bytes(*m)) / f32::from_le_bytes(*s);
            *q = quantize_i8(x, meta.input_quant.scale, meta.input_quant.zero_point);
        }
        let Some((last, hidden)) = self.blob.layers.split_last() else {
            return ([0; 2], [0.0; 2]);
        };
        for (layer, fused) in hidden.iter().zip(self.fused) {
            let out = usize::from(layer.out_dim);
            // The kernel takes the raw int8 input: the blob's bias has its zero point folded in.
            // The activation table, when the layer has one, goes with it (the DSP path applies
            // it in its requantization loop).
            let (x, rq, lut) = (&a[..width], &requant_of(layer), layer.lut.try_into().ok());
            fully_connected_i8_fused_on_target(layer.weights, x, rq, lut, &mut b[..out], fused);
            core::mem::swap(&mut a, &mut b);
            width = out;
        }
        let mut acc = [0i32; 2];
        accumulate_i8_on_target(last.weights, last.bias, &a[..width], &mut acc);
        self.dequantized(acc)
    }
}

/// The requantization parameters of an int8 layer; ReLU is fused into the clamp.
pub fn requant_of<'a>(layer: &LayerRecord<'a>) -> Requant<'a> {
    Requant {
        bias: layer.bias,
        multiplier: layer.multiplier,
        shift: layer.shift,
        output_zero_point: layer.output_zero_point,
        output_min: if layer.activation == Activation::Relu {
            layer.output_zero_point
        } else {
            -128
        },
    }
}

/// The f32 activation functions.
pub fn activate_f32(activation: Activation, x: f32) -> f32 {
    match activation {
        Activation::Identity => x,
        Activation::Relu => x.max(0.0),
        Activation::Elu => {
            if x > 0.0 {
                x
            } else {
                libm::expm1f(x)
            }
        }
        Activation::Tanh => libm::tanhf(x),
    }
}

/// softplus(x) = ln(1 + eˣ), without overflow for large x.
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        libm::log1pf(libm::expf(x))
    }
}

/// Turns the network's two outputs into the posterior and its mean.
pub fn head(kind: OutputHead, z: [f32; 2]) -> Posterior {
    match kind {
        OutputHead::Beta => {
            let alpha = softplus(z[0]) + BETA_EPSILON;
            let beta = softplus(z[1]) + BETA_EPSILON;
            Posterior {
                head: kind,
                params: [alpha, beta],
                reward: alpha / (alpha + beta),
            }
        }
        OutputHead::Normal => Posterior {
            head: kind,
            params: z,
            reward: z[0],
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::owned::{FloatMlp, OwnedModel};
    use proptest::prelude::*;

    /// Every hidden layer of the shipped int8 blobs is in the fused DSP loop's range, so the
    /// Cortex-M4 runs them all through it (kernel-check compares that loop on the target).
    #[test]
    fn shipped_int8_blobs_take_the_fused_loop() {
        for name in ["door", "lift"] {
            for scheme in ["int8", "int8_per_tensor"] {
                let path = std::format!(
                    "{}/../models/detector/{name}_{scheme}.blob",
                    env!("CARGO_MANIFEST_DIR")
                );
                let bytes = std::fs::read(&path).unwrap();
                let encoder = RewardEncoder::from_bytes(&bytes).unwrap();
                let hidden = encoder.blob().layers.len() - 1;
                assert!(
                    encoder.fused[..hidden].iter().all(Option::is_some),
                    "{path}: a hidden layer outside the fused loop's range"
                );
                assert!(encoder.fused[hidden..].iter().all(Option::is_none));
            }
        }
    }

    /// A plain float MLP forward pass written independently of the blob byte layout.
    fn reference_forward(mlp: &FloatMlp, mean: &[f32], std: &[f32], obs: &[f32]) -> [f32; 2] {
        let mut x: Vec<f64> = obs
            .iter()
            .zip(mean)
            .zip(std)
            .map(|((o, m), s)| f64::from((o - m) / s))
            .collect();
        for layer in &mlp.layers {
            let mut y = vec![0.0f64; layer.out_dim];
            for (o, yo) in y.iter_mut().enumerate() {
                let mut acc = f64::from(layer.bias[o]);
                for (i, xi) in x.iter().enumerate() {
                    acc += f64::from(layer.weights[o * layer.in_dim + i]) * xi;
                }
                *yo = match layer.activation {
                    Activation::Identity => acc,
                    Activation::Relu => acc.max(0.0),
                    Activation::Elu => {
                        if acc > 0.0 {
                            acc
                        } else {
                            acc.exp_m1()
                        }
                    }
                    Activation::Tanh => acc.tanh(),
                };
            }
            x = y;
        }
        [x[0] as f32, x[1] as f32]
    }

    /// int8 follows f32 closely on inputs from the calibration distribution. Deterministic
    /// seeds: this is a statistical bound, and a random seed would make it flaky.
    #[test]
    fn int8_encoder_tracks_f32() {
        let (mut sum, mut max, mut count) = (0.0f32, 0.0f32, 0);
        for seed in 0..20u64 {
            let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, seed);
            let calib = crate::owned::random_inputs(19, 512, seed ^ 0x5eed);
            let fb = OwnedModel::from_f32(&mlp, 1, OutputHead::Beta)
                .to_bytes()
                .unwrap();
            let qb = OwnedModel::quantize_int8(&mlp, 1, OutputHead::Beta, &calib)
                .unwrap()
                .to_bytes()
                .unwrap();
            let (fe, qe) = (
                RewardEncoder::from_bytes(&fb).unwrap(),
                RewardEncoder::from_bytes(&qb).unwrap(),
            );
            for obs in crate::owned::random_inputs(19, 50, seed + 1000).chunks(19) {
                let err = (fe.infer(obs).unwrap().reward - qe.infer(obs).unwrap().reward).abs();
                sum += err;
                max = max.max(err);
                count += 1;
            }
        }
        let mean = sum / count as f32;
        std::println!("int8 vs f32 reward error: mean {mean}, max {max}");
        assert!(
            mean < 0.01 && max < 0.1,
            "reward error int8 vs f32: mean {mean}, max {max}"
        );
    }

    #[test]
    fn int16x8_encoder_tracks_f32_far_closer_than_int8() {
        let (mut e8, mut e16, mut max16, mut count) = (0.0f32, 0.0f32, 0.0f32, 0);
        for seed in 0..20u64 {
            let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, seed);
            let calib = crate::owned::random_inputs(19, 512, seed ^ 0x5eed);
            let bytes = |m: OwnedModel| m.to_bytes().unwrap();
            let fb = bytes(OwnedModel::from_f32(&mlp, 1, OutputHead::Beta));
            let qb = bytes(OwnedModel::quantize_int8(&mlp, 1, OutputHead::Beta, &calib).unwrap());
            let wb = bytes(
                OwnedModel::quantize_int16x8(
                    &mlp,
                    1,
                    OutputHead::Beta,
                    &calib,
                    crate::owned::WeightScales::PerChannel,
                    1.0,
                )
                .unwrap(),
            );
            let (fe, qe, we) = (
                RewardEncoder::from_bytes(&fb).unwrap(),
                RewardEncoder::from_bytes(&qb).unwrap(),
                RewardEncoder::from_bytes(&wb).unwrap(),
            );
            assert_eq!(we.blob().meta.numeric, Numeric::Int16x8);
            for obs in crate::owned::random_inputs(19, 50, seed + 1000).chunks(19) {
                let f = fe.infer(obs).unwrap().reward;
                e8 += (f - qe.infer(obs).unwrap().reward).abs();
                let d = (f - we.infer(obs).unwrap().reward).abs();
                e16 += d;
                max16 = max16.max(d);
                count += 1;
                assert!(
                    we.infer_accumulators(obs).is_some() && fe.infer_accumulators(obs).is_none()
                );
            }
        }
        let (e8, e16) = (e8 / count as f32, e16 / count as f32);
        std::println!("reward error vs f32: int8 {e8}, int16x8 {e16} (max {max16})");
        // The weights are the same int8; what remains is weight rounding.
        assert!(
            e16 < 0.5 * e8 && max16 < 0.05,
            "int8 {e8}, int16x8 {e16}, max {max16}"
        );
    }

    #[test]
    fn encoder_input_is_the_observation_and_its_difference() {
        let o: Observation = core::array::from_fn(|i| i as f32 * 0.5);
        let p: Observation = core::array::from_fn(|i| i as f32 * 0.25 + 1.0);
        let s = EncoderInput::from_observation(InputKind::ObservationDelta, &o, Some(&p));
        let s = s.as_slice();
        assert_eq!(s.len(), 38);
        assert_eq!(&s[..19], &o[..]);
        assert_eq!(&s[19..23], &[-1.0, -0.75, -0.5, -0.25]);
        assert_eq!(s[19 + 4], 0.0);
        assert_eq!(s[19 + 18], 9.0 - 5.5);
        // No previous observation: o_{t−1} := o_t, a zero difference.
        let warm = EncoderInput::from_observation(InputKind::ObservationDelta, &o, None);
        assert_eq!(&warm.as_slice()[..19], &o[..]);
        assert!(warm.as_slice()[19..].iter().all(|d| *d == 0.0));
        // The observation kind is the observation; the previous one is ignored.
        let plain = EncoderInput::from_observation(InputKind::Observation, &o, Some(&p));
        assert_eq!(plain.as_slice(), &o[..]);
        assert_eq!(
            EncoderInput::new(InputKind::ObservationDelta, &o[..18], None),
            Err(InferenceError::WrongInputLength {
                expected: 19,
                found: 18
            })
        );
    }

    #[test]
    fn softplus_is_stable() {
        assert_eq!(softplus(100.0), 100.0);
        assert!((softplus(0.0) - core::f32::consts::LN_2).abs() < 1e-7);
        assert!(softplus(-100.0) >= 0.0);
    }

    #[test]
    fn beta_head_mean() {
        let p = head(OutputHead::Beta, [30.0, 30.0]);
        assert!((p.reward - 0.5).abs() < 1e-6);
        let p = head(OutputHead::Beta, [-100.0, -100.0]);
        assert!(
            (p.reward - 0.5).abs() < 1e-6,
            "both vanish: ε keeps the mean defined"
        );
        let p = head(OutputHead::Normal, [0.25, -1.0]);
        assert_eq!(p.reward, 0.25);
    }

    #[test]
    fn refuses_wrong_length_and_nan() {
        let model = OwnedModel::from_f32(
            &FloatMlp::random(19, &[16, 16], Activation::Elu, 3),
            1,
            OutputHead::Beta,
        );
        let bytes = model.to_bytes().unwrap();
        let enc = RewardEncoder::from_bytes(&bytes).unwrap();
        assert_eq!(
            enc.infer(&[0.0; 18]),
            Err(InferenceError::WrongInputLength {
                expected: 19,
                found: 18
            })
        );
        let mut obs = [0.0f32; 19];
        obs[7] = f32::NAN;
        assert_eq!(
            enc.infer(&obs),
            Err(InferenceError::NonFiniteInput { index: 7 })
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn f32_encoder_matches_plain_reference(
            seed in any::<u64>(),
            obs in proptest::collection::vec(-2.0f32..2.0, 19),
            act in prop_oneof![Just(Activation::Elu), Just(Activation::Relu), Just(Activation::Tanh)],
        ) {
            let mlp = FloatMlp::random(19, &[64, 64], act, seed);
            let model = OwnedModel::from_f32(&mlp, 7, OutputHead::Normal);
            let bytes = model.to_bytes().unwrap();
            let enc = RewardEncoder::from_bytes(&bytes).unwrap();
            let got = enc.infer(&obs).unwrap().params;
            let want = reference_forward(&mlp, &model.norm_mean, &model.norm_std, &obs);
            for (g, w) in got.iter().zip(&want) {
                prop_assert!((g - w).abs() <= 1e-5 * (1.0 + w.abs()), "{g} vs {w}");
            }
        }

    }
}
