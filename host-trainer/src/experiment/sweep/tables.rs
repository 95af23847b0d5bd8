//! A sweep's rows over rounds, `sweep.csv` and the printed tables.

use serde::Serialize;

use super::{param_label, Axis, PointSet, SeverityPoint, SweepEntry, SweepOutcome, SweepRow};
use crate::csv_text::{self, Fixed, Plain};
use crate::experiment::evaluate::{Method, EPISODE_FAR};
use crate::experiment::tables::Stats;
use crate::stats::mean;

/// The rows over rounds, in point, task and method order.
pub fn summarise(
    points: &[SeverityPoint],
    sets: &[PointSet],
    entries: &[SweepEntry],
) -> Vec<SweepRow> {
    let mut rows = Vec::new();
    for set in sets {
        let Some(point) = points.get(set.point) else {
            continue;
        };
        let mine: Vec<&SweepEntry> = entries
            .iter()
            .filter(|e| e.point == set.point && e.task == set.task)
            .collect();
        let mut methods: Vec<Method> = Vec::new();
        for e in &mine {
            if !methods.contains(&e.method) {
                methods.push(e.method);
            }
        }
        for m in methods {
            let of: Vec<&SweepEntry> = mine.iter().copied().filter(|e| e.method == m).collect();
            let aucs: Vec<f64> = of.iter().filter_map(|e| e.auc_a).collect();
            // Per operating point, the rounds' values (a round without one is left out).
            let at = |far: f64, pick: fn(&SweepEntry, f64) -> Option<f64>| -> Vec<f64> {
                of.iter().filter_map(|e| pick(e, far)).collect()
            };
            let detected = EPISODE_FAR
                .iter()
                .map(|&far| (far, mean(&at(far, detected_at))))
                .collect();
            let failed = EPISODE_FAR
                .iter()
                .map(|&far| {
                    let v = at(far, failed_detected_at);
                    (far, (!v.is_empty()).then(|| mean(&v)))
                })
                .collect();
            let per_step: Vec<f64> = of.iter().map(|e| e.detected_per_step).collect();
            rows.push(SweepRow {
                kind: point.kind,
                param: point.param.clone(),
                value: point.value,
                task: set.task.clone(),
                method: m,
                auc_a: Stats::of(&aucs),
                detected_at_episode_far: detected,
                failed_detected_at_episode_far: failed,
                detected_per_step: mean(&per_step),
                task_success: set.task_success,
                episodes: set.episodes,
            });
        }
    }
    rows
}

/// An entry's detection within the horizon at the per-episode false-alarm rate `far`.
fn detected_at(e: &SweepEntry, far: f64) -> Option<f64> {
    e.detected_at_episode_far
        .iter()
        .find(|d| d.0 == far)
        .map(|d| d.1)
}

/// The same over the faulty episodes that failed the task (`None`: none failed).
fn failed_detected_at(e: &SweepEntry, far: f64) -> Option<f64> {
    e.failed_detected_at_episode_far
        .iter()
        .find(|d| d.0 == far)
        .and_then(|d| d.1)
}

/// `sweep.csv`: one row per kind × value × task × method; empty AUC_a where no injection step
/// had both normal and faulty windows, and empty failed-episode rates where no faulty episode
/// failed the task.
pub fn sweep_csv(rows: &[SweepRow]) -> String {
    let header = [
        "kind",
        "param",
        "value",
        "task",
        "method",
        "rounds",
        "auc_a",
        "auc_a_std",
    ]
    .map(String::from)
    .into_iter()
    .chain(EPISODE_FAR.map(|far| format!("detected_at_{}pct_episode_far", far * 100.0)))
    .chain(["detected_per_step", "task_success", "episodes"].map(String::from))
    .chain(EPISODE_FAR.map(|far| format!("failed_detected_at_{}pct_episode_far", far * 100.0)));
    let rows = rows.iter().map(|r| SweepCsvRow {
        kind: r.kind.name(),
        param: &r.param,
        value: Plain(r.value),
        task: &r.task,
        method: r.method.key(),
        rounds: r.auc_a.map_or(0, |a| a.n),
        auc_a: r.auc_a.map(|a| Fixed(a.mean)),
        auc_a_std: r.auc_a.map(|a| Fixed(a.std)),
        detected_at_episode_far: r
            .detected_at_episode_far
            .iter()
            .map(|p| Fixed(p.1))
            .collect(),
        detected_per_step: Fixed(r.detected_per_step),
        task_success: Fixed(r.task_success),
        episodes: r.episodes,
        failed_detected_at_episode_far: EPISODE_FAR
            .iter()
            .map(|&far| {
                r.failed_detected_at_episode_far
                    .iter()
                    .find(|d| d.0 == far)
                    .and_then(|d| d.1)
                    .map(Fixed)
            })
            .collect(),
    });
    csv_text::to_string(header, rows)
}

/// A row of `sweep.csv`.
#[derive(Serialize)]
struct SweepCsvRow<'a> {
    kind: &'static str,
    param: &'a str,
    value: Plain<f64>,
    task: &'a str,
    method: &'static str,
    rounds: usize,
    auc_a: Option<Fixed<6>>,
    auc_a_std: Option<Fixed<6>>,
    /// One column per per-episode false-alarm rate.
    detected_at_episode_far: Vec<Fixed<4>>,
    detected_per_step: Fixed<4>,
    task_success: Fixed<4>,
    episodes: usize,
    /// One column per per-episode false-alarm rate, over the episodes that failed the task.
    failed_detected_at_episode_far: Vec<Option<Fixed<4>>>,
}

/// The printed tables: per task and axis, AUC_a (mean over rounds) per value and method, the
/// controller's success, and AVRIL Beta's detection at 1 % per-episode false alarms, of every
/// faulty episode and of those that failed the task.
pub fn report(o: &SweepOutcome) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let mut methods: Vec<Method> = Vec::new();
    for r in &o.rows {
        if !methods.contains(&r.method) {
            methods.push(r.method);
        }
    }
    let mut tasks: Vec<&str> = Vec::new();
    for set in &o.sets {
        if !tasks.contains(&set.task.as_str()) {
            tasks.push(&set.task);
        }
    }
    for axis in &o.config.axis {
        for task in &tasks {
            let _ = writeln!(
                s,
                "\n{task}, {} ({}): AUC_a, mean over {} rounds",
                axis.kind.name(),
                param_label(&axis.param),
                o.rounds.len()
            );
            let _ = write!(s, "{:>8} {:>8}", axis.param_short(), "success");
            for m in &methods {
                let _ = write!(s, " {:>13}", m.label());
            }
            let _ = writeln!(s, " {:>14} {:>14}", "det. 1 % AVRIL", "failed 1 % AVR");
            for &v in &axis.values {
                let rows: Vec<&SweepRow> = o
                    .rows
                    .iter()
                    .filter(|r| r.kind == axis.kind && r.param == axis.param && r.value == v)
                    .filter(|r| r.task == *task)
                    .collect();
                let Some(first) = rows.first() else { continue };
                let _ = write!(s, "{v:>8} {:>7.0}%", 100.0 * first.task_success);
                for m in &methods {
                    let a = rows.iter().find(|r| r.method == *m).and_then(|r| r.auc_a);
                    let _ = write!(
                        s,
                        " {:>13}",
                        a.map_or("-".into(), |a| format!("{:.3}", a.mean))
                    );
                }
                let avril = rows.iter().find(|r| r.method == Method::AvrilBeta);
                let det = avril
                    .and_then(|r| r.detected_at_episode_far.first())
                    .map_or("-".into(), |d| format!("{:.2}", d.1));
                let failed = avril
                    .and_then(|r| r.failed_detected_at_episode_far.first())
                    .and_then(|d| d.1)
                    .map_or("-".into(), |v| format!("{v:.2}"));
                let _ = writeln!(s, " {det:>14} {failed:>14}");
            }
        }
    }
    let _ = writeln!(
        s,
        "\nrounds {:?}; collect {:.0} s, fit and score {:.0} s",
        o.rounds, o.seconds.0, o.seconds.1
    );
    s
}

impl Axis {
    /// A column header for the swept key.
    fn param_short(&self) -> &str {
        match self.param.as_str() {
            "gain" => "g",
            "offset_nm" => "b",
            "delay_physics_steps" => "d",
            "viscous" => "c",
            "coulomb_nm" => "F",
            "period_steps" => "k",
            "drift_per_step" => "r",
            other => other,
        }
    }
}
