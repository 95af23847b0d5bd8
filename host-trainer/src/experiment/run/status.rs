//! What a pipeline run folder holds so far, finished or still running (`host-trainer status`):
//! the selection's finished units and choices, the finished rounds, and the run's tables over
//! those rounds. It reads `config.toml` and `rounds/` only and writes nothing, so it can watch a
//! paper-profile run that takes hours while it runs.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use sim_host::FaultKind;

use super::resume::{load_record, RoundRecord, SelectionFile};
use super::selection_report;
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::{EpisodeAlarmEntry, ThresholdShape, EPISODE_FAR};
use crate::experiment::selection::SelectionRecord;
use crate::experiment::tables::{self, OperatingPoint, Stats, SummaryRow};
use crate::method::Method;

/// A run folder's state.
#[derive(Debug, Clone, Serialize)]
pub struct RunStatus {
    /// The folder.
    pub run_dir: PathBuf,
    /// Its configuration (`config.toml`).
    pub config: PipelineConfig,
    /// Selection units finished and kept (`rounds/selection/`), while the selection runs.
    pub selection_units: usize,
    /// The selection's records, once it has finished (`rounds/selection.json`).
    pub selection: Vec<SelectionRecord>,
    /// The rounds finished (`rounds/round<r>.json`), in order.
    pub rounds: Vec<usize>,
    /// Whether the whole run has finished (`results.json`).
    pub finished: bool,
    /// The summary over the finished rounds.
    pub summary: Vec<SummaryRow>,
    /// The per-episode operating points of the finished rounds.
    pub episode_alarm: Vec<EpisodeAlarmEntry>,
}

/// Reads a run folder's state. Refuses a folder without `config.toml`, and round or selection
/// records written for another configuration than the folder's.
pub fn run_status(run_dir: &Path) -> Result<RunStatus, ExperimentError> {
    let config_path = run_dir.join("config.toml");
    let text =
        std::fs::read_to_string(&config_path).map_err(|e| ExperimentError::io(&config_path, e))?;
    let config = PipelineConfig::merge_toml(&PipelineConfig::paper(), &text)?;
    let key = super::resume_key(&config);
    let rounds_dir = run_dir.join("rounds");
    let selection_units = count_json(&rounds_dir.join("selection"))?;
    let selection_key = super::selection_key(&config);
    let selection = load_record(
        &rounds_dir.join("selection.json"),
        &selection_key,
        |f: &SelectionFile| &f.config,
    )?
    .map_or_else(Vec::new, |f| f.records);
    let (mut auc, mut alarm, mut episode_alarm, mut rounds) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let planned = config.protocol.first_round..config.protocol.first_round + config.protocol.rounds;
    for r in planned {
        let path = rounds_dir.join(format!("round{r:02}.json"));
        let Some(rec) = load_record(&path, &key, |r: &RoundRecord| &r.config)? else {
            continue;
        };
        auc.extend(rec.auc);
        alarm.extend(rec.alarm);
        episode_alarm.extend(rec.episode_alarm);
        rounds.push(r);
    }
    Ok(RunStatus {
        run_dir: run_dir.to_path_buf(),
        finished: run_dir.join("results.json").exists(),
        summary: tables::summarise(&auc, &alarm),
        config,
        selection_units,
        selection,
        rounds,
        episode_alarm,
    })
}

/// The printed state: the stage, then the run's own tables over the finished rounds.
pub fn status_report(s: &RunStatus) -> String {
    let p = &s.config.protocol;
    let mut out = format!(
        "{}: profile {:?}, {} episodes per set, sensor {:?}\n",
        s.run_dir.display(),
        s.config.profile,
        s.config.collect.episodes,
        s.config.collect.sensor
    );
    let _ = writeln!(
        out,
        "selection: {}",
        match (s.config.selection.enabled, s.selection.is_empty()) {
            (false, _) => "off (every method as configured)".to_string(),
            (true, true) => format!(
                "running or not started, {} units finished",
                s.selection_units
            ),
            (true, false) => format!("finished, {} choices", s.selection.len()),
        }
    );
    let _ = writeln!(
        out,
        "rounds: {} of {} finished{}{}",
        s.rounds.len(),
        p.rounds,
        span(&s.rounds),
        if s.finished {
            "; the run has finished (results.json)"
        } else {
            ""
        }
    );
    out.push_str(&selection_report(&s.selection));
    if !s.rounds.is_empty() {
        out.push_str(&format!("\nover the {} finished rounds:\n", s.rounds.len()));
        out.push_str(&tables::summary_table(&s.summary, s.config.alarm.horizon));
        out.push_str(&tables::episode_alarm_table(
            &s.episode_alarm,
            s.config.alarm.horizon,
        ));
    }
    out
}

/// The finished rounds' tables as Markdown: AUC_a (mean ± sd over the rounds, all faulty
/// joints; the best of each row in bold) and the detections within the horizon at the 1 %
/// per-episode false-alarm rate (mean share, realised rate, median delay), one column per
/// method.
pub fn status_markdown(s: &RunStatus) -> String {
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| s.summary.iter().any(|r| r.method == *m))
        .collect();
    let combos: Vec<(String, FaultKind)> = {
        let mut c: Vec<(String, FaultKind)> = s
            .summary
            .iter()
            .filter(|r| r.joints == "all")
            .map(|r| (r.task.clone(), r.fault))
            .collect();
        c.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
        c.dedup();
        c
    };
    let auc = |t: &str, f: FaultKind, m: Method| -> Option<Stats> {
        tables::all_joints(&s.summary, t, f, m).map(|r| r.auc_a)
    };
    let names: Vec<String> = methods
        .iter()
        .map(|m| m.label().replace('|', "\\|"))
        .collect();
    let mut out = format!(
        "| task | fault | {} |\n|---|---|{}\n",
        names.join(" | "),
        "---|".repeat(methods.len())
    );
    for (t, f) in &combos {
        let best = (methods.iter().filter_map(|&m| auc(t, *f, m)))
            .map(|a| round3(a.mean))
            .fold(f64::NEG_INFINITY, f64::max);
        let cells: Vec<String> = (methods.iter())
            .map(|&m| match auc(t, *f, m) {
                Some(a) if round3(a.mean) == best => format!("**{:.3} ± {:.3}**", a.mean, a.std),
                Some(a) => format!("{:.3} ± {:.3}", a.mean, a.std),
                None => "–".into(),
            })
            .collect();
        row(&mut out, &format!("{t} | {}", kebab(*f)), &cells);
    }
    let far = EPISODE_FAR[0];
    let _ = write!(
        out,
        "\n| detected ≤ {} steps at {:.0} % per-episode FAR (realised), median delay | {} |\n|---|{}\n",
        s.config.alarm.horizon,
        far * 100.0,
        names.join(" | "),
        "---|".repeat(methods.len())
    );
    for (t, f) in &combos {
        let cells: Vec<String> = (methods.iter())
            .map(|&m| {
                let point = (t.as_str(), *f, m);
                match OperatingPoint::of(&s.episode_alarm, point, ThresholdShape::Constant, far) {
                    None => "–".into(),
                    Some(p) => format!(
                        "{:.2} ({:.3}), {}",
                        p.detected,
                        p.realised_far,
                        p.median_delay.map_or("–".into(), |d| format!("{d:.1}"))
                    ),
                }
            })
            .collect();
        row(&mut out, &format!("{t} {}", kebab(*f)), &cells);
    }
    out
}

/// One Markdown table row: the label's cells, then one per method.
fn row(out: &mut String, label: &str, cells: &[String]) {
    let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
}

/// `stuck-at-zero` for `stuck_at_zero`, as the README's tables name the kinds.
fn kebab(f: FaultKind) -> String {
    f.name().replace('_', "-")
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// ": 0–8" for consecutive rounds, ": 0, 2, 5" otherwise; nothing for none.
fn span(rounds: &[usize]) -> String {
    match (rounds.first(), rounds.last()) {
        (Some(a), Some(b)) if b - a + 1 == rounds.len() => format!(": {a}–{b}"),
        (Some(_), Some(_)) => {
            let list: Vec<String> = rounds.iter().map(usize::to_string).collect();
            format!(": {}", list.join(", "))
        }
        _ => String::new(),
    }
}

/// The `.json` files in `dir` (0 where it does not exist).
fn count_json(dir: &Path) -> Result<usize, ExperimentError> {
    match std::fs::read_dir(dir) {
        Ok(entries) => Ok(entries
            .filter_map(Result::ok)
            .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
            .count()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(0),
        Err(e) => Err(ExperimentError::io(dir, e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_name_consecutive_rounds_by_their_ends() {
        assert_eq!(span(&[]), "");
        assert_eq!(span(&[0, 1, 2]), ": 0–2");
        assert_eq!(span(&[4]), ": 4–4");
        assert_eq!(span(&[0, 2, 5]), ": 0, 2, 5");
    }

    #[test]
    fn a_folder_without_a_configuration_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("ht-status-none-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = run_status(&dir).unwrap_err().to_string();
        assert!(e.contains("config.toml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
