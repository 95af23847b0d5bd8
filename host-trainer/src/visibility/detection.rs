//! The final measurement beside the visibility: which faulty episodes each method of a
//! pipeline run detected within the horizon at the run's constant per-episode threshold.
//!
//! Read from the run folder: `episode_alarm.csv` (rows of shape `constant` at the target
//! per-episode rate: one threshold per round × task × method) and `windows/round<r>_<task>.csv`
//! (the per-window scores r_a; window t covers steps t … t + w − 1 and ends at t + w − 1). A
//! fault injected at t₀ is detected within the horizon h when a window ending at t₀ … t₀ + h − 1
//! is below the threshold, as `alarm::detections` decides. Nothing here is read by any choice.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{bucket, bucket_label, EpisodeVisibility, Measure, BUCKET_EDGES};
use crate::method::Method;

/// Why a run folder's detections could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DetectionError {
    /// A file could not be opened or parsed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The run holds no threshold at the asked rate.
    #[error("{0}: no constant threshold at a per-episode rate of {1}")]
    NoThreshold(PathBuf, f64),
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> DetectionError {
    DetectionError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

#[derive(Deserialize)]
struct ThresholdRow {
    round: usize,
    task: String,
    method: String,
    target_episode_far: f64,
    threshold: f64,
    #[serde(default)]
    shape: Option<String>,
}

#[derive(Deserialize)]
struct WindowRow {
    method: String,
    set: String,
    episode_seed: u64,
    injection_step: Option<usize>,
    t: usize,
    r_a: f64,
}

/// One episode's outcome for one method and round.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Outcome {
    /// Round.
    pub round: usize,
    /// Task.
    pub task: String,
    /// Method.
    pub method: String,
    /// Fault kind (the windows file's `set`).
    pub fault: String,
    /// Episode seed.
    pub seed: u64,
    /// Detected within the horizon.
    pub detected: bool,
}

/// Constant thresholds at `rate` per (round, task, method): from `episode_alarm.csv`, or, in a
/// run whose rounds are still going (the file is written at the end), from each finished
/// round's record `rounds/round<r>.json`.
pub fn read_thresholds(
    run: &Path,
    rate: f64,
) -> Result<HashMap<(usize, String, String), f64>, DetectionError> {
    if !run.is_dir() {
        return Err(file_err(run, "no such run folder"));
    }
    let path = run.join("episode_alarm.csv");
    let rows = if path.exists() {
        let mut rd = csv::Reader::from_path(&path).map_err(|e| file_err(&path, e))?;
        rd.deserialize::<ThresholdRow>()
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| file_err(&path, e))?
    } else {
        round_records(&run.join("rounds"))?
    };
    let mut out = HashMap::new();
    for row in rows {
        let constant = row.shape.as_deref().is_none_or(|s| s == "constant");
        if constant && (row.target_episode_far - rate).abs() < 1e-12 {
            out.insert((row.round, row.task, row.method), row.threshold);
        }
    }
    if out.is_empty() {
        return Err(DetectionError::NoThreshold(path, rate));
    }
    Ok(out)
}

/// The `episode_alarm` entries of every `round<r>.json` in `dir` (none if it does not exist).
fn round_records(dir: &Path) -> Result<Vec<ThresholdRow>, DetectionError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with("round") && name.ends_with(".json")) {
            continue;
        }
        let text = std::fs::read_to_string(&path).map_err(|e| file_err(&path, e))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| file_err(&path, e))?;
        let list = v.get("episode_alarm").cloned().unwrap_or_default();
        let rows: Vec<ThresholdRow> =
            serde_json::from_value(list).map_err(|e| file_err(&path, e))?;
        // The records name a method by its serde name (`oc_svm_abs`), the window files by its
        // file key (`ocsvm_abs`).
        out.extend(rows.into_iter().map(|mut r| {
            if let Ok(m) =
                serde_json::from_value::<Method>(serde_json::Value::String(r.method.clone()))
            {
                r.method = m.key().to_string();
            }
            r
        }));
    }
    Ok(out)
}

/// Every faulty episode's outcome in the run's window files, for each method with a
/// threshold, with windows of `window` steps and a horizon of `horizon` steps.
pub fn read_outcomes(
    run: &Path,
    rate: f64,
    window: usize,
    horizon: usize,
) -> Result<Vec<Outcome>, DetectionError> {
    let thresholds = read_thresholds(run, rate)?;
    let mut files: Vec<(usize, String)> =
        thresholds.keys().map(|(r, t, _)| (*r, t.clone())).collect();
    files.sort();
    files.dedup();
    let mut out = Vec::new();
    for (round, task) in files {
        let path = run
            .join("windows")
            .join(format!("round{round:02}_{task}.csv"));
        let mut rd = csv::Reader::from_path(&path).map_err(|e| file_err(&path, e))?;
        let mut seen: BTreeMap<(String, String, u64), bool> = BTreeMap::new();
        for row in rd.deserialize::<WindowRow>() {
            let row = row.map_err(|e| file_err(&path, e))?;
            let (Some(t0), Some(thr)) = (
                row.injection_step,
                thresholds.get(&(round, task.clone(), row.method.clone())),
            ) else {
                continue;
            };
            let end = row.t + window.max(1) - 1;
            let hit = end >= t0 && end < t0 + horizon && row.r_a < *thr;
            *seen
                .entry((row.method, row.set, row.episode_seed))
                .or_default() |= hit;
        }
        out.extend(
            seen.into_iter()
                .map(|((method, fault, seed), detected)| Outcome {
                    round,
                    task: task.clone(),
                    method,
                    fault,
                    seed,
                    detected,
                }),
        );
    }
    Ok(out)
}

/// Detection rate of one method on one task × kind within one v_h bucket, over rounds.
#[derive(Debug, Clone, Serialize)]
pub struct BucketRate {
    /// The view v_h is measured on.
    pub measure: &'static str,
    /// Task.
    pub task: String,
    /// Fault kind.
    pub fault: String,
    /// Method.
    pub method: String,
    /// The v_h bucket, `[lo, hi)`.
    pub bucket: String,
    /// Episodes in the bucket (one count per episode, not per round).
    pub episodes: usize,
    /// Share of (round, episode) pairs detected within the horizon.
    pub detected: f64,
}

/// The episodes of one (task, kind, method, bucket) cell and their (round, episode) outcomes.
#[derive(Default)]
struct Tally {
    seeds: Vec<u64>,
    hits: usize,
    trials: usize,
}

/// Detection rates by the bucket of v_h on `measure`'s view, joined on (task, kind, seed);
/// episodes without a visibility row are left out.
pub fn by_bucket(
    vis: &[EpisodeVisibility],
    outcomes: &[Outcome],
    measure: Measure,
) -> Vec<BucketRate> {
    let index: HashMap<(&str, &str, u64), usize> = vis
        .iter()
        .map(|v| ((v.task, v.fault, v.seed), bucket(v.horizon_on(measure))))
        .collect();
    let mut acc: BTreeMap<(String, String, String, usize), Tally> = BTreeMap::new();
    for o in outcomes {
        let Some(&b) = index.get(&(o.task.as_str(), o.fault.as_str(), o.seed)) else {
            continue;
        };
        let e = acc
            .entry((o.task.clone(), o.fault.clone(), o.method.clone(), b))
            .or_default();
        if !e.seeds.contains(&o.seed) {
            e.seeds.push(o.seed);
        }
        e.hits += usize::from(o.detected);
        e.trials += 1;
    }
    acc.into_iter()
        .map(|((task, fault, method, b), t)| BucketRate {
            measure: measure.name(),
            task,
            fault,
            method,
            bucket: bucket_label(b),
            episodes: t.seeds.len(),
            detected: t.hits as f64 / t.trials.max(1) as f64,
        })
        .collect()
}

/// The number of buckets (for tables that list every one).
pub const N_BUCKETS: usize = BUCKET_EDGES.len() + 1;

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) {
        std::fs::create_dir_all(dir.join("windows")).unwrap();
        std::fs::create_dir_all(dir.join("rounds")).unwrap();
        std::fs::write(dir.join(name), text).unwrap();
    }

    fn vis(seed: u64, v1: f64, v2: f64) -> EpisodeVisibility {
        EpisodeVisibility {
            task: "door",
            fault: "stuck_at_zero",
            seed,
            joints: "1".into(),
            injection_step: 3,
            reproduced: true,
            success: false,
            lags: [v1, v2, 5.0, 5.0, 5.0],
            dims: [0; super::super::LAGS],
            state_lags: [v1 * 10.0, v2 * 10.0, 5.0, 5.0, 5.0],
            state_dims: [0; super::super::LAGS],
        }
    }

    #[test]
    fn outcomes_follow_the_window_ends_of_the_horizon() {
        let dir = std::env::temp_dir().join(format!("vis-detect-{}", std::process::id()));
        write(
            &dir,
            "episode_alarm.csv",
            "round,task,fault,method,n,target_episode_far,threshold,shape\n\
             0,door,stuck_at_zero,knn,2,0.01,0.5,constant\n\
             0,door,stuck_at_zero,knn,2,0.01,9.0,phase\n\
             0,door,stuck_at_zero,knn,2,0.05,0.7,constant\n",
        );
        // t0 = 3, window 3, horizon 3: windows t = 1, 2, 3 (ends 3, 4, 5) count.
        // Seed 1 dips at t = 0 (ends at 2: early, not a detection) and t = 4 (ends at 6: late).
        // Seed 2 dips at t = 3 (ends at 5: the last that counts). Normal rows are skipped.
        write(
            &dir,
            "windows/round00_door.csv",
            "round,task,method,set,episode_seed,n_joints,injection_step,t,r_a\n\
             0,door,knn,eval,9,,,0,0.1\n\
             0,door,knn,stuck_at_zero,1,1,3,0,0.1\n\
             0,door,knn,stuck_at_zero,1,1,3,1,0.9\n\
             0,door,knn,stuck_at_zero,1,1,3,2,0.9\n\
             0,door,knn,stuck_at_zero,1,1,3,3,0.9\n\
             0,door,knn,stuck_at_zero,1,1,3,4,0.1\n\
             0,door,knn,stuck_at_zero,2,1,3,3,0.4\n",
        );
        let o = read_outcomes(&dir, 0.01, 3, 3).unwrap();
        let got: Vec<(u64, bool)> = o.iter().map(|o| (o.seed, o.detected)).collect();
        assert_eq!(got, vec![(1, false), (2, true)]);
        // At 5 % the threshold is 0.7: seed 1 still only dips outside the horizon.
        let o5 = read_outcomes(&dir, 0.05, 3, 3).unwrap();
        assert_eq!(o5.iter().filter(|o| o.detected).count(), 1);
        assert!(matches!(
            read_outcomes(&dir, 0.02, 3, 3),
            Err(DetectionError::NoThreshold(..))
        ));
        let v = [vis(1, 0.05, 0.02), vis(2, 0.3, 2.0)];
        let cells = |m| {
            by_bucket(&v, &o, m)
                .iter()
                .map(|r| (r.measure, r.bucket.clone(), r.episodes, r.detected))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            cells(Measure::Observation),
            vec![
                ("observation", "[0, 0.1)".to_string(), 1, 0.0),
                ("observation", "[1, inf)".to_string(), 1, 1.0)
            ]
        );
        // On the state (10x here) seed 1 moves to [0.5, 1).
        assert_eq!(
            cells(Measure::State),
            vec![
                ("state", "[0.5, 1)".to_string(), 1, 0.0),
                ("state", "[1, inf)".to_string(), 1, 1.0)
            ]
        );
        // A run still in its rounds: the thresholds come from the round records.
        std::fs::remove_file(dir.join("episode_alarm.csv")).unwrap();
        assert!(matches!(
            read_outcomes(&dir, 0.01, 3, 3),
            Err(DetectionError::NoThreshold(..))
        ));
        write(
            &dir,
            "rounds/round00.json",
            r#"{"round": 0, "episode_alarm": [
                {"shape": "constant", "round": 0, "task": "door", "method": "knn",
                 "fault": "stuck_at_zero", "target_episode_far": 0.01, "threshold": 0.5},
                {"shape": "phase", "round": 0, "task": "door", "method": "knn",
                 "fault": "stuck_at_zero", "target_episode_far": 0.01, "threshold": 9.0},
                {"shape": "constant", "round": 0, "task": "door", "method": "oc_svm_abs",
                 "fault": "stuck_at_zero", "target_episode_far": 0.01, "threshold": 0.5}]}"#,
        );
        write(&dir, "rounds/selection.json", "{}");
        let mut windows = std::fs::read_to_string(dir.join("windows/round00_door.csv")).unwrap();
        windows.push_str("0,door,ocsvm_abs,stuck_at_zero,1,1,3,2,0.1\n");
        write(&dir, "windows/round00_door.csv", &windows);
        let from_records = read_outcomes(&dir, 0.01, 3, 3).unwrap();
        assert_eq!(&from_records[..2], &o[..]);
        // The record's serde name meets the window file's key.
        assert_eq!(
            (from_records[2].method.as_str(), from_records[2].detected),
            ("ocsvm_abs", true)
        );
        write(&dir, "rounds/round01.json", "not json");
        assert!(matches!(
            read_outcomes(&dir, 0.01, 3, 3),
            Err(DetectionError::File { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
        let err = read_outcomes(&dir, 0.01, 3, 3).unwrap_err().to_string();
        assert!(err.contains("no such run folder"), "{err}");
    }
}
