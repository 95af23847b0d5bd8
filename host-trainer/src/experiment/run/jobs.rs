//! The round's job checkpoint: each (task, method) job of a round writes its scores to
//! `rounds/jobs/round<r>_<task>_<method>.json` as soon as it finishes, and `--resume` reloads
//! the finished ones, so a round interrupted part-way (a paper round fits AVRIL six times and
//! takes 10–35 minutes) loses at most the jobs that were running. Scores are kept as f64 bits:
//! exact, NaN included. A file of another configuration is refused, never mixed in; the files
//! of a round are removed once its `round<r>.json` is written.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::resume::load_record;
use super::write;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::{Method, MethodScores};

/// Where a run's job files go, under which configuration key, and whether earlier ones are
/// reloaded.
pub struct JobCheckpoint {
    dir: PathBuf,
    key: String,
    reload: bool,
}

/// One finished job as its file holds it.
#[derive(Serialize, Deserialize)]
struct JobFile {
    config: String,
    val: Vec<Vec<u64>>,
    eval: Vec<Vec<u64>>,
    faulty: Vec<Vec<Vec<u64>>>,
    train_seconds: f64,
    score_seconds: f64,
    note: String,
}

fn bits(v: &[Vec<f64>]) -> Vec<Vec<u64>> {
    v.iter()
        .map(|e| e.iter().map(|x| x.to_bits()).collect())
        .collect()
}

fn floats(v: Vec<Vec<u64>>) -> Vec<Vec<f64>> {
    (v.into_iter())
        .map(|e| e.into_iter().map(f64::from_bits).collect())
        .collect()
}

impl JobCheckpoint {
    /// Job files in `<run>/rounds/jobs`, for the configuration key `key`.
    pub fn new(run_dir: &Path, key: String, reload: bool) -> Self {
        Self {
            dir: run_dir.join("rounds").join("jobs"),
            key,
            reload,
        }
    }

    fn path(&self, round: usize, task: &str, method: Method) -> PathBuf {
        self.dir
            .join(format!("round{round:02}_{task}_{}.json", method.key()))
    }

    /// The job's scores if an earlier run of this configuration finished it (and reloading is
    /// on).
    pub fn load(
        &self,
        round: usize,
        task: &str,
        method: Method,
    ) -> Result<Option<MethodScores>, ExperimentError> {
        if !self.reload {
            return Ok(None);
        }
        let path = self.path(round, task, method);
        let file: Option<JobFile> = load_record(&path, &self.key, |f: &JobFile| &f.config)?;
        Ok(file.map(|f| MethodScores {
            val: floats(f.val),
            eval: floats(f.eval),
            faulty: f.faulty.into_iter().map(floats).collect(),
            train_seconds: f.train_seconds,
            score_seconds: f.score_seconds,
            note: f.note,
        }))
    }

    /// Writes a finished job's scores (atomically: a file that exists is whole).
    pub fn save(
        &self,
        round: usize,
        task: &str,
        method: Method,
        scores: &MethodScores,
    ) -> Result<(), ExperimentError> {
        super::create_dir(&self.dir)?;
        let file = JobFile {
            config: self.key.clone(),
            val: bits(&scores.val),
            eval: bits(&scores.eval),
            faulty: scores.faulty.iter().map(|k| bits(k)).collect(),
            train_seconds: scores.train_seconds,
            score_seconds: scores.score_seconds,
            note: scores.note.clone(),
        };
        write(
            &self.path(round, task, method),
            serde_json::to_string(&file)?,
        )
    }

    /// Removes round `round`'s job files (its record now holds what they gave), and any
    /// temporary file a killed writer left of them.
    pub fn clear(&self, round: usize) {
        let prefix = format!("round{round:02}_");
        if let Ok(entries) = std::fs::read_dir(&self.dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.strip_prefix('.').unwrap_or(&name).starts_with(&prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        // Gone when empty (the last round's); a non-empty folder keeps other rounds' files.
        let _ = std::fs::remove_dir(&self.dir);
    }
}
