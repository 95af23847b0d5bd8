//! Line charts as SVG text (loss curves), drawn with plotters: one line per series against its
//! index, a legend. Non-finite points split a line rather than bend it to zero.

use plotters::prelude::*;

use plotters::drawing::DrawingAreaErrorKind;

use crate::error::PngAreaError;

/// The line colours, matplotlib's tab10 with the first six in the order they always had (every
/// chart of up to six lines keeps its colours), so up to ten lines stay apart.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x7f, 0x7f, 0x7f),
    RGBColor(0xbc, 0xbd, 0x22),
    RGBColor(0x17, 0xbe, 0xcf),
];

/// One named line; point i is drawn at x = i (e.g. the epoch or the control step).
#[derive(Debug, Clone, PartialEq)]
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// y values.
    pub values: &'a [f64],
}

/// The y range of the finite values, widened when flat or empty.
fn y_range(series: &[Series<'_>]) -> (f64, f64) {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.values.iter().copied())
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * (1.0 + lo.abs()));
    (lo - pad, hi + pad)
}

/// Runs of consecutive finite points of `values`, as (index, value) pairs.
fn finite_runs(values: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = vec![Vec::new()];
    for (i, v) in values.iter().enumerate() {
        match (v.is_finite(), runs.last_mut()) {
            (true, Some(run)) => run.push((i as f64, *v)),
            (false, Some(run)) if !run.is_empty() => runs.push(Vec::new()),
            _ => {}
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// The chart's size in pixels (SVG user units).
const SIZE: (u32, u32) = (640, 400);

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let n = series.iter().map(|s| s.values.len()).max().unwrap_or(0);
    let (lo, hi) = y_range(series);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..(n.max(2) - 1) as f64, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()?;
    for (k, s) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        for (r, run) in finite_runs(s.values).into_iter().enumerate() {
            let drawn = chart.draw_series(LineSeries::new(run, colour.stroke_width(2)))?;
            if r == 0 {
                drawn.label(s.name).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2))
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()
}

/// An SVG document plotting `series` against their index. Text needs a registered font
/// ([`load_font`](crate::load_font)); without one the lines are still drawn.
pub fn line_plot_svg(title: &str, x_label: &str, y_label: &str, series: &[Series<'_>]) -> String {
    let _ = crate::load_font(None);
    let mut svg = String::new();
    let drawn = draw(
        SVGBackend::with_string(&mut svg, SIZE).into_drawing_area(),
        title,
        x_label,
        y_label,
        series,
    );
    if let Err(err) = drawn {
        // Keep a valid document that says why the plot is missing.
        svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"640\" height=\"40\">\
             <text x=\"10\" y=\"25\">plot failed: {}</text></svg>",
            err.to_string().replace('&', "&amp;").replace('<', "&lt;")
        );
    }
    svg
}

/// The same chart as [`line_plot_svg`], written as a PNG file at `path`, for readers that do
/// not open SVG.
pub fn line_plot_png(
    path: &std::path::Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), PngAreaError> {
    let _ = crate::load_font(None);
    draw(
        BitMapBackend::new(path, SIZE).into_drawing_area(),
        title,
        x_label,
        y_label,
        series,
    )
}

/// How a data line's stroke reads in the SVG (tests count the lines drawn by it).
pub const DATA_STROKE: &str = "stroke-width=\"2\"";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_finite_run_and_a_legend_entry_per_series() {
        let a = [3.0, 2.0, 1.5, 1.2];
        let b = [f64::NAN, 2.5, f64::INFINITY, 1.0, 0.9];
        let svg = line_plot_svg(
            "loss",
            "epoch",
            "loss",
            &[
                Series {
                    name: "train",
                    values: &a,
                },
                Series {
                    name: "val",
                    values: &b,
                },
            ],
        );
        assert!(svg.starts_with("<svg"), "{svg}");
        assert!(svg.contains("train") && svg.contains("val"));
        // Data lines are the 2-pixel strokes (axes and ticks are 1): a is one run, b is
        // [2.5] and [1.0, 0.9], plus one legend sample per series.
        assert_eq!(svg.matches(DATA_STROKE).count(), 1 + 2 + 2, "{svg}");
    }

    #[test]
    fn finite_runs_split_at_non_finite_points() {
        let r = finite_runs(&[f64::NAN, 1.0, 2.0, f64::NAN, f64::NAN, 3.0]);
        assert_eq!(r, vec![vec![(1.0, 1.0), (2.0, 2.0)], vec![(5.0, 3.0)]]);
        assert!(finite_runs(&[f64::NAN]).is_empty());
    }

    #[test]
    fn degenerate_inputs_still_give_a_document() {
        for values in [&[][..], &[f64::NAN][..], &[1.0][..], &[2.0, 2.0][..]] {
            let svg = line_plot_svg("t", "x", "y", &[Series { name: "s", values }]);
            assert!(
                svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
                "{svg}"
            );
        }
        assert_eq!(y_range(&[]), (0.0, 1.0));
        let (lo, hi) = y_range(&[Series {
            name: "s",
            values: &[2.0, 2.0],
        }]);
        assert!(lo < 2.0 && hi > 2.0);
    }
}
