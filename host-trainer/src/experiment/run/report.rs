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
            "  {:<5} {:<13} {} ({} of {}, criterion {}{})\n",
            r.task,
            r.method.label(),
            c.label,
            r.chosen + 1,
            r.candidates.len(),
            c.criterion.map_or("-".into(), |v| format!("{v:.3}")),
            c.seed_mean
                .map_or(String::new(), |v| format!(", {v:.3} over its seeds"))
        ));
    }
    s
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
