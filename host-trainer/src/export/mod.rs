//! Export of a trained AVRIL reward encoder as detector blobs for the firmware.
//!
//! Schemes: f32 (the reference), int8 with per-channel weight scales (TFLite / CMSIS-NN's
//! default), int8 with per-tensor scales (for the quantization report), and int16x8 (int8
//! weights, int16 activations). Activation ranges are calibrated on the encoder's inputs (the
//! observation or the Markov state, as the model reads it) of **normal training episodes
//! only**: no fault is ever seen.
//! The alarm window and threshold are written into every blob, so the firmware needs nothing else.

pub mod reference;
pub mod report;
pub mod threshold;

pub use threshold::ThresholdPolicy;

use std::fmt;

use detector_core::blob::OutputHead;
use detector_core::owned::{FloatMlp, OwnedModel, WeightScales};
use detector_core::RewardEncoder;

use crate::avril::AvrilModel;
use crate::dataset::Episode;

/// A number format for the deployed encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// f32 weights and activations.
    F32,
    /// int8, one weight scale per output channel.
    Int8,
    /// int8, one weight scale per layer.
    Int8PerTensor,
    /// int8 per-channel weights, int16 activations (TFLite's 16x8).
    Int16x8,
}

impl Scheme {
    /// Every scheme, reference first.
    pub const ALL: [Scheme; 4] = [
        Scheme::F32,
        Scheme::Int8,
        Scheme::Int8PerTensor,
        Scheme::Int16x8,
    ];

    /// Short name used in file names and tables.
    pub fn name(self) -> &'static str {
        match self {
            Scheme::F32 => "f32",
            Scheme::Int8 => "int8",
            Scheme::Int8PerTensor => "int8-per-tensor",
            Scheme::Int16x8 => "int16x8",
        }
    }
}

impl fmt::Display for Scheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Headrooms the int16x8 calibration tries, smallest first.
pub const INT16_HEADROOMS: [f32; 7] = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0];

/// Rewards of encoder inputs `obs` through a blob (detector-core, as the device runs it).
fn device_rewards(blob: &[u8], obs: &[Vec<f32>]) -> anyhow::Result<Vec<f32>> {
    let enc = RewardEncoder::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    obs.iter()
        .map(|o| Ok(enc.infer(o).map_err(|e| anyhow::anyhow!("{e}"))?.reward))
        .collect()
}

/// The int16x8 activation headroom: the largest of [`INT16_HEADROOMS`] whose reward error on
/// the (normal) calibration observations is no worse than with no headroom at all. A fault
/// detector's inputs leave the normal range by design, and int16 has bits to spare for them;
/// this takes as many as cost nothing on normal data, judged on normal data alone. (Too much
/// headroom coarsens the interpolated ELU table, which is where the error comes back.)
pub fn int16_headroom(
    mlp: &FloatMlp,
    head: OutputHead,
    flat: &[f32],
    calibration: &[Vec<f32>],
    kind: detector_core::InputKind,
) -> anyhow::Result<f32> {
    let reference = OwnedModel::from_f32(mlp, 0, head)
        .with_input_kind(kind)
        .to_bytes()
        .map_err(|e| anyhow::anyhow!("f32 blob: {e}"))?;
    // Every k-th observation, at most 4000: the error is an average, not a tail.
    let step = calibration.len().div_ceil(4000).max(1);
    let sample: Vec<Vec<f32>> = calibration.iter().step_by(step).cloned().collect();
    // The f32 rewards once; each candidate is compared against them.
    let want = device_rewards(&reference, &sample)?;
    let mut best = (INT16_HEADROOMS[0], f64::INFINITY);
    let mut base = None;
    for h in INT16_HEADROOMS {
        let blob = OwnedModel::quantize_int16x8(mlp, 0, head, flat, WeightScales::PerChannel, h)
            .map_err(|e| anyhow::anyhow!("int16x8 quantization: {e}"))?
            .with_input_kind(kind)
            .to_bytes()
            .map_err(|e| anyhow::anyhow!("int16x8 blob: {e}"))?;
        let got = device_rewards(&blob, &sample)?;
        let err: Vec<f64> = got
            .iter()
            .zip(&want)
            .map(|(a, b)| f64::from((a - b).abs()))
            .collect();
        let mae = crate::stats::mean(&err);
        let limit = *base.get_or_insert(mae);
        if mae <= limit {
            best = (h, mae);
        }
    }
    Ok(best.0)
}

/// The encoder inputs of every step of `episodes`, as the model (and the device) builds them.
pub fn encoder_inputs(model: &AvrilModel, episodes: &[Episode]) -> Vec<Vec<f32>> {
    episodes
        .iter()
        .flat_map(|e| model.state().states(e))
        .collect()
}

/// Builds the stored model of `scheme` for a trained encoder; integer schemes calibrate their
/// activation ranges on the inputs of the normal `calibration` episodes.
pub fn quantize(
    model: &AvrilModel,
    scheme: Scheme,
    model_id: u32,
    calibration: &[Episode],
    window_len: u8,
    threshold: f32,
) -> anyhow::Result<OwnedModel> {
    let mlp = model.export_float_mlp()?;
    let head = model.prior().head();
    let kind = model.state().input_kind();
    let calibration = encoder_inputs(model, calibration);
    let flat: Vec<f32> = calibration.iter().flatten().copied().collect();
    if scheme != Scheme::F32 && flat.is_empty() {
        anyhow::bail!("int8 calibration needs normal observations, got none");
    }
    let owned = match scheme {
        Scheme::F32 => Ok(OwnedModel::from_f32(&mlp, model_id, head)),
        Scheme::Int8 => {
            OwnedModel::quantize_int8_with(&mlp, model_id, head, &flat, WeightScales::PerChannel)
        }
        Scheme::Int8PerTensor => {
            OwnedModel::quantize_int8_with(&mlp, model_id, head, &flat, WeightScales::PerTensor)
        }
        Scheme::Int16x8 => {
            let h = int16_headroom(&mlp, head, &flat, &calibration, kind)?;
            OwnedModel::quantize_int16x8(&mlp, model_id, head, &flat, WeightScales::PerChannel, h)
        }
    }
    .map_err(|e| anyhow::anyhow!("{} quantization: {e}", scheme.name()))?;
    Ok(owned
        .with_input_kind(kind)
        .with_alarm(window_len, threshold))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::avril::{train_avril, AvrilConfig};
    use crate::synthetic::SyntheticTask;
    use detector_core::RewardEncoder;

    /// A Markov-state encoder goes to the device intact: the Detector, stepping raw
    /// observations and keeping the previous one itself, gives the host model's rewards (f32
    /// blob) or close to them (int8), episode by episode, warm-up step included.
    #[test]
    fn markov_state_blobs_run_on_the_detector_as_on_the_host() {
        use crate::method::StateKind;
        use detector_core::{Detector, InputKind};
        let task = SyntheticTask::default();
        let mut cfg = AvrilConfig::door();
        cfg.max_epochs = 3;
        cfg.state = StateKind::ObservationDelta;
        let (train, val) = (task.normal(16, 0), task.normal(4, 1000));
        let model = train_avril(&cfg, &train, &val).unwrap().model;
        let eps = task.normal(3, 7000);
        for (scheme, tol) in [(Scheme::F32, 1e-5), (Scheme::Int8, 0.05)] {
            let bytes = quantize(&model, scheme, 1, &train, 3, 0.5)
                .unwrap()
                .to_bytes()
                .unwrap();
            let enc = RewardEncoder::from_bytes(&bytes).unwrap();
            assert_eq!(enc.input_kind(), InputKind::ObservationDelta);
            let mut det = Detector::new(enc);
            for ep in &eps {
                det.reset();
                let host = model.reward_trace(ep).unwrap();
                for (o, h) in ep.exo.iter().zip(&host) {
                    let r = det.step(Some(o)).reward.expect("a complete finite step");
                    assert!((f64::from(r) - h).abs() < tol, "{scheme}: {r} vs host {h}");
                }
            }
        }
    }

    /// The host reference integer pass and detector-core's device kernels agree exactly on
    /// every observation of an evaluation set (normal and faulty episodes), and the rewards
    /// computed from those outputs are identical.
    #[test]
    fn device_kernels_equal_host_reference_on_an_evaluation_set() {
        let task = SyntheticTask::default();
        let train = task.normal(24, 0);
        let val = task.normal(6, 1000);
        let mut cfg = AvrilConfig::door();
        cfg.max_epochs = 3;
        let model = train_avril(&cfg, &train, &val)
            .expect("training runs")
            .model;
        let calib = &train;
        let mut eval = encoder_inputs(&model, &task.normal(10, 5000));
        eval.extend(encoder_inputs(&model, &task.faulty(2, 1..=5, 9000)));
        assert!(eval.len() > 500);
        for scheme in [Scheme::Int8, Scheme::Int8PerTensor] {
            let owned = quantize(&model, scheme, 1, calib, 3, 0.5).unwrap();
            let bytes = owned.to_bytes().unwrap();
            let enc = RewardEncoder::from_bytes(&bytes).unwrap();
            let mut distinct = std::collections::BTreeSet::new();
            for o in &eval {
                let device = enc.infer_accumulators(o).expect("int8 blob");
                let host = reference::forward_int8(&owned, o);
                assert_eq!(
                    device, host,
                    "{scheme}: device kernels differ from the host reference"
                );
                distinct.insert(device);
            }
            assert!(
                distinct.len() > 10,
                "{scheme}: the evaluation set exercises the network ({} outputs)",
                distinct.len()
            );
        }
        let owned = quantize(&model, Scheme::Int16x8, 1, calib, 3, 0.5).unwrap();
        let bytes = owned.to_bytes().unwrap();
        let enc = RewardEncoder::from_bytes(&bytes).unwrap();
        let mut distinct = std::collections::BTreeSet::new();
        for o in &eval {
            let device = enc.infer_accumulators(o).expect("int16x8 blob");
            assert_eq!(
                device,
                reference::forward_int16x8(&owned, o),
                "int16x8: device kernels differ from the host reference"
            );
            distinct.insert(device);
        }
        assert!(distinct.len() > 100, "{} distinct outputs", distinct.len());
    }
}
