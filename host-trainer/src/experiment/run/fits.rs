//! The (task, method) trainings of a run, each with its selected configuration, fitted round
//! by round.

use rayon::prelude::*;

use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::{
    builds_artifacts, run_method, split, AvrilArtifacts, Method, MethodScores, Split, TaskData,
};
use crate::experiment::selection::{self, SelectionRecord};

use super::JobCheckpoint;

/// The (task, method) trainings of a run, each with its selected configuration (the
/// selection's choice applied to the shared protocol): what the pipeline fits every round, and
/// what a severity sweep refits from a finished run's records.
pub struct Fits {
    /// (index into the tasks' data, method), in fitting order.
    pub jobs: Vec<(usize, Method)>,
    configs: Vec<PipelineConfig>,
}

/// A round's splits (one per task) and every job's scores (with round-0 AVRIL artefacts when
/// asked for), in job order.
pub type RoundFits = (Vec<Split>, Vec<(MethodScores, Option<AvrilArtifacts>)>);

impl Fits {
    /// Every task × `methods`, configured by `selection` (no record: `cfg` as it is).
    pub fn new(
        cfg: &PipelineConfig,
        data: &[TaskData],
        methods: &[Method],
        selection: &[SelectionRecord],
    ) -> Fits {
        let jobs: Vec<(usize, Method)> = (0..data.len())
            .flat_map(|t| methods.iter().map(move |&m| (t, m)))
            .collect();
        let configs = jobs
            .iter()
            .map(|&(t, m)| selection::configured(cfg, data[t].task, m, selection))
            .collect();
        Fits { jobs, configs }
    }

    /// The configuration task `t` × `m` runs with (`cfg` for a job not in the list).
    pub fn config_of<'a>(
        &'a self,
        cfg: &'a PipelineConfig,
        t: usize,
        m: Method,
    ) -> &'a PipelineConfig {
        self.jobs
            .iter()
            .position(|&j| j == (t, m))
            .map_or(cfg, |i| &self.configs[i])
    }

    /// Round `round`: every job fitted on the round's normal split and scored on every episode
    /// of its task (`protocol.threads` workers); `done` is called after each job. With `jobs`,
    /// each finished job's scores are saved there and a job an earlier run finished is
    /// reloaded instead of fitted (not the jobs that keep artefacts: their detector files
    /// need the fit).
    pub fn round(
        &self,
        cfg: &PipelineConfig,
        data: &[TaskData],
        round: usize,
        keep_artifacts: bool,
        jobs: Option<&JobCheckpoint>,
        done: &(dyn Fn() + Sync),
    ) -> Result<RoundFits, ExperimentError> {
        let splits: Vec<Split> = data
            .iter()
            .map(|d| split(cfg, d.normal.len(), round))
            .collect::<Result<_, _>>()?;
        let results: Vec<(MethodScores, Option<AvrilArtifacts>)> =
            crate::collect::thread_pool(cfg.protocol.threads)?.install(|| {
                self.jobs
                    .par_iter()
                    .map(|&(t, m)| {
                        let task = data[t].task.name();
                        // Saved scores alone would not rebuild a job's detector files.
                        let file = jobs.filter(|_| !builds_artifacts(m, keep_artifacts));
                        let saved = file.map(|f| f.load(round, task, m)).transpose()?;
                        if let Some(scores) = saved.flatten() {
                            done();
                            return Ok((scores, None));
                        }
                        let r = run_method(
                            self.config_of(cfg, t, m),
                            &data[t],
                            &splits[t],
                            m,
                            round,
                            keep_artifacts,
                        )?;
                        if let Some(f) = file {
                            f.save(round, task, m, &r.0)?;
                        }
                        done();
                        Ok::<_, ExperimentError>(r)
                    })
                    .collect::<Result<_, _>>()
            })?;
        Ok((splits, results))
    }
}
