//! The learning curve as an SVG: training return and success (moving averages) and the
//! deterministic evaluations, against environment steps.

use std::path::Path;

use anyhow::Result;

use super::config::SacConfig;
use super::train::TrainState;

/// Moving average over the last `w` values.
fn moving(v: &[f32], w: usize) -> Vec<f32> {
    (0..v.len())
        .map(|i| {
            let lo = (i + 1).saturating_sub(w);
            v[lo..=i].iter().sum::<f32>() / (i + 1 - lo) as f32
        })
        .collect()
}

/// Draws the learning curve (training return, evaluation return, success rates) as an SVG.
pub fn plot_curve(path: &Path, cfg: &SacConfig, st: &TrainState) -> Result<()> {
    use plotters::prelude::*;
    let _ = plotting::load_font(None);
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (top, bottom) = root.split_vertically(380);
    let xmax = (st.step.max(cfg.total_steps.min(st.step.max(1) * 2))).max(1) as f32;
    let rets: Vec<f32> = st.curve.iter().map(|r| r.ret).collect();
    let sm = moving(&rets, 10);
    let all: Vec<f32> = rets
        .iter()
        .copied()
        .chain(st.evals.iter().map(|e| e.mean_return))
        .collect();
    let (mut lo, mut hi) = all
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    if !lo.is_finite() || !hi.is_finite() || lo == hi {
        lo -= 1.0;
        hi += 1.0;
    }
    let return_panel = Panel {
        caption: "SAC return",
        y: lo..hi,
        training: st
            .curve
            .iter()
            .zip(&sm)
            .map(|(r, v)| (r.step as f32, *v))
            .collect(),
        training_label: "training episodes (mean of 10)",
        evaluation: st
            .evals
            .iter()
            .map(|r| (r.step as f32, r.mean_return))
            .collect(),
    };
    return_panel.draw(&top, xmax)?;
    let succ: Vec<f32> = st
        .curve
        .iter()
        .map(|r| r.success.unwrap_or(false) as u8 as f32)
        .collect();
    if st.curve.iter().any(|r| r.success.is_some()) {
        let ss = moving(&succ, 20);
        let success_panel = Panel {
            caption: "success rate",
            y: 0f32..1.05f32,
            training: st
                .curve
                .iter()
                .zip(&ss)
                .map(|(r, v)| (r.step as f32, *v))
                .collect(),
            training_label: "training episodes (mean of 20)",
            evaluation: st
                .evals
                .iter()
                .map(|r| (r.step as f32, r.success_rate.unwrap_or(0.0)))
                .collect(),
        };
        success_panel.draw(&bottom, xmax)?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// One chart of the curve: a training series (blue) and the evaluations (red) against steps.
struct Panel {
    caption: &'static str,
    y: std::ops::Range<f32>,
    training: Vec<(f32, f32)>,
    training_label: &'static str,
    evaluation: Vec<(f32, f32)>,
}

impl Panel {
    fn draw<DB: plotters::prelude::DrawingBackend>(
        self,
        area: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
        xmax: f32,
    ) -> Result<()> {
        use plotters::prelude::*;
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
        let mut c = ChartBuilder::on(area)
            .caption(self.caption, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0f32..xmax, self.y)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("environment steps")
            .draw()
            .map_err(e)?;
        for (points, colour, label) in [
            (self.training, BLUE, self.training_label),
            (self.evaluation, RED, "deterministic evaluation"),
        ] {
            c.draw_series(LineSeries::new(points, colour.stroke_width(2)))
                .map_err(e)?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
                });
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sac::train::{EpisodeRow, EvalRow};

    #[test]
    fn draws_both_panels_with_their_labels() {
        let mut st = TrainState {
            step: 3000,
            ..TrainState::default()
        };
        for i in 0..30 {
            st.curve.push(EpisodeRow {
                step: 100 * (i + 1),
                ret: (i as f32).sin() * 10.0 + i as f32,
                success: Some(i % 3 == 0),
            });
        }
        for i in 0..3 {
            st.evals.push(EvalRow {
                step: 1000 * (i + 1),
                mean_return: 5.0 * i as f32,
                success_rate: Some(0.25 * i as f32),
            });
        }
        let path = std::env::temp_dir().join(format!("sac-curve-{}.svg", std::process::id()));
        plot_curve(&path, &SacConfig::default(), &st).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        if let Ok(keep) = std::env::var("SAC_CURVE_KEEP") {
            std::fs::copy(&path, keep).unwrap();
        }
        std::fs::remove_file(&path).unwrap();
        for text in [
            "SAC return",
            "success rate",
            "training episodes (mean of 10)",
            "training episodes (mean of 20)",
            "deterministic evaluation",
        ] {
            assert!(svg.contains(text), "{text}");
        }
    }
}
