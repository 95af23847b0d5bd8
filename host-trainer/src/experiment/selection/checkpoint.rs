//! The selection's checkpoint: every finished unit of the work list (one fit and the
//! candidates it serves) is written to its own file as soon as it finishes, so a selection
//! that is interrupted (the paper profile's takes hours) resumes where it stopped. Every unit
//! is seeded alone, so a reloaded unit holds exactly what computing it again would give; a
//! file written under another configuration is refused, never mixed in.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::criterion::CandidateResult;
use crate::experiment::error::ExperimentError;

/// A finished unit: (index in the task's candidate list, result) of each candidate it
/// served, and the worker seconds it took.
pub(super) type UnitResults = (Vec<(usize, CandidateResult)>, f64);

/// One finished unit as its file holds it.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct UnitFile {
    /// The run's configuration (as `--resume` compares it): a unit of another is refused.
    config: String,
    /// (index in the task's candidate list, result) of each candidate the unit served.
    results: Vec<(usize, CandidateResult)>,
    /// Worker seconds the unit took when it was computed.
    seconds: f64,
}

/// Where the finished units go (`<dir>/<task>-<first candidate>.json`) and whether earlier
/// ones are reloaded.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    dir: PathBuf,
    config: String,
    reload: bool,
}

impl Checkpoint {
    /// Units are written to `dir` under the configuration key `config`; with `reload`, the
    /// units an earlier run of the same configuration wrote there are read back instead of
    /// recomputed.
    pub fn new(dir: &Path, config: String, reload: bool) -> Self {
        Self {
            dir: dir.to_path_buf(),
            config,
            reload,
        }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.json"))
    }

    /// The unit `name`'s results and seconds if it was finished earlier (and reloading is
    /// on); `expect` lists its candidates' indices, which the file must hold in that order.
    pub(super) fn load(
        &self,
        name: &str,
        expect: &[usize],
    ) -> Result<Option<UnitResults>, ExperimentError> {
        if !self.reload {
            return Ok(None);
        }
        let path = self.path(name);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(None);
        };
        let unit: UnitFile =
            serde_json::from_str(&text).map_err(|error| ExperimentError::ResumeUnreadable {
                path: path.clone(),
                error,
            })?;
        let indices: Vec<usize> = unit.results.iter().map(|(i, _)| *i).collect();
        if unit.config != self.config || indices != expect {
            return Err(ExperimentError::ResumeOtherConfig { path });
        }
        Ok(Some((unit.results, unit.seconds)))
    }

    /// Writes the unit `name` (atomically: a unit is on disk whole or not at all).
    pub(super) fn save(
        &self,
        name: &str,
        results: &[(usize, CandidateResult)],
        seconds: f64,
    ) -> Result<(), ExperimentError> {
        std::fs::create_dir_all(&self.dir).map_err(|e| ExperimentError::io(&self.dir, e))?;
        let unit = UnitFile {
            config: self.config.clone(),
            results: results.to_vec(),
            seconds,
        };
        let path = self.path(name);
        sim_host::atomic_file::write_atomic(&path, serde_json::to_string(&unit)?)
            .map_err(|e| ExperimentError::io(&path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::selection::Choice;

    fn result(label: &str, criterion: f64) -> CandidateResult {
        CandidateResult {
            choice: Choice::default(),
            label: label.into(),
            criterion: Some(criterion),
            per_edit: Vec::new(),
            per_edit_detection: Vec::new(),
            error: None,
            seed_mean: None,
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ckpt-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_saved_unit_reloads_only_when_asked_and_only_under_its_configuration() {
        let dir = temp_dir("reload");
        let unit = vec![(3, result("k=5", 0.75)), (4, result("k=20", 0.5))];
        Checkpoint::new(&dir, "cfg A".into(), false)
            .save("door-3", &unit, 1.5)
            .unwrap();
        // Without reloading, nothing is read back.
        let fresh = Checkpoint::new(&dir, "cfg A".into(), false);
        assert!(fresh.load("door-3", &[3, 4]).unwrap().is_none());
        let again = Checkpoint::new(&dir, "cfg A".into(), true);
        let (got, seconds) = again.load("door-3", &[3, 4]).unwrap().unwrap();
        assert_eq!(seconds, 1.5);
        assert_eq!(got.len(), 2);
        assert_eq!(got[1].1.label, "k=20");
        assert_eq!(got[0].1.criterion, Some(0.75));
        // A unit not written yet is simply computed.
        assert!(again.load("lift-3", &[3, 4]).unwrap().is_none());
        // Another configuration, or another candidate list, is refused by name.
        let other = Checkpoint::new(&dir, "cfg B".into(), true);
        let err = other.load("door-3", &[3, 4]).unwrap_err().to_string();
        assert!(err.contains("door-3.json"), "{err}");
        assert!(again.load("door-3", &[3]).is_err());
        std::fs::write(dir.join("door-9.json"), b"{\"config\":").unwrap();
        let err = again.load("door-9", &[9]).unwrap_err().to_string();
        assert!(err.contains("unreadable"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
