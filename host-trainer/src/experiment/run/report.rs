//! A run's printed report (the summary table, the selection's choices, the goals, the
//! timings) and the files that keep it (`results.json`, `summary.txt`).

use std::path::Path;

use super::{write, Outcome};
use crate::experiment::error::ExperimentError;
use crate::experiment::selection::SelectionRecord;
use crate::experiment::tables;

/// The selection records as printed: each task × method's choice and its criterion.
pub fn selection_report(selection: &[SelectionRecord]) -> String {
    let mut s = String::new();
    if selection.is_empty() {
        return s;
    }
    s.push_str("\nselected on normal episodes only (criterion: AUC_a against edited normals):\n");
    for r in selection {
        let Some(c) = r.candidates.get(r.chosen) else {
            continue;
        };
        s.push_str(&format!(
            "  {:<5} {:<13} {} ({} of {}, criterion {}{}{})\n",
            r.task,
            r.method.label(),
            c.label,
            r.chosen + 1,
            r.candidates.len(),
            c.criterion.map_or("-".into(), |v| format!("{v:.3}")),
            c.seed_mean
                .map_or(String::new(), |v| format!(", {v:.3} over its seeds")),
            saturation(r).map_or(String::new(), |n| format!(
                "; saturated: {n} candidates within {SATURATION_BAND} of it"
            ))
        ));
    }
    s
}

/// How close to the chosen candidate's criterion another candidate counts as level with it
/// once the criterion is at its ceiling.
const SATURATION_BAND: f64 = 0.0005;

/// Where the criterion can no longer tell candidates apart: the chosen candidate scores at
/// least 0.999 and other candidates (not seed refits or ensembles) lie within
/// [`SATURATION_BAND`] of it; their number, itself included. The tie rule and the seeds then
/// decide, which the printed choice says.
fn saturation(r: &SelectionRecord) -> Option<usize> {
    let best = r.candidates.get(r.chosen)?.criterion?;
    let level = (r.candidates.iter())
        .filter(|c| c.choice.seed_refit.is_none() && c.choice.seed_ensemble.is_none())
        .filter_map(|c| c.criterion)
        .filter(|v| (best - v).abs() <= SATURATION_BAND)
        .count();
    (best >= 0.999 && level >= 2).then_some(level)
}

/// The printed report: the summary table, the goals and the timings.
pub fn report(o: &Outcome) -> String {
    let mut s = tables::summary_table(&o.summary, o.config.alarm.horizon);
    let c = &o.config.collect;
    let reported: Vec<&str> = c
        .faults
        .iter()
        .filter(|k| !c.development_faults.contains(k))
        .map(|k| k.name())
        .collect();
    if !reported.is_empty() {
        s.push_str(&format!(
            "reported only (no choice was ever made looking at them; [collect] \
             development_faults): {}\n",
            reported.join(", ")
        ));
    }
    s.push_str(&tables::episode_alarm_table(
        &o.episode_alarm,
        o.config.alarm.horizon,
    ));
    s.push_str(&selection_report(&o.selection));
    s.push_str("\ngoals (mean AUC_a over rounds, all faulty joints):\n");
    for g in &o.goals {
        s.push_str(&format!(
            "  [{}] {} ({})\n",
            if g.holds { "x" } else { " " },
            g.goal,
            g.detail
        ));
    }
    s.push_str(&format!(
        "\nprofile {:?}: {} rounds, {} episodes per set; collect {:.0} s, evaluate {:.0} s\n",
        o.config.profile,
        o.config.protocol.rounds,
        o.config.collect.episodes,
        o.seconds.0,
        o.seconds.1
    ));
    s
}

/// Writes `results.json` and `summary.txt`.
pub fn write_outcome(o: &Outcome, run_dir: &Path) -> Result<String, ExperimentError> {
    write(
        &run_dir.join("results.json"),
        serde_json::to_string_pretty(o)?,
    )?;
    let text = report(o);
    write(&run_dir.join("summary.txt"), &text)?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::selection::{CandidateResult, Choice};
    use crate::method::Method;

    fn record(values: &[f64], chosen: usize) -> SelectionRecord {
        SelectionRecord {
            task: "door".into(),
            method: Method::Knn,
            candidates: (values.iter())
                .map(|&v| CandidateResult {
                    choice: Choice::default(),
                    label: "k".into(),
                    criterion: Some(v),
                    per_edit: Vec::new(),
                    per_edit_detection: Vec::new(),
                    error: None,
                    seed_mean: None,
                })
                .collect(),
            chosen,
        }
    }

    #[test]
    fn a_saturated_criterion_is_said_and_a_separating_one_is_not() {
        let flat = record(&[0.9999, 0.9996, 0.9990, 0.97], 0);
        assert_eq!(saturation(&flat), Some(2));
        assert!(selection_report(&[flat]).contains("saturated: 2 candidates within 0.0005"));
        // A clear best, or a best below the ceiling, is not saturation.
        assert_eq!(saturation(&record(&[0.9999, 0.9990], 0)), None);
        assert_eq!(saturation(&record(&[0.98, 0.98], 0)), None);
        assert!(!selection_report(&[record(&[0.98, 0.98], 0)]).contains("saturated"));
    }
}
