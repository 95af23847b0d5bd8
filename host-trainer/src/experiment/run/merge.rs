//! Run folders that are slices of one protocol joined into the run a single invocation would
//! have written.

use std::path::{Path, PathBuf};

use super::{create_dir, write, write_outcome, write_results, Outcome, Timing};
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::{AlarmEntry, AucEntry, EpisodeAlarmEntry, RewardTrace};

/// Copies every file of `from` (one level) into `to`.
fn copy_files(from: &Path, to: &Path) -> Result<(), ExperimentError> {
    let Ok(entries) = std::fs::read_dir(from) else {
        return Ok(());
    };
    create_dir(to)?;
    for e in entries.flatten() {
        if e.path().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name()))
                .map_err(|x| ExperimentError::io(&e.path(), x))?;
        }
    }
    Ok(())
}

/// Joins run folders that are slices of one protocol (`protocol.first_round`, `rounds`; every
/// other setting equal) into `out`, as one run over all their rounds would have written it:
/// every entry, summary, goals, tables and Fig. 5/6 over all rounds; Fig. 3, the detector
/// and the data record from the slice with the lowest first round; every per-window file.
pub fn merge_runs(runs: &[PathBuf], out: &Path) -> Result<Outcome, ExperimentError> {
    let mut parts: Vec<(PathBuf, Outcome)> = Vec::new();
    for r in runs {
        let path = r.join("results.json");
        let text = std::fs::read_to_string(&path).map_err(|e| ExperimentError::io(&path, e))?;
        let o: Outcome =
            serde_json::from_str(&text).map_err(|error| ExperimentError::Json { path, error })?;
        parts.push((r.clone(), o));
    }
    parts.sort_by_key(|(_, o)| o.config.protocol.first_round);
    let Some((first_dir, first)) = parts.first().cloned() else {
        return Err(ExperimentError::MergeNothing);
    };
    let same = |c: &PipelineConfig| {
        let mut c = c.clone();
        c.protocol.rounds = 0;
        c.protocol.first_round = 0;
        c.protocol.threads = 1;
        c
    };
    let mut rounds: Vec<usize> = Vec::new();
    for (dir, o) in &parts {
        if same(&o.config) != same(&first.config) {
            return Err(ExperimentError::MergeOtherConfig {
                run: dir.clone(),
                first: first_dir.clone(),
            });
        }
        let p = &o.config.protocol;
        for r in p.first_round..p.first_round + p.rounds {
            if rounds.contains(&r) {
                return Err(ExperimentError::MergeRoundTwice {
                    round: r,
                    run: dir.clone(),
                });
            }
            rounds.push(r);
        }
    }
    let mut cfg = first.config.clone();
    cfg.protocol.rounds = rounds.len();
    create_dir(out)?;
    write(&out.join("config.toml"), cfg.to_toml_string())?;
    let auc: Vec<AucEntry> = parts.iter().flat_map(|(_, o)| o.auc.clone()).collect();
    let alarm: Vec<AlarmEntry> = parts.iter().flat_map(|(_, o)| o.alarm.clone()).collect();
    let episode_alarm: Vec<EpisodeAlarmEntry> = parts
        .iter()
        .flat_map(|(_, o)| o.episode_alarm.clone())
        .collect();
    let timings: Vec<Timing> = parts.iter().flat_map(|(_, o)| o.timings.clone()).collect();
    let round_seeds: Vec<u64> = parts
        .iter()
        .flat_map(|(_, o)| o.round_seeds.clone())
        .collect();
    let traces: Vec<(String, RewardTrace)> =
        std::fs::read_to_string(first_dir.join("fig3_reward_trace.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
    for (dir, _) in &parts {
        copy_files(&dir.join("windows"), &out.join("windows"))?;
    }
    copy_files(&first_dir.join("detector"), &out.join("detector"))?;
    let (summary, goals, figures) =
        write_results(&cfg, out, &auc, &alarm, &episode_alarm, &traces)?;
    let eval_s: f64 = parts.iter().map(|(_, o)| o.seconds.1).sum();
    let outcome = Outcome {
        config: cfg,
        round_seeds,
        data: first.data.clone(),
        auc,
        alarm,
        episode_alarm,
        selection: first.selection.clone(),
        summary,
        goals,
        timings,
        blob_thresholds: first.blob_thresholds.clone(),
        figures,
        seconds: (first.seconds.0, eval_s, first.seconds.0 + eval_s),
    };
    write_outcome(&outcome, out)?;
    Ok(outcome)
}
