//! The run folder's CSV files (`auc_a.csv`, `alarm.csv`, `delays.csv`, `summary.csv`,
//! `episode_alarm.csv`, `windows/*.csv`): one serde row type per file, written through
//! [`csv_text`] so every number keeps the text the file has always had.

use std::collections::BTreeMap;

use serde::Serialize;

use super::super::evaluate::{
    AlarmEntry, AucEntry, EpisodeAlarmEntry, Method, MethodScores, Split, TaskData,
};
use super::{Stats, SummaryRow};
use crate::csv_text::{self, Fixed, Plain, Shortest};
use crate::metrics::window_scores;

/// A row of `auc_a.csv`: one round × task × fault × method × joint group.
#[derive(Serialize)]
struct AucCsvRow<'a> {
    round: usize,
    task: &'a str,
    fault: &'static str,
    method: &'static str,
    joints: &'a str,
    auc_a: Fixed<6>,
    /// `auc_t1..auc_tT` (empty where the step had no AUC).
    per_step: Vec<Option<Fixed<6>>>,
}

/// Every round's AUC_a as CSV: `round,task,fault,method,joints,auc_a,auc_t1..auc_tT`.
pub fn auc_csv(entries: &[AucEntry], latest: u32) -> String {
    let header = ["round", "task", "fault", "method", "joints", "auc_a"]
        .map(String::from)
        .into_iter()
        .chain((1..=latest).map(|t| format!("auc_t{t}")));
    let rows = entries.iter().map(|e| AucCsvRow {
        round: e.round,
        task: &e.task,
        fault: e.fault.name(),
        method: e.method.key(),
        joints: &e.joints,
        auc_a: Fixed(e.auc_a),
        per_step: (1..=latest)
            .map(|t| {
                let v = e.per_step.iter().find(|p| p.t == t).and_then(|p| p.auc);
                v.map(Fixed)
            })
            .collect(),
    });
    csv_text::to_string(header, rows)
}

/// A row of `alarm.csv`.
#[derive(Serialize)]
struct AlarmCsvRow<'a> {
    round: usize,
    task: &'a str,
    fault: &'static str,
    method: &'static str,
    joints: &'a str,
    n: usize,
    target_far: Plain<f64>,
    realised_far: Fixed<4>,
    detected_within_horizon: Fixed<4>,
    early_alarm: Fixed<4>,
    never: Fixed<4>,
}

/// Every round's alarm study as CSV.
pub fn alarm_csv(entries: &[AlarmEntry]) -> String {
    let header = [
        "round",
        "task",
        "fault",
        "method",
        "joints",
        "n",
        "target_far",
        "realised_far",
        "detected_within_horizon",
        "early_alarm",
        "never",
    ];
    let rows = entries.iter().map(|e| AlarmCsvRow {
        round: e.round,
        task: &e.task,
        fault: e.fault.name(),
        method: e.method.key(),
        joints: &e.joints,
        n: e.n,
        target_far: Plain(e.target_far),
        realised_far: Fixed(e.realised_far),
        detected_within_horizon: Fixed(e.detected_within_horizon),
        early_alarm: Fixed(e.early_alarm),
        never: Fixed(e.never),
    });
    csv_text::to_string(header, rows)
}

/// Delay histogram over all rounds (`joints` = `all` only): `task,fault,method,delay,count`
/// with `delay` = steps, or `never`.
pub fn delays_csv(entries: &[AlarmEntry]) -> String {
    let mut h: BTreeMap<(String, &'static str, &'static str, String), usize> = BTreeMap::new();
    for e in entries.iter().filter(|e| e.joints == "all") {
        for d in &e.delays {
            let k = d.map_or_else(|| "never".to_string(), |d| format!("{d:03}"));
            *h.entry((e.task.clone(), e.fault.name(), e.method.key(), k))
                .or_insert(0) += 1;
        }
    }
    let rows = h.iter().map(|((t, f, m, d), c)| {
        let d = d.trim_start_matches('0');
        (t, f, m, if d.is_empty() { "0" } else { d }, c)
    });
    csv_text::to_string(["task", "fault", "method", "delay", "count"], rows)
}

/// A row of `summary.csv`.
#[derive(Serialize)]
struct SummaryCsvRow<'a> {
    task: &'a str,
    fault: &'static str,
    method: &'static str,
    joints: &'a str,
    rounds: usize,
    auc_a_mean: Fixed<4>,
    auc_a_std: Fixed<4>,
    auc_a_median: Fixed<4>,
    auc_a_min: Fixed<4>,
    auc_a_max: Fixed<4>,
    detect3_mean: Option<Fixed<4>>,
    far_mean: Option<Fixed<4>>,
    early_alarm_mean: Option<Fixed<4>>,
    median_delay: Option<Plain<f64>>,
}

/// The summary as CSV.
pub fn summary_csv(rows: &[SummaryRow]) -> String {
    let header = [
        "task",
        "fault",
        "method",
        "joints",
        "rounds",
        "auc_a_mean",
        "auc_a_std",
        "auc_a_median",
        "auc_a_min",
        "auc_a_max",
        "detect3_mean",
        "far_mean",
        "early_alarm_mean",
        "median_delay",
    ];
    let mean = |v: Option<Stats>| v.map(|s| Fixed(s.mean));
    let rows = rows.iter().map(|r| SummaryCsvRow {
        task: &r.task,
        fault: r.fault.name(),
        method: r.method.key(),
        joints: &r.joints,
        rounds: r.auc_a.n,
        auc_a_mean: Fixed(r.auc_a.mean),
        auc_a_std: Fixed(r.auc_a.std),
        auc_a_median: Fixed(r.auc_a.median),
        auc_a_min: Fixed(r.auc_a.min),
        auc_a_max: Fixed(r.auc_a.max),
        detect3_mean: mean(r.detected_within_horizon),
        far_mean: mean(r.realised_far),
        early_alarm_mean: mean(r.early_alarm),
        median_delay: r.median_delay.map(Plain),
    });
    csv_text::to_string(header, rows)
}

/// A row of `episode_alarm.csv`.
#[derive(Serialize)]
struct EpisodeAlarmCsvRow<'a> {
    round: usize,
    task: &'a str,
    fault: &'static str,
    method: &'static str,
    n: usize,
    target_episode_far: Plain<f64>,
    threshold: Shortest,
    realised_episode_far: Plain<f64>,
    detected_within_horizon: Plain<f64>,
    early_alarm: Plain<f64>,
    median_delay: Option<Plain<f64>>,
    failed_n: usize,
    failed_detected_within_horizon: Option<Plain<f64>>,
    shape: &'static str,
}

/// Every round's per-episode operating points as CSV (`shape`: `constant`, the blob's one θ,
/// or `phase`, θ per window-end step; `threshold` is then θ_z).
pub fn episode_alarm_csv(entries: &[EpisodeAlarmEntry]) -> String {
    let header = [
        "round",
        "task",
        "fault",
        "method",
        "n",
        "target_episode_far",
        "threshold",
        "realised_episode_far",
        "detected_within_horizon",
        "early_alarm",
        "median_delay",
        "failed_n",
        "failed_detected_within_horizon",
        "shape",
    ];
    let rows = entries.iter().map(|e| EpisodeAlarmCsvRow {
        round: e.round,
        task: &e.task,
        fault: e.fault.name(),
        method: e.method.key(),
        n: e.n,
        target_episode_far: Plain(e.target_episode_far),
        threshold: Shortest(e.threshold),
        realised_episode_far: Plain(e.realised_episode_far),
        detected_within_horizon: Plain(e.detected_within_horizon),
        early_alarm: Plain(e.early_alarm),
        median_delay: e.median_delay.map(Plain),
        failed_n: e.failed_n,
        failed_detected_within_horizon: e.failed_detected_within_horizon.map(Plain),
        shape: e.shape.name(),
    });
    csv_text::to_string(header, rows)
}

/// The per-window scores of one round and task, as CSV:
/// `round,task,method,set,episode_seed,n_joints,injection_step,t,r_a` with `set` = `val`,
/// `eval` (held-out normal) or the fault kind, `t` the window's first step (r_a(o_t), Eq. 6).
/// Windows with t ≥ `max_t` are left out when it is given. `r_a` is written at full precision
/// (the shortest text that parses back to the same f64), so AUC_a recomputed from the file
/// equals the run's, ties included.
pub fn windows_csv(
    round: usize,
    data: &TaskData,
    sp: &Split,
    scores: &[(Method, MethodScores)],
    window: usize,
    max_t: Option<usize>,
) -> String {
    let task = data.task.name();
    let limit = max_t.unwrap_or(usize::MAX);
    let mut rows = Vec::new();
    let mut push = |m: Method, set: &'static str, seed: u64, fault: Option<(usize, usize)>, sc| {
        for (t, r) in window_scores(sc, window).iter().enumerate().take(limit) {
            rows.push(WindowCsvRow {
                round,
                task,
                method: m.key(),
                set,
                episode_seed: seed,
                n_joints: fault.map(|f| f.0),
                injection_step: fault.map(|f| f.1),
                t,
                r_a: Shortest(*r),
            });
        }
    };
    for (m, ms) in scores {
        for (set, idx, sc) in [("val", &sp.val, &ms.val), ("eval", &sp.eval, &ms.eval)] {
            for (&i, sc) in idx.iter().zip(sc) {
                push(*m, set, data.normal[i].seed, None, sc);
            }
        }
        for ((kind, eps), kscores) in data.faulty.iter().zip(&ms.faulty) {
            for (ep, sc) in eps.iter().zip(kscores) {
                let fault = ep
                    .fault
                    .as_ref()
                    .map_or((0, 0), |f| (f.joints.len(), f.injection_step as usize));
                push(*m, kind.name(), ep.seed, Some(fault), sc);
            }
        }
    }
    let header = [
        "round",
        "task",
        "method",
        "set",
        "episode_seed",
        "n_joints",
        "injection_step",
        "t",
        "r_a",
    ];
    csv_text::to_string(header, rows)
}

/// A row of a per-window score file (`windows/round<r>_<task>.csv`); `n_joints` and
/// `injection_step` are empty for normal episodes.
#[derive(Serialize)]
struct WindowCsvRow<'a> {
    round: usize,
    task: &'a str,
    method: &'static str,
    set: &'a str,
    episode_seed: u64,
    n_joints: Option<usize>,
    injection_step: Option<usize>,
    t: usize,
    r_a: Shortest,
}
