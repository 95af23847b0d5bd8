//! Plots of a normal and a faulty episode with the same seed (as the paper's Fig. 3): joint
//! trajectories or exogenous signals, SVG or PNG by the output file's extension.

use std::path::Path;

use plotters::prelude::*;

use crate::dataset::EpisodeRecord;
use crate::error::PlotError;
use plotting::DrawError;

/// Which signals to draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signals {
    /// The 7 joint angles and the task progress.
    Joints,
    /// Exogenous channels: q̇4..q̇7, joint-7 position x, y, z, and the target distance.
    Exo,
}

fn series(rec: &EpisodeRecord, signals: Signals, k: usize) -> Vec<f32> {
    match signals {
        Signals::Joints => {
            if k < 7 {
                rec.joint_pos.iter().map(|q| q[k]).collect()
            } else {
                rec.progress.clone()
            }
        }
        Signals::Exo => match k {
            0..=3 => rec.exo.iter().map(|o| o[12 + k]).collect(),
            4..=6 => rec.exo.iter().map(|o| o[9 + (k - 4)]).collect(),
            _ => rec
                .exo
                .iter()
                .map(|o| (o[16] * o[16] + o[17] * o[17] + o[18] * o[18]).sqrt())
                .collect(),
        },
    }
}

fn title(signals: Signals, k: usize, progress_name: &str) -> String {
    match signals {
        Signals::Joints if k < 7 => format!("joint {} angle (rad)", k + 1),
        Signals::Joints => progress_name.to_string(),
        Signals::Exo => match k {
            0..=3 => format!("q̇{} (rad/s)", k + 4),
            4 => "joint 7 x (m)".into(),
            5 => "joint 7 y (m)".into(),
            6 => "joint 7 z (m)".into(),
            _ => "|target − TCP| (m)".into(),
        },
    }
}

/// Draws `normal` against `faulty` (same seed): 8 panels, normal solid blue, faulty red,
/// a vertical line at the injection step; `progress_name` titles the progress panel.
pub fn render_comparison(
    out: &Path,
    caption: &str,
    normal: &EpisodeRecord,
    faulty: &EpisodeRecord,
    progress_name: &str,
    signals: Signals,
) -> Result<(), PlotError> {
    let size = (1400u32, 900u32);
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "svg" => {
            let root = SVGBackend::new(out, size).into_drawing_area();
            draw(&root, caption, normal, faulty, progress_name, signals)
                .and_then(|()| root.present())
                .map_err(|e| DrawError::from(e).into())
        }
        "png" => {
            let root = BitMapBackend::new(out, size).into_drawing_area();
            draw(&root, caption, normal, faulty, progress_name, signals)
                .and_then(|()| root.present())
                .map_err(|e| DrawError::from(e).into())
        }
        other => Err(PlotError::Extension(other.to_string())),
    }
}

#[allow(clippy::too_many_arguments)]
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    normal: &EpisodeRecord,
    faulty: &EpisodeRecord,
    progress_name: &str,
    signals: Signals,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(caption, ("sans-serif", 24))?;
    let panels = root.split_evenly((2, 4));
    let start = faulty.fault.as_ref().map(|f| f.start_step);
    for (k, area) in panels.iter().enumerate() {
        let a = series(normal, signals, k);
        let b = series(faulty, signals, k);
        let t_max = a.len().max(b.len()).max(1) as f32;
        let (mut lo, mut hi) = a
            .iter()
            .chain(b.iter())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
                (l.min(*v), h.max(*v))
            });
        if !lo.is_finite() || !hi.is_finite() {
            lo = -1.0;
            hi = 1.0;
        }
        let pad = ((hi - lo) * 0.08).max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .caption(title(signals, k, progress_name), ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(24)
            .y_label_area_size(48)
            .build_cartesian_2d(0f32..t_max, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("control step")
            .label_style(("sans-serif", 11))
            .x_labels(6)
            .y_labels(5)
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                a.iter().enumerate().map(|(i, v)| ((i + 1) as f32, *v)),
                BLUE.stroke_width(2),
            ))?
            .label("normal")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                b.iter().enumerate().map(|(i, v)| ((i + 1) as f32, *v)),
                RED.stroke_width(2),
            ))?
            .label("faulty")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
        if let Some(s) = start {
            let x = s as f32 + 0.5;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x, lo - pad), (x, hi + pad)],
                BLACK.mix(0.5).stroke_width(1),
            )))?;
        }
        if k == 0 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()?;
        }
    }
    Ok(())
}
