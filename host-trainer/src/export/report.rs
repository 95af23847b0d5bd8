//! The quantization report: the same trained encoder deployed as f32, int8 (per-channel) and
//! int8 (per-tensor) blobs, each run through detector-core exactly as the firmware runs it, on
//! observations quantized by the CAN frames, and scored with the paper's AUC_a.

use std::collections::BTreeMap;

use detector_core::can::quantize_observation;
use detector_core::{Detector, RewardEncoder, OBS_DIM};
use serde::Serialize;

use crate::dataset::Episode;
use crate::metrics::{auc_a, faulty_scores};

/// One scheme on one combination.
#[derive(Debug, Clone, Serialize)]
pub struct ReportRow {
    /// Task name.
    pub task: String,
    /// Fault kind (the faulty set's label).
    pub fault: String,
    /// Scheme name.
    pub scheme: String,
    /// AUC_a (Eq. 7, T = 5, the blob's alarm window) of the device's rewards.
    pub auc_a: f64,
    /// AUC_a minus the f32 blob's.
    pub delta_auc_a: f64,
    /// Mean |reward − f32 reward| over every evaluated step.
    pub reward_mae: f64,
    /// Max |reward − f32 reward|.
    pub reward_max_err: f64,
    /// Mean |reward − f32 reward| over the held-out normal episodes only (inside the
    /// calibrated ranges, where quantization error is all there is).
    pub reward_mae_normal: f64,
    /// Blob size, bytes.
    pub blob_bytes: usize,
    /// Detector + assembler state and inference scratch, bytes (this build's pointer width).
    pub state_bytes: usize,
    /// Instructions per inference (callgrind), when measured.
    pub instructions: Option<u64>,
}

/// Rewards of every step of `episodes` through a blob, as the firmware computes them.
pub fn device_rewards(blob: &[u8], episodes: &[Episode]) -> anyhow::Result<Vec<Vec<f64>>> {
    let enc = RewardEncoder::from_bytes(blob).map_err(|e| anyhow::anyhow!("blob: {e}"))?;
    let mut out = Vec::with_capacity(episodes.len());
    for ep in episodes {
        let mut r = Vec::with_capacity(ep.exo.len());
        // The device's difference is taken between CAN-quantized observations.
        let mut prev: Option<[f32; OBS_DIM]> = None;
        for o in &ep.exo {
            let q: [f32; OBS_DIM] = quantize_observation(o);
            let p = enc
                .infer_observation(&q, prev.as_ref())
                .map_err(|e| anyhow::anyhow!("inference: {e}"))?;
            r.push(f64::from(p.reward));
            prev = Some(q);
        }
        out.push(r);
    }
    Ok(out)
}

/// State bytes of a deployed detector (see detector-core's `tests/memory.rs`).
pub fn state_bytes() -> usize {
    use detector_core::capacity::{MAX_INPUT_DIM, MAX_LAYER_WIDTH};
    std::mem::size_of::<Detector<'static>>()
        + std::mem::size_of::<detector_core::can::StepAssembler>()
        + std::mem::size_of::<detector_core::EncoderInput>()
        + 2 * MAX_LAYER_WIDTH * 4
        + MAX_INPUT_DIM * 4
        + MAX_LAYER_WIDTH * 2
}

/// Rows for one task: `blobs` as (scheme, bytes, instructions) with f32 first, `normal` the
/// held-out normal episodes, `faulty` one set per fault kind.
pub fn task_rows(
    task: &str,
    blobs: &[(String, Vec<u8>, Option<u64>)],
    normal: &[Episode],
    faulty: &[(String, Vec<Episode>)],
) -> anyhow::Result<Vec<ReportRow>> {
    let mut rows = Vec::new();
    let mut reference: BTreeMap<String, f64> = BTreeMap::new();
    let Some((_, f32_blob, _)) = blobs.first() else {
        anyhow::bail!("no blob to report")
    };
    // The window the device averages over is the blob's, not a constant of the report.
    let window = usize::from(
        detector_core::blob::ModelBlob::parse(f32_blob)
            .map_err(|e| anyhow::anyhow!("f32 blob: {e}"))?
            .meta
            .window_len,
    );
    let f32_normal = device_rewards(f32_blob, normal)?;
    for (fault, eps) in faulty {
        let f32_faulty = device_rewards(f32_blob, eps)?;
        for (scheme, blob, instructions) in blobs {
            let n = device_rewards(blob, normal)?;
            let f = device_rewards(blob, eps)?;
            let auc = auc_a(&n, &faulty_scores(eps, f.clone()), 1..=5, window)
                .map_err(|e| anyhow::anyhow!("{fault}: {e}"))?
                .mean;
            let base = *reference.entry(fault.clone()).or_insert(auc);
            let normal_err: Vec<f64> = n
                .iter()
                .flatten()
                .zip(f32_normal.iter().flatten())
                .map(|(a, b)| (a - b).abs())
                .collect();
            let (mut sum, mut max, mut count) = (0.0f64, 0.0f64, 0usize);
            for (a, b) in n
                .iter()
                .chain(&f)
                .flatten()
                .zip(f32_normal.iter().chain(&f32_faulty).flatten())
            {
                let e = (a - b).abs();
                sum += e;
                max = max.max(e);
                count += 1;
            }
            rows.push(ReportRow {
                task: task.to_string(),
                fault: fault.clone(),
                scheme: scheme.clone(),
                auc_a: auc,
                delta_auc_a: auc - base,
                reward_mae: sum / count.max(1) as f64,
                reward_max_err: max,
                reward_mae_normal: normal_err.iter().sum::<f64>() / normal_err.len().max(1) as f64,
                blob_bytes: blob.len(),
                state_bytes: state_bytes(),
                instructions: *instructions,
            });
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[ReportRow]) -> String {
    let mut s = String::from(
        "| task | fault | scheme | AUC_a | ΔAUC_a | reward MAE | reward max err | MAE on normal | blob B | state B | instr/inference |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {:.4} | {:+.4} | {:.2e} | {:.2e} | {:.2e} | {} | {} | {} |\n",
            r.task,
            r.fault,
            r.scheme,
            r.auc_a,
            r.delta_auc_a,
            r.reward_mae,
            r.reward_max_err,
            r.reward_mae_normal,
            r.blob_bytes,
            r.state_bytes,
            r.instructions.map_or("-".to_string(), |i| i.to_string())
        ));
    }
    s
}

/// A grouped bar chart of AUC_a per combination and scheme (SVG, plotters).
pub fn plot(rows: &[ReportRow], path: &std::path::Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let combos: Vec<String> = {
        let mut v: Vec<String> = rows
            .iter()
            .map(|r| format!("{} / {}", r.task, r.fault))
            .collect();
        v.dedup();
        v
    };
    let schemes: Vec<String> = {
        let mut v: Vec<String> = Vec::new();
        for r in rows {
            if !v.contains(&r.scheme) {
                v.push(r.scheme.clone());
            }
        }
        v
    };
    let lo = rows.iter().map(|r| r.auc_a).fold(1.0f64, f64::min).min(0.5);
    let root = SVGBackend::new(path, (900, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = combos.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "AUC_a by deployment scheme (detector-core on CAN-quantized observations)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..n, (lo - 0.02)..1.0)?;
    chart
        .configure_mesh()
        .x_labels(combos.len().max(1))
        .x_label_formatter(&|x| combos.get(x.floor() as usize).cloned().unwrap_or_default())
        .y_desc("AUC_a")
        .draw()?;
    let palette = [BLUE, RED, GREEN, MAGENTA];
    let width = 0.8 / schemes.len().max(1) as f64;
    for (si, scheme) in schemes.iter().enumerate() {
        let colour = palette[si % palette.len()];
        let bars = rows.iter().filter(|r| &r.scheme == scheme).filter_map(|r| {
            let ci = combos
                .iter()
                .position(|c| *c == format!("{} / {}", r.task, r.fault))?
                as f64;
            let x0 = ci + 0.1 + si as f64 * width;
            Some(Rectangle::new(
                [(x0, lo - 0.02), (x0 + width * 0.9, r.auc_a)],
                colour.filled(),
            ))
        });
        chart
            .draw_series(bars)?
            .label(scheme.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
