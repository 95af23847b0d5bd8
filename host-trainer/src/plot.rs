//! Dependency-free SVG line plots (loss curves, reward traces): one polyline per series, linear
//! axes with min/max tick labels, a legend. Non-finite points are skipped.

use std::fmt::Write;

const W: f64 = 640.0;
const H: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 150.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;
const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];

/// One named line; point i is drawn at x = i (e.g. the epoch or the control step).
#[derive(Debug, Clone, PartialEq)]
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// y values.
    pub values: &'a [f64],
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// An SVG document plotting `series` against their index.
pub fn line_plot_svg(title: &str, x_label: &str, y_label: &str, series: &[Series<'_>]) -> String {
    let finite = series
        .iter()
        .flat_map(|s| s.values.iter().copied())
        .filter(|v| v.is_finite());
    let (mut lo, mut hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        (lo, hi) = (lo - 0.5, hi + 0.5);
    }
    let n_max = series.iter().map(|s| s.values.len()).max().unwrap_or(0);
    let x_span = (n_max.max(2) - 1) as f64;
    let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
    let px = |i: usize| LEFT + pw * i as f64 / x_span;
    let py = |v: f64| TOP + ph * (1.0 - (v - lo) / (hi - lo));

    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {W} {H}" width="{W}" height="{H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = write!(svg, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
    let _ = write!(
        svg,
        r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        W / 2.0,
        escape(title)
    );
    let _ = write!(
        svg,
        "<path d=\"M{LEFT} {TOP} V{} H{}\" fill=\"none\" stroke=\"black\"/>",
        TOP + ph,
        LEFT + pw
    );
    for (v, anchor_y) in [(lo, TOP + ph), (hi, TOP)] {
        let _ = write!(
            svg,
            r#"<text x="{}" y="{}" text-anchor="end">{:.4}</text>"#,
            LEFT - 6.0,
            anchor_y + 4.0,
            v
        );
    }
    let _ = write!(
        svg,
        r#"<text x="{LEFT}" y="{}" text-anchor="middle">0</text><text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        TOP + ph + 16.0,
        LEFT + pw,
        TOP + ph + 16.0,
        n_max.saturating_sub(1)
    );
    let _ = write!(
        svg,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        LEFT + pw / 2.0,
        H - 12.0,
        escape(x_label)
    );
    let _ = write!(
        svg,
        r#"<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{}</text>"#,
        TOP + ph / 2.0,
        TOP + ph / 2.0,
        escape(y_label)
    );
    for (k, s) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let points: Vec<String> = s
            .values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, v)| format!("{:.2},{:.2}", px(i), py(*v)))
            .collect();
        let _ = write!(
            svg,
            r#"<polyline fill="none" stroke="{colour}" stroke-width="1.8" points="{}"/>"#,
            points.join(" ")
        );
        let ly = TOP + 16.0 * k as f64 + 8.0;
        let _ = write!(
            svg,
            r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{colour}" stroke-width="3"/><text x="{}" y="{}">{}</text>"#,
            LEFT + pw + 10.0,
            LEFT + pw + 30.0,
            LEFT + pw + 36.0,
            ly + 4.0,
            escape(s.name)
        );
    }
    svg.push_str("</svg>\n");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coords(svg: &str) -> Vec<(f64, f64)> {
        svg.split("points=\"")
            .skip(1)
            .flat_map(|p| p.split('"').next().unwrap_or("").split(' '))
            .filter(|p| !p.is_empty())
            .map(|p| {
                let (x, y) = p.split_once(',').unwrap();
                (x.parse().unwrap(), y.parse().unwrap())
            })
            .collect()
    }

    #[test]
    fn draws_every_finite_point_inside_the_plot_area() {
        let train = [3.0, 2.0, 1.5, f64::NAN, 1.0];
        let val = [3.5, 2.5, 2.0];
        let svg = line_plot_svg(
            "AVRIL <loss>",
            "epoch",
            "loss",
            &[
                Series {
                    name: "train",
                    values: &train,
                },
                Series {
                    name: "val & more",
                    values: &val,
                },
            ],
        );
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 2);
        let pts = coords(&svg);
        assert_eq!(pts.len(), 4 + 3, "NaN skipped");
        for (x, y) in &pts {
            assert!(
                (LEFT..=W - RIGHT).contains(x) && (TOP..=H - BOTTOM).contains(y),
                "{x},{y}"
            );
        }
        // The highest value is drawn at the top, the lowest at the bottom.
        assert!(pts.iter().any(|p| (p.1 - TOP).abs() < 0.01));
        assert!(pts.iter().any(|p| (p.1 - (H - BOTTOM)).abs() < 0.01));
        assert!(svg.contains("AVRIL &lt;loss&gt;") && svg.contains("val &amp; more"));
    }

    #[test]
    fn degenerate_inputs_still_give_a_document() {
        let flat = [1.0; 4];
        for s in [
            line_plot_svg("t", "x", "y", &[]),
            line_plot_svg(
                "t",
                "x",
                "y",
                &[Series {
                    name: "c",
                    values: &flat,
                }],
            ),
            line_plot_svg(
                "t",
                "x",
                "y",
                &[Series {
                    name: "e",
                    values: &[],
                }],
            ),
        ] {
            assert!(s.starts_with("<svg") && s.contains("</svg>"));
            assert!(!s.contains("NaN") && !s.contains("inf"));
        }
    }
}
