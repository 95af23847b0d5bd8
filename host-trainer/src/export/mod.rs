//! Export of a trained AVRIL reward encoder as detector blobs for the firmware.
//!
//! Schemes: f32 (the reference), int8 with per-channel weight scales (TFLite / CMSIS-NN's
//! default), and int8 with per-tensor scales (for the quantization report). int8 activation
//! ranges are calibrated on **normal training observations only**: no fault is ever seen.
//! The alarm window and threshold are written into every blob, so the firmware needs nothing else.

pub mod reference;
pub mod report;

use std::fmt;

use detector_core::owned::{OwnedModel, WeightScales};
use detector_core::OBS_DIM;

use crate::avril::AvrilModel;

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
}

impl Scheme {
    /// Every scheme, reference first.
    pub const ALL: [Scheme; 3] = [Scheme::F32, Scheme::Int8, Scheme::Int8PerTensor];

    /// Short name used in file names and tables.
    pub fn name(self) -> &'static str {
        match self {
            Scheme::F32 => "f32",
            Scheme::Int8 => "int8",
            Scheme::Int8PerTensor => "int8-per-tensor",
        }
    }
}

impl fmt::Display for Scheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Builds the stored model of `scheme` for a trained encoder.
pub fn quantize(
    model: &AvrilModel,
    scheme: Scheme,
    model_id: u32,
    calibration: &[[f32; OBS_DIM]],
    window_len: u8,
    threshold: f32,
) -> anyhow::Result<OwnedModel> {
    let mlp = model.export_float_mlp()?;
    let head = model.prior().head();
    let flat: Vec<f32> = calibration.iter().flatten().copied().collect();
    if scheme != Scheme::F32 && flat.is_empty() {
        anyhow::bail!("int8 calibration needs normal observations, got none");
    }
    let owned = match scheme {
        Scheme::F32 => OwnedModel::from_f32(&mlp, model_id, head),
        Scheme::Int8 => {
            OwnedModel::quantize_int8_with(&mlp, model_id, head, &flat, WeightScales::PerChannel)
        }
        Scheme::Int8PerTensor => {
            OwnedModel::quantize_int8_with(&mlp, model_id, head, &flat, WeightScales::PerTensor)
        }
    };
    Ok(owned.with_alarm(window_len, threshold))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::avril::{train_avril, AvrilConfig};
    use crate::synthetic::SyntheticTask;
    use detector_core::RewardEncoder;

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
        let calib: Vec<[f32; OBS_DIM]> = train.iter().flat_map(|e| e.exo.iter().copied()).collect();
        let mut eval: Vec<[f32; OBS_DIM]> = task
            .normal(10, 5000)
            .iter()
            .flat_map(|e| e.exo.clone())
            .collect();
        for ep in task.faulty(2, 1..=5, 9000) {
            eval.extend(ep.exo);
        }
        assert!(eval.len() > 500);
        for scheme in [Scheme::Int8, Scheme::Int8PerTensor] {
            let owned = quantize(&model, scheme, 1, &calib, 3, 0.5).unwrap();
            let bytes = owned.to_bytes().unwrap();
            let enc = RewardEncoder::from_bytes(&bytes).unwrap();
            let mut distinct = std::collections::BTreeSet::new();
            for o in &eval {
                let device = enc.infer_raw_i8(o).expect("int8 blob");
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
    }
}
