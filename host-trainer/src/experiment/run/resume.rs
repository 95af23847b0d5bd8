//! What `--resume` reloads: the record files of the finished rounds and of the selection
//! (`rounds/`), each keyed by the run's configuration.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::Timing;
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::{AlarmEntry, AucEntry, EpisodeAlarmEntry, RewardTrace};
use crate::experiment::selection::SelectionRecord;

/// One finished round as `rounds/round<r>.json` records it: what `--resume` reloads instead
/// of recomputing. Written atomically once the round's files are all on disk.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct RoundRecord {
    /// The run's configuration (TOML, threads left out): a resumed run must match it.
    pub(super) config: String,
    pub(super) round: usize,
    pub(super) seed: u64,
    pub(super) auc: Vec<AucEntry>,
    pub(super) alarm: Vec<AlarmEntry>,
    pub(super) episode_alarm: Vec<EpisodeAlarmEntry>,
    pub(super) timings: Vec<Timing>,
    pub(super) thresholds: Vec<(String, f64)>,
    pub(super) traces: Vec<(String, RewardTrace)>,
}

/// The selection stage's records with the configuration they were made for.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct SelectionFile {
    pub(super) config: String,
    pub(super) records: Vec<SelectionRecord>,
}

/// The configuration as a resumed run must find it (the thread count may differ).
pub(super) fn resume_key(cfg: &PipelineConfig) -> String {
    let mut c = cfg.clone();
    c.protocol.threads = 1;
    c.to_toml_string()
}

/// The configuration as a reloaded selection must find it: [`resume_key`] with the slice of
/// rounds (`first_round`, `rounds`) put back to the profile's. The selection reads round 0's
/// split whatever the slice, so every slice of one protocol shares one selection: copy
/// `rounds/selection.json` (or `rounds/selection/`) into a slice's folder and `--resume` reloads
/// it. A run of the profile's own rounds has the key it had before slices shared it.
pub(super) fn selection_key(cfg: &PipelineConfig) -> String {
    let whole = PipelineConfig::profile(cfg.profile).protocol;
    let mut c = cfg.clone();
    c.protocol.first_round = whole.first_round;
    c.protocol.rounds = whole.rounds;
    resume_key(&c)
}

/// A record file of an earlier, interrupted run of the same configuration, if there is one.
pub(super) fn load_record<T: serde::de::DeserializeOwned>(
    path: &Path,
    key: &str,
    config_of: impl Fn(&T) -> &str,
) -> Result<Option<T>, ExperimentError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(None);
    };
    let rec: T =
        serde_json::from_str(&text).map_err(|error| ExperimentError::ResumeUnreadable {
            path: path.to_path_buf(),
            error,
        })?;
    if config_of(&rec) != key {
        return Err(ExperimentError::ResumeOtherConfig {
            path: path.to_path_buf(),
        });
    }
    Ok(Some(rec))
}
