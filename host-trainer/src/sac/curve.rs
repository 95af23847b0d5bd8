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
    let _ = sim_host::plot::load_font(None);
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
    let e = |e: DrawingAreaErrorKind<std::io::Error>| anyhow::anyhow!("{e}");
    let mut c = ChartBuilder::on(&top)
        .caption("SAC return", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0f32..xmax, lo..hi)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("environment steps")
        .draw()
        .map_err(e)?;
    c.draw_series(LineSeries::new(
        st.curve.iter().zip(&sm).map(|(r, v)| (r.step as f32, *v)),
        BLUE.stroke_width(2),
    ))
    .map_err(e)?
    .label("training episodes (mean of 10)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(2)));
    c.draw_series(LineSeries::new(
        st.evals.iter().map(|r| (r.step as f32, r.mean_return)),
        RED.stroke_width(2),
    ))
    .map_err(e)?
    .label("deterministic evaluation")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    let succ: Vec<f32> = st
        .curve
        .iter()
        .map(|r| r.success.unwrap_or(false) as u8 as f32)
        .collect();
    if st.curve.iter().any(|r| r.success.is_some()) {
        let ss = moving(&succ, 20);
        let mut c = ChartBuilder::on(&bottom)
            .caption("success rate", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0f32..xmax, 0f32..1.05f32)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("environment steps")
            .draw()
            .map_err(e)?;
        c.draw_series(LineSeries::new(
            st.curve.iter().zip(&ss).map(|(r, v)| (r.step as f32, *v)),
            BLUE.stroke_width(2),
        ))
        .map_err(e)?
        .label("training episodes (mean of 20)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(2)));
        c.draw_series(LineSeries::new(
            st.evals
                .iter()
                .map(|r| (r.step as f32, r.success_rate.unwrap_or(0.0))),
            RED.stroke_width(2),
        ))
        .map_err(e)?
        .label("deterministic evaluation")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}
