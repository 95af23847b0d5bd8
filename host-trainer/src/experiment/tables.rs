//! Result tables: every round's AUC_a and alarm entries (CSV and JSON), their summary over
//! rounds, the per-window score files, the printed summary table and the goal check.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, Task};

use super::evaluate::{
    AlarmEntry, AucEntry, EpisodeAlarmEntry, Method, ThresholdShape, EPISODE_FAR,
};
use crate::stats;

mod csv_files;
pub use csv_files::{alarm_csv, auc_csv, delays_csv, episode_alarm_csv, summary_csv, windows_csv};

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
        let median = stats::median(&mut s)?;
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

/// The summary row of task × fault × method over all faulty joints.
pub fn all_joints<'a>(
    rows: &'a [SummaryRow],
    task: &str,
    fault: FaultKind,
    method: Method,
) -> Option<&'a SummaryRow> {
    rows.iter()
        .find(|r| r.task == task && r.fault == fault && r.method == method && r.joints == "all")
}

/// One operating point of task × fault × method, mean over the rounds that measured it: the
/// share detected within the horizon, the realised per-episode false-alarm rate, and the mean
/// of the rounds' median delays (`None` where no round detected any fault).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// Detected within the horizon.
    pub detected: f64,
    /// Realised on held-out normal episodes.
    pub realised_far: f64,
    /// Steps.
    pub median_delay: Option<f64>,
}

impl OperatingPoint {
    /// The mean over `entries` of task × fault × method at `shape` and target `far`; `None`
    /// where no round measured it.
    pub fn of(
        entries: &[EpisodeAlarmEntry],
        (task, fault, method): (&str, FaultKind, Method),
        shape: ThresholdShape,
        far: f64,
    ) -> Option<Self> {
        let sel: Vec<&EpisodeAlarmEntry> = entries
            .iter()
            .filter(|e| {
                e.task == task
                    && e.fault == fault
                    && e.method == method
                    && e.shape == shape
                    && e.target_episode_far == far
            })
            .collect();
        if sel.is_empty() {
            return None;
        }
        let mean = |v: Vec<f64>| stats::mean(&v);
        let delays: Vec<f64> = sel.iter().filter_map(|e| e.median_delay).collect();
        Some(OperatingPoint {
            detected: mean(sel.iter().map(|e| e.detected_within_horizon).collect()),
            realised_far: mean(sel.iter().map(|e| e.realised_episode_far).collect()),
            median_delay: (!delays.is_empty()).then(|| mean(delays)),
        })
    }
}

/// The deployable operating points, mean over rounds: per task × fault, one column per method,
/// "detected within the horizon (realised per-episode false-alarm rate) median delay".
pub fn episode_alarm_table(entries: &[EpisodeAlarmEntry], horizon: usize) -> String {
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| entries.iter().any(|e| e.method == *m))
        .collect();
    let mut s = String::new();
    let points = ThresholdShape::ALL
        .into_iter()
        .flat_map(|shape| EPISODE_FAR.map(|far| (shape, far)));
    let rounds = |shape: ThresholdShape| {
        let mut r: Vec<usize> = (entries.iter().filter(|e| e.shape == shape))
            .map(|e| e.round)
            .collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    let all_rounds = rounds(ThresholdShape::Constant);
    for (shape, far) in points {
        let measured = rounds(shape);
        if measured.is_empty() {
            continue;
        }
        // A run resumed across the analysis's arrival holds it for some rounds only; a mean
        // over those would read as one over all.
        if shape != ThresholdShape::Constant && measured != all_rounds {
            if far != EPISODE_FAR[0] {
                continue;
            }
            let _ = writeln!(
                s,
                "\n{} per-episode thresholds measured in {} of {} rounds (rounds written \
                 before it existed lack it): not tabulated",
                shape.name(),
                measured.len(),
                all_rounds.len()
            );
            continue;
        }
        let how = match shape {
            ThresholdShape::Constant => "",
            ThresholdShape::Phase => ", thresholds per phase (an analysis: no blob holds them)",
        };
        let _ = writeln!(
            s,
            "\ndetected within {horizon} steps at a per-episode false-alarm rate of {:.0} % \
             (realised on held-out normal episodes) median delay, mean over rounds{how}",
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
                    let Some(p) = OperatingPoint::of(entries, (t, f, m), shape, far) else {
                        let _ = write!(s, " {:>19}", "-");
                        continue;
                    };
                    let md = p
                        .median_delay
                        .map_or("-".to_string(), |d| format!("{d:.1}"));
                    let _ = write!(s, " {:>6.3} ({:.3}) {md:>4}", p.detected, p.realised_far);
                }
                s.push('\n');
            }
        }
    }
    s
}

/// The printed summary: AUC_a (mean ± std over rounds, all faulty joints) per task × fault,
/// one column per method, then the detection rate within the horizon.
pub fn summary_table(rows: &[SummaryRow], horizon: usize) -> String {
    let get = |t: &str, f: FaultKind, m: Method| all_joints(rows, t, f, m);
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
    let mean = |t: &str, f: FaultKind, m: Method| all_joints(rows, t, f, m).map(|r| r.auc_a.mean);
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

    #[test]
    fn phase_points_are_tabulated_only_when_every_round_has_them() {
        let entry = |round, shape, far| EpisodeAlarmEntry {
            shape,
            round,
            task: "door".into(),
            method: Method::Knn,
            fault: FaultKind::StuckAtZero,
            target_episode_far: far,
            threshold: 0.0,
            realised_episode_far: 0.0,
            detected_within_horizon: 0.5,
            early_alarm: 0.0,
            median_delay: Some(1.0),
            n: 4,
            failed_n: 0,
            failed_detected_within_horizon: None,
        };
        let mut entries: Vec<EpisodeAlarmEntry> = (0..2)
            .flat_map(|r| EPISODE_FAR.map(|far| entry(r, ThresholdShape::Constant, far)))
            .collect();
        entries.extend(EPISODE_FAR.map(|far| entry(1, ThresholdShape::Phase, far)));
        let partial = episode_alarm_table(&entries, 3);
        assert_eq!(
            partial.matches("detected within 3 steps").count(),
            2,
            "{partial}"
        );
        assert_eq!(
            partial.matches("measured in 1 of 2 rounds").count(),
            1,
            "{partial}"
        );
        entries.extend(EPISODE_FAR.map(|far| entry(0, ThresholdShape::Phase, far)));
        let full = episode_alarm_table(&entries, 3);
        assert_eq!(full.matches("thresholds per phase").count(), 2, "{full}");
        assert!(!full.contains("not tabulated"), "{full}");
    }
}
