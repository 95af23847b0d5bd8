//! The paper's figures, drawn with plotters from this run's numbers, each as SVG and PNG:
//! - Fig. 5: AUC_a box plots over rounds, methods × task × fault kind, coloured by the number
//!   of faulty joints;
//! - Fig. 6: the prior ablation, AVRIL with the Beta prior against N(0, 1), per task and kind;
//! - Fig. 3: R_AVRIL over the steps of a normal and a faulty episode from the same seed, the
//!   injection step marked.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::evaluate::{Method, RewardTrace};
use super::tables::Key;
use crate::collect::FAULT_KINDS;
use crate::error::FigureError;
use plotting::{FontError, PngAreaError, SvgAreaError};

const JOINT_COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
];

fn font() -> Result<(), FontError> {
    static ONCE: std::sync::OnceLock<Result<(), FontError>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| plotting::load_font(None)).clone()
}

type SvgDraw<'a> = &'a dyn Fn(DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), SvgAreaError>;
type PngDraw<'a> = &'a dyn Fn(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PngAreaError>;

/// Draws into `<stem>.svg` and `<stem>.png` (the same drawing on both backends); returns the
/// files written.
fn both(
    stem: &Path,
    size: (u32, u32),
    svg: SvgDraw<'_>,
    png: PngDraw<'_>,
) -> Result<Vec<PathBuf>, FigureError> {
    font()?;
    let s = stem.with_extension("svg");
    let p = stem.with_extension("png");
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE)?;
        svg(root.clone())?;
        root.present()?;
    }
    sim_host::atomic_file::write_atomic(&s, text).map_err(|e| FigureError::write(&s, e))?;
    // plotters encodes the PNG itself, into a path: draw beside the target, then rename, so a
    // reader never sees half a picture.
    let tmp = stem.with_extension(format!("tmp-{}.png", std::process::id()));
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE)?;
        png(root.clone())?;
        root.present()?;
    }
    std::fs::rename(&tmp, &p).map_err(|e| FigureError::write(&p, e))?;
    Ok(vec![s, p])
}

/// Box-plot statistics: quartiles (linear interpolation) and Tukey whiskers (the most extreme
/// values within 1.5 IQR of the box).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxStats {
    /// Lower whisker.
    pub lo: f32,
    /// First quartile.
    pub q1: f32,
    /// Median.
    pub median: f32,
    /// Third quartile.
    pub q3: f32,
    /// Upper whisker.
    pub hi: f32,
}

impl BoxStats {
    /// The statistics of `v` (`None` if empty).
    pub fn of(v: &[f64]) -> Option<BoxStats> {
        if v.is_empty() {
            return None;
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| {
            let pos = p * (s.len() - 1) as f64;
            let (i, f) = (pos.floor() as usize, pos - pos.floor());
            s[i] + (s[(i + 1).min(s.len() - 1)] - s[i]) * f
        };
        let (q1, q3) = (q(0.25), q(0.75));
        let iqr = q3 - q1;
        let lo = s
            .iter()
            .copied()
            .find(|x| *x >= q1 - 1.5 * iqr)
            .unwrap_or(q1);
        let hi = s
            .iter()
            .rev()
            .copied()
            .find(|x| *x <= q3 + 1.5 * iqr)
            .unwrap_or(q3);
        Some(BoxStats {
            lo: lo as f32,
            q1: q1 as f32,
            median: q(0.5) as f32,
            q3: q3 as f32,
            hi: hi as f32,
        })
    }
}

fn y_range(values: impl Iterator<Item = f64>) -> (f32, f32) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let lo = (lo - 0.05).clamp(0.0, 0.45);
    let hi = (hi + 0.05).clamp(0.55, 1.0);
    (lo as f32, hi as f32)
}

type Values = BTreeMap<Key, Vec<f64>>;
type Getter<'a> = Box<dyn Fn(Method) -> Option<Vec<f64>> + 'a>;

fn boxes_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    methods: &[Method],
    groups: &[(String, RGBColor, Getter<'_>)],
    y: (f32, f32),
    legend: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let n = methods.len() as f32;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(44)
        .build_cartesian_2d(-0.5f32..(n - 0.5), y.0..y.1)?;
    let labels: Vec<&str> = methods.iter().map(|m| m.label()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(methods.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let r = x.round();
            if (x - r).abs() < 1e-3 && r >= 0.0 {
                labels
                    .get(r as usize)
                    .map_or(String::new(), |s| s.to_string())
            } else {
                String::new()
            }
        })
        .y_desc("AUC_a")
        .draw()?;
    chart.draw_series(LineSeries::new(
        [(-0.5f32, 0.5f32), (n - 0.5, 0.5)],
        BLACK.mix(0.3),
    ))?;
    let k = groups.len() as f32;
    let step = 0.8 / k;
    for (gi, (name, colour, get)) in groups.iter().enumerate() {
        let offset = -0.4 + step * (gi as f32 + 0.5);
        let colour = *colour;
        let half = step * 0.35;
        let mut elems: Vec<PathElement<(f32, f32)>> = Vec::new();
        let mut rects: Vec<Rectangle<(f32, f32)>> = Vec::new();
        for (mi, m) in methods.iter().enumerate() {
            let Some(v) = get(*m) else { continue };
            let Some(b) = BoxStats::of(&v) else { continue };
            let x = mi as f32 + offset;
            rects.push(Rectangle::new(
                [(x - half, b.q1), (x + half, b.q3)],
                colour.mix(0.35).filled(),
            ));
            rects.push(Rectangle::new(
                [(x - half, b.q1), (x + half, b.q3)],
                colour.stroke_width(2),
            ));
            let st = colour.stroke_width(2);
            elems.push(PathElement::new(
                vec![(x - half, b.median), (x + half, b.median)],
                BLACK.stroke_width(2),
            ));
            elems.push(PathElement::new(vec![(x, b.q3), (x, b.hi)], st));
            elems.push(PathElement::new(vec![(x, b.q1), (x, b.lo)], st));
            elems.push(PathElement::new(
                vec![(x - half / 2.0, b.hi), (x + half / 2.0, b.hi)],
                st,
            ));
            elems.push(PathElement::new(
                vec![(x - half / 2.0, b.lo), (x + half / 2.0, b.lo)],
                st,
            ));
        }
        chart.draw_series(elems)?;
        let series = chart.draw_series(rects)?;
        if legend {
            series.label(name.clone()).legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
            });
        }
    }
    if legend {
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    }
    Ok(())
}

/// The figures' legend box: white, framed, 13 px labels.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    at: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(at)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 13))
        .draw()
}

/// The tasks present in `v`, in key order.
fn tasks(v: &Values) -> Vec<String> {
    let mut t: Vec<String> = v.keys().map(|k| k.0.clone()).collect();
    t.dedup();
    t
}

fn fig5<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    v: &Values,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let y = y_range(v.values().flatten().copied());
    let names = tasks(v);
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| v.keys().any(|k| k.2 == *m))
        .collect();
    let panels = root.split_evenly((names.len().max(1), 2));
    for (i, area) in panels.iter().enumerate() {
        let Some(task) = names.get(i / 2).map(String::as_str) else {
            break;
        };
        let kind = FAULT_KINDS[i % 2];
        let groups: Vec<(String, RGBColor, Getter<'_>)> = (1..=3)
            .map(|nj: usize| {
                let get = move |m: Method| {
                    v.get(&(task.to_string(), kind.name().to_string(), m, nj.to_string()))
                        .cloned()
                };
                (
                    format!("{nj} faulty joint{}", if nj > 1 { "s" } else { "" }),
                    JOINT_COLOURS[nj - 1],
                    Box::new(get) as Getter<'_>,
                )
            })
            .collect();
        boxes_panel(
            area,
            &format!("{task}, {}", kind.name().replace('_', "-")),
            &methods,
            &groups,
            y,
            i == 0,
        )?;
    }
    Ok(())
}

fn fig6<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    v: &Values,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let methods = [Method::AvrilBeta, Method::AvrilNormal];
    let y = y_range(
        v.iter()
            .filter(|(k, _)| methods.contains(&k.2) && k.3 == "all")
            .flat_map(|(_, x)| x.iter().copied()),
    );
    let names = tasks(v);
    let panels = root.split_evenly((1, names.len().max(1)));
    for (i, area) in panels.iter().enumerate() {
        let Some(task) = names.get(i).map(String::as_str) else {
            break;
        };
        let groups: Vec<(String, RGBColor, Getter<'_>)> = FAULT_KINDS
            .iter()
            .enumerate()
            .map(|(ki, &kind)| {
                let get = move |m: Method| {
                    v.get(&(
                        task.to_string(),
                        kind.name().to_string(),
                        m,
                        "all".to_string(),
                    ))
                    .cloned()
                };
                (
                    kind.name().replace('_', "-"),
                    [RGBColor(214, 39, 40), RGBColor(148, 103, 189)][ki],
                    Box::new(get) as Getter<'_>,
                )
            })
            .collect();
        boxes_panel(
            area,
            &format!("{task}: reward prior"),
            &methods,
            &groups,
            y,
            i == 0,
        )?;
    }
    Ok(())
}

fn fig3<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    traces: &[(String, RewardTrace)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let panels = root.split_evenly((1, traces.len().max(1)));
    for ((task, tr), area) in traces.iter().zip(panels.iter()) {
        let n = tr.normal.len().max(tr.faulty.len()).max(2);
        let all = tr.normal.iter().chain(&tr.faulty).copied();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in all {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() || hi <= lo {
            lo = 0.0;
            hi = 1.0;
        }
        let pad = (hi - lo) * 0.08;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{task}: R_AVRIL, seed {}, {} on joint(s) {:?} from step {}",
                    tr.seed,
                    tr.kind.name().replace('_', "-"),
                    tr.joints.iter().map(|j| j + 1).collect::<Vec<_>>(),
                    tr.injection_step
                ),
                ("sans-serif", 14),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..(n - 1) as f64, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("control step")
            .y_desc("reward (posterior mean)")
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                tr.normal.iter().enumerate().map(|(t, &r)| (t as f64, r)),
                BLUE.stroke_width(2),
            ))?
            .label("normal")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                tr.faulty.iter().enumerate().map(|(t, &r)| (t as f64, r)),
                RED.stroke_width(2),
            ))?
            .label("faulty")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED.stroke_width(2)));
        let t0 = f64::from(tr.injection_step);
        chart
            .draw_series(DashedLineSeries::new(
                [(t0, lo - pad), (t0, hi + pad)],
                5,
                4,
                BLACK.mix(0.6).stroke_width(1),
            ))?
            .label("injection")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.mix(0.6)));
        draw_legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    }
    Ok(())
}

/// Fig. 5 into `<dir>/fig5_auc_boxplot.{svg,png}`.
pub fn write_fig5(dir: &Path, v: &Values) -> Result<Vec<PathBuf>, FigureError> {
    both(
        &dir.join("fig5_auc_boxplot"),
        (2000, 450 * tasks(v).len().max(1) as u32),
        &|r| fig5(r, v),
        &|r| fig5(r, v),
    )
}

/// Fig. 6 into `<dir>/fig6_prior_ablation.{svg,png}`.
pub fn write_fig6(dir: &Path, v: &Values) -> Result<Vec<PathBuf>, FigureError> {
    both(
        &dir.join("fig6_prior_ablation"),
        (500 * tasks(v).len().max(1) as u32, 450),
        &|r| fig6(r, v),
        &|r| fig6(r, v),
    )
}

/// Fig. 3 into `<dir>/fig3_reward_trace.{svg,png}`, one panel per task.
pub fn write_fig3(
    dir: &Path,
    traces: &[(String, RewardTrace)],
) -> Result<Vec<PathBuf>, FigureError> {
    if traces.is_empty() {
        return Ok(Vec::new());
    }
    both(
        &dir.join("fig3_reward_trace"),
        (600 * traces.len() as u32, 420),
        &|r| fig3(r, traces),
        &|r| fig3(r, traces),
    )
}

/// One task's curves of a severity figure: per method, (severity value, mean AUC_a) points.
#[derive(Debug, Clone, Default)]
pub struct SeverityPanel {
    /// Task.
    pub task: String,
    /// Per method, its points in value order.
    pub curves: Vec<(Method, Vec<(f64, f64)>)>,
}

/// A colour per method from the shared tab10 palette, so a method keeps its colour across
/// figures: the proposed method red, its nearest rival (the k-NN distance) blue.
fn method_colour(m: Method) -> RGBColor {
    plotting::PALETTE[match m {
        Method::Knn => 0,
        Method::AvrilBeta => 1,
        Method::Mahalanobis => 2,
        Method::AvrilNormal => 3,
        Method::LstmAe => 5,
        Method::AvrilBetaPaper => 6,
        Method::OcSvm => 7,
        Method::OcSvmAbs => 8,
        Method::OcSvmRbf => 9,
    }]
}

fn severity<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_desc: &str,
    panels: &[SeverityPanel],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let points = || {
        panels
            .iter()
            .flat_map(|p| p.curves.iter().flat_map(|c| &c.1))
    };
    let y = y_range(points().map(|p| p.1));
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points() {
        lo = lo.min(p.0);
        hi = hi.max(p.0);
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (i, (p, area)) in panels.iter().zip(areas.iter()).enumerate() {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{}, {title}", p.task), ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d((lo - pad)..(hi + pad), y.0..y.1)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("AUC_a")
            .draw()?;
        chart.draw_series(LineSeries::new(
            [(lo - pad, 0.5f32), (hi + pad, 0.5f32)],
            BLACK.mix(0.3),
        ))?;
        // AVRIL Beta last and wider, so no baseline's line hides it.
        let mut curves: Vec<&(Method, Vec<(f64, f64)>)> = p.curves.iter().collect();
        curves.sort_by_key(|c| c.0 == Method::AvrilBeta);
        for (m, pts) in curves {
            let colour = method_colour(*m);
            let width = if *m == Method::AvrilBeta { 3 } else { 2 };
            let xy: Vec<(f64, f32)> = pts.iter().map(|&(x, a)| (x, a as f32)).collect();
            let series = chart.draw_series(LineSeries::new(
                xy.iter().copied(),
                colour.stroke_width(width),
            ))?;
            if i == 0 {
                series.label(m.label()).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(width))
                });
            }
            chart.draw_series(xy.iter().map(|&c| Circle::new(c, 3, colour.filled())))?;
        }
        if i == 0 {
            draw_legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        }
    }
    Ok(())
}

/// A severity sweep's figure into `<stem>.{svg,png}`: AUC_a against the swept value, a line
/// per method, a panel per task, chance (0.5) marked.
pub fn write_severity(
    stem: &Path,
    title: &str,
    x_desc: &str,
    panels: &[SeverityPanel],
) -> Result<Vec<PathBuf>, FigureError> {
    both(
        stem,
        (600 * panels.len().max(1) as u32, 450),
        &|r| severity(r, title, x_desc, panels),
        &|r| severity(r, title, x_desc, panels),
    )
}
