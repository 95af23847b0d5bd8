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
    /// Cortex-M4 figures of this task's and scheme's shipped blob (`scripts/mcu.sh --json`,
    /// `quant-report --mcu`): the same layer shapes, so the same costs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cortex_m4: Option<TargetFigures>,
}

/// One image's figures on the Cortex-M4F in QEMU, as `scripts/mcu.sh --json` measures them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct TargetFigures {
    /// Flash: text + rodata + data of the image, blob included.
    pub flash_bytes: u64,
    /// RAM: data + bss plus the measured stack peak.
    pub ram_bytes: u64,
    /// Instructions per inference, counted in the emulator.
    pub instructions_per_inference: u64,
    /// Instructions per multiply-accumulate.
    pub instructions_per_mac: f64,
}

/// The per-image figures of a `scripts/mcu.sh --json` line, keyed `<task>_<scheme>` (e.g.
/// `door_int8`); Cortex-M0 images (`m0_*`) are left out.
pub fn read_target_figures(json: &str) -> anyhow::Result<BTreeMap<String, TargetFigures>> {
    #[derive(serde::Deserialize)]
    struct Image {
        flash_bytes: u64,
        ram_bytes: u64,
        stack_peak_bytes: u64,
        instructions_per_inference: u64,
        instructions_per_mac: f64,
    }
    #[derive(serde::Deserialize)]
    struct McuReport {
        schemes: BTreeMap<String, Image>,
    }
    let line = json
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .ok_or_else(|| anyhow::anyhow!("no JSON line (the output of scripts/mcu.sh --json)"))?;
    let r: McuReport = serde_json::from_str(line)
        .map_err(|e| anyhow::anyhow!("not a scripts/mcu.sh --json report: {e}"))?;
    Ok(r.schemes
        .into_iter()
        .filter(|(k, _)| !k.starts_with("m0_"))
        .map(|(k, i)| {
            let f = TargetFigures {
                flash_bytes: i.flash_bytes,
                ram_bytes: i.ram_bytes + i.stack_peak_bytes,
                instructions_per_inference: i.instructions_per_inference,
                instructions_per_mac: i.instructions_per_mac,
            };
            (k, f)
        })
        .collect())
}

/// Attaches the Cortex-M4 figures of `figures` to the rows of the same task and scheme.
pub fn attach_target_figures(rows: &mut [ReportRow], figures: &BTreeMap<String, TargetFigures>) {
    for r in rows {
        let key = format!("{}_{}", r.task, r.scheme.replace('-', "_"));
        r.cortex_m4 = figures.get(&key).copied();
    }
}

/// Rewards of every step of `episodes` through a blob, as the firmware computes them.
pub fn device_rewards(blob: &[u8], episodes: &[Episode]) -> anyhow::Result<Vec<Vec<f64>>> {
    let enc = RewardEncoder::from_bytes(blob).map_err(|e| anyhow::anyhow!("blob: {e}"))?;
    let mut out = Vec::with_capacity(episodes.len());
    for ep in episodes {
        let mut r = Vec::with_capacity(ep.exo.len());
        // The device's differences are taken between CAN-quantized observations.
        let (mut prev, mut before): (Option<[f32; OBS_DIM]>, Option<[f32; OBS_DIM]>) = (None, None);
        for o in &ep.exo {
            let q: [f32; OBS_DIM] = quantize_observation(o);
            let p = enc
                .infer_history(&q, prev.as_ref(), before.as_ref())
                .map_err(|e| anyhow::anyhow!("inference: {e}"))?;
            r.push(f64::from(p.reward));
            before = prev;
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
                reward_mae_normal: crate::stats::mean(&normal_err),
                blob_bytes: blob.len(),
                state_bytes: state_bytes(),
                instructions: *instructions,
                cortex_m4: None,
            });
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[ReportRow]) -> String {
    let target = rows.iter().any(|r| r.cortex_m4.is_some());
    let mut s = String::from(
        "| task | fault | scheme | AUC_a | ΔAUC_a | reward MAE | reward max err | MAE on normal | blob B | state B | instr/inference |",
    );
    if target {
        s.push_str(" M4 flash B | M4 RAM B | M4 instr/inference | M4 instr/MAC |");
    }
    s.push_str("\n|---|---|---|---|---|---|---|---|---|---|---|");
    if target {
        s.push_str("---|---|---|---|");
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {:.4} | {:+.4} | {:.2e} | {:.2e} | {:.2e} | {} | {} | {} |",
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
        if target {
            match r.cortex_m4 {
                Some(t) => s.push_str(&format!(
                    " {} | {} | {} | {:.2} |",
                    t.flash_bytes,
                    t.ram_bytes,
                    t.instructions_per_inference,
                    t.instructions_per_mac
                )),
                None => s.push_str(" - | - | - | - |"),
            }
        }
        s.push('\n');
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

#[cfg(test)]
mod tests {
    use super::*;

    fn row(task: &str, scheme: &str) -> ReportRow {
        ReportRow {
            task: task.into(),
            fault: "stuck-at-zero".into(),
            scheme: scheme.into(),
            auc_a: 0.9,
            delta_auc_a: 0.0,
            reward_mae: 0.0,
            reward_max_err: 0.0,
            reward_mae_normal: 0.0,
            blob_bytes: 1,
            state_bytes: 1,
            instructions: None,
            cortex_m4: None,
        }
    }

    #[test]
    fn mcu_figures_join_the_rows_of_their_task_and_scheme() {
        // A trimmed `scripts/mcu.sh --json` line, after a progress line.
        let out = "mcu: building\n{\"ok\": true, \"schemes\": {\
            \"door_int8\": {\"matches_host\": true, \"flash_bytes\": 50204, \"ram_bytes\": 4, \
            \"stack_peak_bytes\": 4448, \"instructions_per_inference\": 14898, \
            \"instructions_per_mac\": 2.739}, \
            \"m0_door_int8\": {\"flash_bytes\": 44464, \"ram_bytes\": 4, \
            \"stack_peak_bytes\": 4560, \"instructions_per_inference\": 103116, \
            \"instructions_per_mac\": 18.955}}}\n";
        let f = read_target_figures(out).unwrap();
        assert_eq!(f.len(), 1, "Cortex-M0 images are left out");
        let mut rows = vec![
            row("door", "int8"),
            row("door", "int16x8"),
            row("lift", "int8"),
        ];
        attach_target_figures(&mut rows, &f);
        assert_eq!(
            rows[0].cortex_m4,
            Some(TargetFigures {
                flash_bytes: 50204,
                ram_bytes: 4452,
                instructions_per_inference: 14898,
                instructions_per_mac: 2.739,
            })
        );
        assert_eq!(rows[1].cortex_m4, None);
        assert_eq!(rows[2].cortex_m4, None);
        let md = markdown(&rows);
        assert!(md.contains("| 50204 | 4452 | 14898 | 2.74 |"), "{md}");
        assert!(md.contains("| - | - | - | - |"), "{md}");
        assert!(read_target_figures("no json here").is_err());
        assert!(read_target_figures("{\"schemes\": 3}").is_err());
    }
}
