//! `host-trainer visibility`: how much each fault of a collection changes what the detector
//! sees within the paper's 3-step horizon, against the same episode without it
//! ([`host_trainer::visibility`]), and, given a pipeline run on that collection, each method's
//! detection rate by how visible the fault was.
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use host_trainer::collect::{default_threads, set_path};
use host_trainer::csv_text::{self, Shortest};
use host_trainer::dataset::read_episodes;
use host_trainer::visibility::detection::{by_bucket, read_outcomes, BucketRate, N_BUCKETS};
use host_trainer::visibility::{
    bucket_label, reach, reach_grid, replay_set, summarise, EpisodeVisibility, KindSummary,
    Measure, Scales, BUCKET_EDGES, LAGS,
};
use serde::Serialize;
use sim_host::{FaultKind, Task};

/// Arguments of `visibility`.
#[derive(Args)]
pub struct VisibilityArgs {
    /// Collection folder (`<task>_<set>.safetensors`, what `collect` and `pipeline` write).
    #[arg(long)]
    data: PathBuf,
    /// Task(s) (default: both).
    #[arg(long, value_enum, num_args = 1..)]
    task: Vec<Task>,
    /// Fault kind(s) (default: every kind with a set in the folder).
    #[arg(long, value_parser = sim_host::cli::FaultKindParser, num_args = 1..)]
    fault: Vec<FaultKind>,
    /// Folder of the shipped policies (the controller the sets name).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// A pipeline run folder on the same collection: adds each method's detection rate by
    /// visibility (its `episode_alarm.csv` and `windows/`; the final measurement).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Per-episode false-alarm rate whose constant threshold the detections use.
    #[arg(long, default_value_t = 0.01, value_parser = super::rate)]
    rate: f64,
    /// Output folder.
    #[arg(long, default_value = "runs/visibility")]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = super::at_least_one)]
    threads: Option<usize>,
    /// Print the summary as one JSON line on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct VisibilityCsvRow<'a> {
    task: &'a str,
    fault: &'a str,
    seed: u64,
    joints: &'a str,
    injection_step: usize,
    reproduced: bool,
    success: bool,
    v_h: Shortest,
    v1: Shortest,
    v2: Shortest,
    v3: Shortest,
    v4: Shortest,
    v5: Shortest,
    dim1: usize,
    dim2: usize,
    state_v_h: Shortest,
    state_v1: Shortest,
    state_v2: Shortest,
    state_v3: Shortest,
    state_dim1: usize,
    state_dim2: usize,
}

#[derive(Serialize)]
struct Report<'a> {
    data: String,
    run: Option<String>,
    /// The run's rounds whose detections were joined.
    rounds: Vec<usize>,
    models: String,
    rate: f64,
    summaries: &'a [KindSummary],
    detection: &'a [BucketRate],
}

/// Runs `visibility`.
pub fn run(a: VisibilityArgs) -> anyhow::Result<()> {
    let tasks = if a.task.is_empty() {
        Task::ALL.to_vec()
    } else {
        a.task.clone()
    };
    let threads = a.threads.unwrap_or_else(default_threads);
    let mut rows: Vec<EpisodeVisibility> = Vec::new();
    for task in tasks {
        let normal_path = set_path(&a.data, task, None);
        let normal = read_episodes(&normal_path)
            .with_context(|| format!("the normal set {}", normal_path.display()))?;
        let scales = Scales::of(&normal.episodes());
        anyhow::ensure!(
            !normal.records.is_empty(),
            "{}: no episode",
            normal_path.display()
        );
        let kinds: Vec<FaultKind> = if a.fault.is_empty() {
            FaultKind::ALL
                .into_iter()
                .filter(|k| set_path(&a.data, task, Some(*k)).exists())
                .collect()
        } else {
            a.fault.clone()
        };
        for kind in kinds {
            let path = set_path(&a.data, task, Some(kind));
            let set = read_episodes(&path).with_context(|| format!("{}", path.display()))?;
            let pb = progress::bar(
                set.records.len() as u64,
                format!("{} {}", task.name(), kind.name()),
                "episodes",
                !a.json,
            );
            let tick = || pb.inc(1);
            let got = replay_set(task, &set, &scales, &a.models, threads, &tick)
                .with_context(|| format!("replaying {}", path.display()))?;
            pb.finish_and_clear();
            rows.extend(got);
        }
    }
    let summaries = summarise(&rows);
    let (detection, rounds) = match &a.run {
        None => (Vec::new(), Vec::new()),
        Some(run) => {
            let (window, horizon) = run_window(run)?;
            let outcomes = read_outcomes(run, a.rate, window, horizon)?;
            let mut rounds: Vec<usize> = outcomes.iter().map(|o| o.round).collect();
            rounds.sort_unstable();
            rounds.dedup();
            let detection = Measure::ALL
                .into_iter()
                .flat_map(|m| by_bucket(&rows, &outcomes, m))
                .collect();
            (detection, rounds)
        }
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}", a.out.display()))?;
    let write = |name: &str, text: String| -> anyhow::Result<()> {
        let p = a.out.join(name);
        std::fs::write(&p, text).with_context(|| format!("{}", p.display()))
    };
    write("visibility.csv", visibility_csv(&rows))?;
    reach_figures(&rows, &a.out)?;
    if !detection.is_empty() {
        let header = [
            "measure", "task", "fault", "method", "bucket", "episodes", "detected",
        ];
        write(
            "visibility_detection.csv",
            csv_text::to_string(header, &detection),
        )?;
        for (name, svg) in figures(&detection) {
            write(&name, svg)?;
        }
    }
    let text = summary_text(&summaries, &detection, a.rate);
    write("summary.txt", text.clone())?;
    // The inputs beside the results, so the folder says what it measured.
    let report = Report {
        data: a.data.display().to_string(),
        run: a.run.as_ref().map(|r| r.display().to_string()),
        rounds,
        models: a.models.display().to_string(),
        rate: a.rate,
        summaries: &summaries,
        detection: &detection,
    };
    let json = serde_json::to_string(&report)?;
    write("report.json", json.clone())?;
    if a.json {
        println!("{json}");
    } else {
        print!("{text}");
        println!("written to {}", a.out.display());
    }
    Ok(())
}

/// The run's window and alarm horizon (`[protocol] window`, `[alarm] horizon`; 3 and 3 when
/// the config leaves them out).
fn run_window(run: &std::path::Path) -> anyhow::Result<(usize, usize)> {
    let path = run.join("config.toml");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
    let v: toml::Value = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let get = |table: &str, key: &str| {
        v.get(table)
            .and_then(|t| t.get(key))
            .and_then(toml::Value::as_integer)
            .and_then(|n| usize::try_from(n).ok())
            .unwrap_or(3)
    };
    Ok((get("protocol", "window"), get("alarm", "horizon")))
}

fn visibility_csv(rows: &[EpisodeVisibility]) -> String {
    let header = [
        "task",
        "fault",
        "seed",
        "joints",
        "injection_step",
        "reproduced",
        "success",
        "v_h",
        "v1",
        "v2",
        "v3",
        "v4",
        "v5",
        "dim1",
        "dim2",
        "state_v_h",
        "state_v1",
        "state_v2",
        "state_v3",
        "state_dim1",
        "state_dim2",
    ];
    let out: Vec<VisibilityCsvRow> = rows
        .iter()
        .map(|r| VisibilityCsvRow {
            task: r.task,
            fault: r.fault,
            seed: r.seed,
            joints: &r.joints,
            injection_step: r.injection_step,
            reproduced: r.reproduced,
            success: r.success,
            v_h: Shortest(r.horizon_on(Measure::Observation)),
            v1: Shortest(r.lags[0]),
            v2: Shortest(r.lags[1]),
            v3: Shortest(r.lags[2]),
            v4: Shortest(r.lags[3]),
            v5: Shortest(r.lags[4]),
            dim1: r.dims[0],
            dim2: r.dims[1],
            state_v_h: Shortest(r.horizon_on(Measure::State)),
            state_v1: Shortest(r.state_lags[0]),
            state_v2: Shortest(r.state_lags[1]),
            state_v3: Shortest(r.state_lags[2]),
            state_dim1: r.state_dims[0],
            state_dim2: r.state_dims[1],
        })
        .collect();
    csv_text::to_string(header, out)
}

fn fmt_q(q: Option<f64>) -> String {
    q.map_or_else(|| "-".into(), |v| format!("{v:.3}"))
}

/// The detection cell of one measure × task × kind × method × bucket.
fn cell<'a>(
    detection: &'a [BucketRate],
    key: (&str, &str, &str, &str),
    bucket: &str,
) -> Option<&'a BucketRate> {
    detection.iter().find(|d| {
        (
            d.measure,
            d.task.as_str(),
            d.fault.as_str(),
            d.method.as_str(),
        ) == key
            && d.bucket == bucket
    })
}

/// The distinct (measure, task, kind, method) keys of `detection`, in its order.
fn detection_keys(detection: &[BucketRate]) -> Vec<(&str, &str, &str, &str)> {
    let mut keys: Vec<(&str, &str, &str, &str)> = detection
        .iter()
        .map(|d| {
            (
                d.measure,
                d.task.as_str(),
                d.fault.as_str(),
                d.method.as_str(),
            )
        })
        .collect();
    keys.dedup();
    keys
}

fn summary_text(summaries: &[KindSummary], detection: &[BucketRate], rate: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Fault visibility: v_k = max_i |x_fault[t0+k]_i - x_none[t0+k]_i| / s_i (s_i: the normal \
         set's spread), v_h = max(v1, v2), what a 3-step horizon can see ({LAGS} lags kept); on \
         the observation o_t, and (state) on (o_t, its first and second differences)."
    );
    let _ = writeln!(
        s,
        "{:<6} {:<20} {:>4} {:>6} {:>24}  {:>23}  {:>23}  {:>23}  share of v_h below {:?}: o_t | state",
        "task",
        "fault",
        "n",
        "repro",
        "failed (v<1: o_t, state)",
        "v1 q10/q50/q90",
        "v2 q10/q50/q90",
        "v3 q10/q50/q90",
        BUCKET_EDGES
    );
    let join = |v: &[f64]| {
        v.iter()
            .map(|v| format!("{v:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for k in summaries {
        let q = |i: usize| {
            format!(
                "{}/{}/{}",
                fmt_q(k.quantiles[i][0]),
                fmt_q(k.quantiles[i][1]),
                fmt_q(k.quantiles[i][2])
            )
        };
        let _ = writeln!(
            s,
            "{:<6} {:<20} {:>4} {:>6} {:>24}  {:>23}  {:>23}  {:>23}  {} | {}",
            k.task,
            k.fault,
            k.n,
            k.reproduced,
            format!(
                "{} ({}, {})",
                k.failed, k.failed_below_one, k.state_failed_below_one
            ),
            q(0),
            q(1),
            q(2),
            join(&k.share_below),
            join(&k.state_share_below)
        );
    }
    let header: Vec<String> = (0..N_BUCKETS).map(bucket_label).collect();
    let mut last_measure = "";
    for key in detection_keys(detection) {
        let (measure, task, fault, method) = key;
        if measure != last_measure {
            last_measure = measure;
            let _ = writeln!(
                s,
                "\nDetected within the horizon at the run's constant {rate} per-episode threshold, \
                 by the bucket of v_h on the {measure} (episodes in the bucket; rate over rounds):"
            );
            let _ = writeln!(
                s,
                "{:<6} {:<20} {:<18} {}",
                "task",
                "fault",
                "method",
                header
                    .iter()
                    .map(|h| format!("{h:>16}"))
                    .collect::<String>()
            );
        }
        let cells: String = header
            .iter()
            .map(|h| {
                cell(detection, key, h).map_or_else(
                    || format!("{:>16}", "-"),
                    |d| format!("{:>16}", format!("{:.2} ({})", d.detected, d.episodes)),
                )
            })
            .collect();
        let _ = writeln!(s, "{task:<6} {fault:<20} {method:<18} {cells}");
    }
    s
}

/// One figure per task (SVG and PNG): for each kind, the share of its failing faults whose
/// acceleration state moves by at least x normal spreads within the horizon, x on a log grid.
fn reach_figures(rows: &[EpisodeVisibility], out: &std::path::Path) -> anyhow::Result<()> {
    let grid = reach_grid();
    let mut pairs: Vec<(&str, &str)> = Vec::new();
    for r in rows {
        if !pairs.contains(&(r.task, r.fault)) {
            pairs.push((r.task, r.fault));
        }
    }
    let mut tasks: Vec<&str> = pairs.iter().map(|p| p.0).collect();
    tasks.dedup();
    for task in tasks {
        let curves: Vec<(&str, Vec<f64>)> = pairs
            .iter()
            .filter(|p| p.0 == task)
            .filter_map(|&(_, fault)| {
                reach(rows, task, fault, Measure::State, &grid).map(|c| (fault, c))
            })
            .collect();
        let series: Vec<plotting::Series> = curves
            .iter()
            .map(|(name, values)| plotting::Series { name, values })
            .collect();
        let title = format!("{task}: failing faults visible within 3 steps");
        let x_label = "i: at least 10^(-2 + i/10) normal spreads (i = 20: one spread)";
        let y_label = "share of failing faults";
        let svg = out.join(format!("visibility_reach_{task}.svg"));
        let svg_text = plotting::line_plot_svg(&title, x_label, y_label, &series);
        std::fs::write(&svg, svg_text).with_context(|| format!("{}", svg.display()))?;
        let png = svg.with_extension("png");
        plotting::line_plot_png(&png, &title, x_label, y_label, &series)
            .map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
    }
    Ok(())
}

/// One SVG per measure × task × kind: each method's detection rate against the v_h bucket.
fn figures(detection: &[BucketRate]) -> Vec<(String, String)> {
    let keys = detection_keys(detection);
    let mut panels: Vec<(&str, &str, &str)> = keys.iter().map(|k| (k.0, k.1, k.2)).collect();
    panels.dedup();
    panels
        .into_iter()
        .map(|(measure, task, fault)| {
            let methods: Vec<&str> = keys
                .iter()
                .filter(|k| (k.0, k.1, k.2) == (measure, task, fault))
                .map(|k| k.3)
                .collect();
            let values: Vec<Vec<f64>> = methods
                .iter()
                .map(|m| {
                    (0..N_BUCKETS)
                        .map(|b| {
                            cell(detection, (measure, task, fault, m), &bucket_label(b))
                                .map_or(f64::NAN, |d| d.detected)
                        })
                        .collect()
                })
                .collect();
            let series: Vec<plotting::Series> = methods
                .iter()
                .zip(&values)
                .map(|(name, values)| plotting::Series { name, values })
                .collect();
            let svg = plotting::line_plot_svg(
                &format!("{task} {fault}: detected within 3 steps by visibility on the {measure}"),
                "v_h bucket: 0 = [0, 0.1), 1 = [0.1, 0.25), 2 = [0.25, 0.5), 3 = [0.5, 1), 4 = [1, inf)",
                "share detected",
                &series,
            );
            (format!("visibility_{measure}_{task}_{fault}.svg"), svg)
        })
        .collect()
}
