//! What round 0 keeps of AVRIL-Beta: its checkpoint, the device blobs with their deployable
//! threshold, the loss curves and the Fig. 3 reward trace.

use serde::{Deserialize, Serialize};
use sim_host::FaultKind;

use super::{TaskData, EPISODE_FAR};
use crate::avril::{checkpoint, AvrilConfig};
use crate::dataset::Episode;
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ArtifactError;
use crate::export::{quantize, Scheme, ThresholdPolicy};

/// What round 0 keeps of AVRIL-Beta: the detector and its training record.
#[derive(Debug, Clone, Default)]
pub struct AvrilArtifacts {
    /// Checkpoint (safetensors, `avril::checkpoint`).
    pub checkpoint: Vec<u8>,
    /// f32 device blob (postcard, `AvrilModel::export_f32_blob`), with a single alarm
    /// threshold calibrated on all validation windows at the target rate.
    pub blob: Vec<u8>,
    /// The blob's threshold.
    pub blob_threshold: f64,
    /// The same detector quantized (scheme name, blob), calibrated on the round's normal
    /// training observations, with the same window and threshold.
    pub quantized: Vec<(String, Vec<u8>)>,
    /// Loss history (CSV).
    pub loss_csv: String,
    /// Loss curves (SVG).
    pub loss_svg: String,
    /// Fig. 3: (normal trace, faulty trace, injection step, faulty joints, kind, seed).
    pub trace: Option<RewardTrace>,
}

/// R_AVRIL over the steps of a normal and a faulty episode from the same seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RewardTrace {
    /// Seed of both episodes.
    pub seed: u64,
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joints (0-based).
    pub joints: Vec<u8>,
    /// Injection step.
    pub injection_step: u32,
    /// Reward per step, normal episode.
    pub normal: Vec<f64>,
    /// Reward per step, faulty episode.
    pub faulty: Vec<f64>,
}

/// Round 0's AVRIL-Beta detector: checkpoint, device blobs, loss curves and the Fig. 3 trace.
/// The blobs' threshold is a deployable operating point: at most [`EPISODE_FAR`]`[0]` of the
/// validation episodes raise the (latching) alarm on the device's rewards (the f32 blob on
/// CAN-quantized observations), as `export` calibrates it. A pooled-window threshold at 5 %
/// would alarm on most normal episodes of 100 windows.
pub(super) fn avril_artifacts(
    cfg: &PipelineConfig,
    data: &TaskData,
    train: &[Episode],
    val: &[Episode],
    out: &crate::avril::TrainOutcome,
    acfg: &AvrilConfig,
    round: usize,
) -> Result<AvrilArtifacts, ArtifactError> {
    acfg.reading.check_device()?;
    let model = &out.model;
    let window = cfg.protocol.window.min(255) as u8;
    // One f32 model: its device rewards set the threshold it is then written with.
    let f32_model = model.export_f32_blob(data.task as u32 + 1)?;
    let uncalibrated = f32_model.to_bytes().map_err(ArtifactError::Emit)?;
    let device =
        crate::export::report::device_rewards(&uncalibrated, val).map_err(ArtifactError::Export)?;
    let thr =
        ThresholdPolicy::EpisodeMinimum.calibrate(&device, cfg.protocol.window, EPISODE_FAR[0])?;
    let blob = f32_model
        .with_alarm(window, thr as f32)
        .to_bytes()
        .map_err(ArtifactError::Emit)?;
    let mut quantized = Vec::new();
    for scheme in [Scheme::Int8, Scheme::Int16x8] {
        let q = quantize(
            model,
            scheme,
            data.task as u32 + 1,
            train,
            window,
            thr as f32,
        )
        .map_err(ArtifactError::Export)?
        .to_bytes()
        .map_err(ArtifactError::Emit)?;
        quantized.push((scheme.name().to_string(), q));
    }
    let trace = match &data.trace_pair {
        Some((n, f)) => {
            let fi = f.fault.clone().ok_or(ArtifactError::TraceWithoutFault)?;
            Some(RewardTrace {
                seed: f.seed,
                kind: fi.kind,
                joints: fi.joints,
                injection_step: fi.injection_step,
                normal: model.reward_trace(n)?,
                faulty: model.reward_trace(f)?,
            })
        }
        None => None,
    };
    Ok(AvrilArtifacts {
        checkpoint: checkpoint::to_bytes(model, acfg)?,
        blob,
        blob_threshold: thr,
        quantized,
        loss_csv: out.history.to_csv(),
        loss_svg: out
            .history
            .to_svg(&format!("AVRIL {} loss, round {round}", data.task.name())),
        trace,
    })
}
