//! Result tables: every round's AUC_a and alarm entries (CSV and JSON), their summary over
//! rounds, the per-window score files, the printed summary table and the goal check.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, Task};

use super::evaluate::{
    AlarmEntry, AucEntry, EpisodeAlarmEntry, Method, MethodScores, Split, TaskData, EPISODE_FAR,
};
use crate::csv_text::{self, Fixed, Plain, Shortest};
use crate::metrics::window_scores;
use crate::stats;

/// Mean, standard deviation (sample), median, min and max of values over rounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Rounds.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub std: f64,
    /// Median.
    pub median: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// The statistics of `v` (`None` if empty).
    pub fn of(v: &[f64]) -> Option<Stats> {
        if v.is_empty() {
            return None;
        }
        let n = v.len();
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        Some(Stats {
            n,
            mean: stats::mean(v),
            std: stats::sample_std(v),
            median,
            min: s[0],
            max: s[n - 1],
        })
    }
}

/// Key of a summary row: task, fault kind name, method, joint group.
pub type Key = (String, String, Method, String);

/// AUC_a over rounds per key.
pub fn auc_values(entries: &[AucEntry]) -> BTreeMap<Key, Vec<f64>> {
    let mut m: BTreeMap<Key, Vec<f64>> = BTreeMap::new();
    for e in entries {
        m.entry((
            e.task.clone(),
            e.fault.name().to_string(),
            e.method,
            e.joints.clone(),
        ))
        .or_default()
        .push(e.auc_a);
    }
    m
}

/// One row of the summary over rounds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SummaryRow {
    /// Task.
    pub task: String,
    /// Fault kind.
    pub fault: FaultKind,
    /// Method.
    pub method: Method,
    /// `1`, `2`, `3` or `all`.
    pub joints: String,
    /// AUC_a over rounds.
    pub auc_a: Stats,
    /// Detection within the horizon over rounds (per-step thresholds).
    pub detected_within_horizon: Option<Stats>,
    /// Realised false-alarm rate over rounds.
    pub realised_far: Option<Stats>,
    /// Early-alarm share over rounds.
    pub early_alarm: Option<Stats>,
    /// Median delay over all rounds' detected episodes (steps).
    pub median_delay: Option<f64>,
}

/// The summary over rounds.
pub fn summarise(auc: &[AucEntry], alarm: &[AlarmEntry]) -> Vec<SummaryRow> {
    let mut al: BTreeMap<Key, Vec<&AlarmEntry>> = BTreeMap::new();
    for a in alarm {
        al.entry((
            a.task.clone(),
            a.fault.name().to_string(),
            a.method,
            a.joints.clone(),
        ))
        .or_default()
        .push(a);
    }
    auc_values(auc)
        .into_iter()
        .filter_map(|(k, v)| {
            let a = al.get(&k).cloned().unwrap_or_default();
            let get = |f: &dyn Fn(&AlarmEntry) -> f64| {
                Stats::of(&a.iter().map(|e| f(e)).collect::<Vec<_>>())
            };
            let mut delays: Vec<f64> = a
                .iter()
                .flat_map(|e| e.delays.iter().flatten().map(|&d| d as f64))
                .collect();
            delays.sort_by(f64::total_cmp);
            Some(SummaryRow {
                auc_a: Stats::of(&v)?,
                detected_within_horizon: get(&|e| e.detected_within_horizon),
                realised_far: get(&|e| e.realised_far),
                early_alarm: get(&|e| e.early_alarm),
                median_delay: delays.get(delays.len() / 2).copied(),
                fault: k.1.parse().ok()?,
                task: k.0,
                method: k.2,
                joints: k.3,
            })
        })
        .collect()
}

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
}

/// Every round's per-episode operating points as CSV.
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
    });
    csv_text::to_string(header, rows)
}

/// The deployable operating points, mean over rounds: per task × fault, one column per method,
/// "detected within the horizon (realised per-episode false-alarm rate) median delay".
pub fn episode_alarm_table(entries: &[EpisodeAlarmEntry], horizon: usize) -> String {
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| entries.iter().any(|e| e.method == *m))
        .collect();
    let mut s = String::new();
    let mean = stats::mean::<f64>;
    for far in EPISODE_FAR {
        let _ = writeln!(
            s,
            "\ndetected within {horizon} steps at a per-episode false-alarm rate of {:.0} % \
             (realised on held-out normal episodes) median delay, mean over rounds",
            far * 100.0
        );
        let _ = write!(s, "{:<6} {:<18}", "task", "fault");
        for &m in &methods {
            let _ = write!(s, " {:>19}", m.label());
        }
        s.push('\n');
        let mut tasks: Vec<&str> = entries.iter().map(|e| e.task.as_str()).collect();
        tasks.dedup();
        tasks.sort_unstable();
        tasks.dedup();
        let kinds = kinds_in(entries.iter().map(|e| e.fault));
        for t in tasks {
            for &f in &kinds {
                let _ = write!(s, "{t:<6} {:<18}", f.name());
                for &m in &methods {
                    let sel: Vec<&EpisodeAlarmEntry> = entries
                        .iter()
                        .filter(|e| {
                            e.task == t
                                && e.fault == f
                                && e.method == m
                                && e.target_episode_far == far
                        })
                        .collect();
                    if sel.is_empty() {
                        let _ = write!(s, " {:>19}", "-");
                        continue;
                    }
                    let d = mean(
                        &sel.iter()
                            .map(|e| e.detected_within_horizon)
                            .collect::<Vec<_>>(),
                    );
                    let r = mean(
                        &sel.iter()
                            .map(|e| e.realised_episode_far)
                            .collect::<Vec<_>>(),
                    );
                    let delays: Vec<f64> = sel.iter().filter_map(|e| e.median_delay).collect();
                    let md = if delays.is_empty() {
                        "-".to_string()
                    } else {
                        format!("{:.1}", mean(&delays))
                    };
                    let _ = write!(s, " {d:>6.3} ({r:.3}) {md:>4}");
                }
                s.push('\n');
            }
        }
    }
    s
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

/// The printed summary: AUC_a (mean ± std over rounds, all faulty joints) per task × fault,
/// one column per method, then the detection rate within the horizon.
pub fn summary_table(rows: &[SummaryRow], horizon: usize) -> String {
    let get = |t: &str, f: FaultKind, m: Method| {
        rows.iter()
            .find(|r| r.task == t && r.fault == f && r.method == m && r.joints == "all")
    };
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| rows.iter().any(|r| r.method == *m))
        .collect();
    let mut s = String::new();
    let _ = write!(s, "{:<6} {:<18}", "task", "fault");
    for &m in &methods {
        let _ = write!(s, " {:>15}", m.label());
    }
    s.push_str("   AUC_a, mean ± std over rounds\n");
    let present = |t: &str| rows.iter().any(|r| r.task == t);
    let kinds = kinds_in(rows.iter().map(|r| r.fault));
    for t in Task::ALL.map(Task::name).into_iter().filter(|t| present(t)) {
        for &f in &kinds {
            let _ = write!(s, "{t:<6} {:<18}", f.name());
            for &m in &methods {
                match get(t, f, m) {
                    Some(r) => {
                        let _ = write!(s, " {:>8.3} ± {:.3}", r.auc_a.mean, r.auc_a.std);
                    }
                    None => {
                        let _ = write!(s, " {:>15}", "-");
                    }
                }
            }
            s.push('\n');
        }
    }
    let _ = writeln!(
        s,
        "\ndetected within {horizon} steps at the per-step threshold (realised false-alarm rate)"
    );
    for t in Task::ALL.map(Task::name).into_iter().filter(|t| present(t)) {
        for &f in &kinds {
            let _ = write!(s, "{t:<6} {:<18}", f.name());
            for &m in &methods {
                match get(t, f, m).and_then(|r| Some((r.detected_within_horizon?, r.realised_far?)))
                {
                    Some((d, far)) => {
                        let _ = write!(s, "  {:>6.3} ({:.3})", d.mean, far.mean);
                    }
                    None => {
                        let _ = write!(s, " {:>15}", "-");
                    }
                }
            }
            s.push('\n');
        }
    }
    s
}

/// The fault kinds that occur in `faults`, in [`FaultKind::ALL`] order (the paper's two first).
fn kinds_in(faults: impl Iterator<Item = FaultKind>) -> Vec<FaultKind> {
    let seen: std::collections::BTreeSet<FaultKind> = faults.collect();
    FaultKind::ALL
        .into_iter()
        .filter(|k| seen.contains(k))
        .collect()
}

/// One goal of issue 5 and whether it holds on this run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Goal {
    /// The statement.
    pub goal: String,
    /// Whether it holds (on mean AUC_a over rounds, all faulty joints).
    pub holds: bool,
    /// The numbers behind it.
    pub detail: String,
}

/// The goals: AVRIL-Beta beats every baseline in every task × fault (checked for the
/// pipeline's AVRIL and for the paper's loss; the best baseline is named), and beats the
/// N(0,1) prior on both tasks.
pub fn goals(rows: &[SummaryRow]) -> Vec<Goal> {
    let mean = |t: &str, f: FaultKind, m: Method| {
        rows.iter()
            .find(|r| r.task == t && r.fault == f && r.method == m && r.joints == "all")
            .map(|r| r.auc_a.mean)
    };
    let mut out = Vec::new();
    let kinds = kinds_in(rows.iter().map(|r| r.fault));
    for t in Task::ALL.map(Task::name) {
        for &f in &kinds {
            let best = Method::BASELINES
                .into_iter()
                .filter_map(|b| Some((b, mean(t, f, b)?)))
                .max_by(|x, y| x.1.total_cmp(&y.1));
            for m in [Method::AvrilBeta, Method::AvrilBetaPaper] {
                if let (Some(a), Some((b, c))) = (mean(t, f, m), best) {
                    out.push(Goal {
                        goal: format!(
                            "{t} {}: {} ≥ the best baseline ({})",
                            f.name(),
                            m.label(),
                            b.label()
                        ),
                        holds: a >= c,
                        detail: format!("{a:.3} vs {c:.3} ({:+.3})", a - c),
                    });
                }
            }
        }
    }
    for t in Task::ALL.map(Task::name) {
        for &f in &kinds {
            if let (Some(a), Some(c)) = (
                mean(t, f, Method::AvrilBeta),
                mean(t, f, Method::AvrilNormal),
            ) {
                out.push(Goal {
                    goal: format!("{t} {}: AVRIL Beta > AVRIL N(0,1)", f.name()),
                    holds: a > c,
                    detail: format!("{a:.3} vs {c:.3}"),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_by_hand() {
        let s = Stats::of(&[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert_eq!(
            (s.n, s.mean, s.median, s.min, s.max),
            (4, 2.5, 2.5, 1.0, 4.0)
        );
        assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(Stats::of(&[0.7]).unwrap().std, 0.0);
        assert!(Stats::of(&[]).is_none());
    }
}
