//! A task's episodes for a run: collected, or reused from the data folder when the files hold
//! what the run's configuration collects, and the Fig. 3 pair re-simulated.

use std::path::{Path, PathBuf};

use sim_host::{Env, Task};

use super::DataSource;
use crate::collect::{
    collect_task, make_controller, resolve_controller, run_one, set_name_of, set_path, write_task,
    CollectConfig,
};
use crate::dataset::{read_episodes, Episode};
use crate::error::CollectError;
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::TaskData;

/// The collection configuration of `task` in a run of `cfg`.
pub(crate) fn collect_config(cfg: &PipelineConfig, task: Task) -> CollectConfig {
    let models = PathBuf::from(&cfg.collect.models_dir);
    CollectConfig {
        controller: resolve_controller(cfg.collect.controller, task, &models),
        models_dir: models,
        seed: cfg.collect.seed,
        threads: cfg.protocol.threads,
        horizon: cfg.collect.horizon,
        sensor: cfg.collect.sensor,
        env_preset: cfg.collect.env_preset,
        faults: cfg.collect.faults.clone(),
        params: cfg.collect.params.clone(),
        ..CollectConfig::new(task, cfg.collect.episodes)
    }
}

/// Why an episode set on disk is not what `ccfg` would collect, if it is not.
pub(crate) fn mismatch(
    ccfg: &CollectConfig,
    kind: Option<sim_host::FaultKind>,
    set: &crate::dataset::EpisodeSet,
) -> Option<String> {
    let a = &set.attrs;
    let field = |k: &str| a.get(k).map_or("none", String::as_str).to_string();
    let controller = set_name_of(ccfg.controller);
    if field("controller") != controller {
        return Some(format!(
            "controller {} where this run uses {controller}",
            field("controller")
        ));
    }
    if field("collect_seed") != ccfg.seed.to_string() {
        return Some(format!(
            "collection seed {} where this run uses {}",
            field("collect_seed"),
            ccfg.seed
        ));
    }
    if set.records.len() != ccfg.episodes {
        return Some(format!(
            "{} episodes where this run uses {}",
            set.records.len(),
            ccfg.episodes
        ));
    }
    if set.config != ccfg.env_config() {
        return Some("another environment configuration".into());
    }
    // A faulty set holds the faults this run would draw (parameters included).
    let kind = kind?;
    let want = crate::collect::fault_specs(ccfg, kind);
    let got = set.records.iter().map(|r| r.fault.as_ref());
    (!got.eq(want.iter().map(Some))).then(|| {
        format!(
            "other {} faults than this run draws ({})",
            kind.name(),
            ccfg.params.describe(kind)
        )
    })
}

/// The sets of a task: the normal one (`None`), then one per configured fault kind.
fn kinds(ccfg: &CollectConfig) -> impl Iterator<Item = Option<sim_host::FaultKind>> + '_ {
    std::iter::once(None).chain(ccfg.faults.iter().copied().map(Some))
}

fn reusable(ccfg: &CollectConfig, dir: &Path) -> Option<Vec<crate::dataset::EpisodeSet>> {
    let mut sets = Vec::new();
    for kind in kinds(ccfg) {
        let set = read_episodes(&set_path(dir, ccfg.task, kind)).ok()?;
        if mismatch(ccfg, kind, &set).is_some() {
            return None;
        }
        sets.push(set);
    }
    Some(sets)
}

/// The first episode file of the task in `dir` that collecting would overwrite although it
/// holds other data (or cannot be read), with the reason.
fn overwrite_conflict(ccfg: &CollectConfig, dir: &Path) -> Option<String> {
    kinds(ccfg).find_map(|kind| {
        let path = set_path(dir, ccfg.task, kind);
        if !path.exists() {
            return None;
        }
        let why = match read_episodes(&path) {
            Ok(set) => mismatch(ccfg, kind, &set)?,
            Err(e) => format!("unreadable ({e})"),
        };
        Some(format!("{}: {why}", path.display()))
    })
}

/// Collects (or reuses from `data_dir`) a task's episodes and builds its [`TaskData`], with the
/// Fig. 3 pair: the first single-joint stuck-at-zero episode (injection at step 3 preferred)
/// and the same seed re-simulated without the fault.
pub fn prepare_task(
    cfg: &PipelineConfig,
    task: Task,
    data_dir: &Path,
    progress: bool,
) -> Result<(TaskData, DataSource), ExperimentError> {
    task_data(cfg, task, data_dir, progress, true)
}

/// A task's episodes from `data_dir` as a finished run wrote them; never collects, and fails
/// naming the folder when the files do not match `cfg`.
pub fn load_task(
    cfg: &PipelineConfig,
    task: Task,
    data_dir: &Path,
) -> Result<TaskData, ExperimentError> {
    task_data(cfg, task, data_dir, false, false).map(|(d, _)| d)
}

/// A task's normal episodes from `data_dir` as a finished run wrote them (as the detector
/// receives them); refused, naming the file, when they are not what `cfg` collects.
pub fn load_normal(
    cfg: &PipelineConfig,
    task: Task,
    data_dir: &Path,
) -> Result<Vec<Episode>, ExperimentError> {
    let ccfg = collect_config(cfg, task);
    let path = set_path(data_dir, task, None);
    let set = read_episodes(&path).map_err(|error| ExperimentError::Episodes {
        path: path.clone(),
        error,
    })?;
    match mismatch(&ccfg, None, &set) {
        Some(why) => Err(ExperimentError::Mismatch { path, why }),
        None => Ok(cfg.collect.sensor.received(set.episodes())),
    }
}

fn task_data(
    cfg: &PipelineConfig,
    task: Task,
    data_dir: &Path,
    progress: bool,
    collect: bool,
) -> Result<(TaskData, DataSource), ExperimentError> {
    let ccfg = CollectConfig {
        progress,
        ..collect_config(cfg, task)
    };
    super::create_dir(data_dir)?;
    let (sets, summary) = match reusable(&ccfg, data_dir).filter(|_| cfg.collect.reuse || !collect)
    {
        Some(s) => (s, None),
        None if !collect => {
            return Err(ExperimentError::NoEpisodes {
                dir: data_dir.to_path_buf(),
                task,
            })
        }
        None => {
            // Reuse on and the files differ: they are someone's data, not a stale cache.
            if let Some(conflict) =
                overwrite_conflict(&ccfg, data_dir).filter(|_| cfg.collect.reuse)
            {
                return Err(ExperimentError::Overwrite { conflict });
            }
            let data = collect_task(&ccfg)?;
            let summary = write_task(&ccfg, &data, data_dir)?;
            let sets = std::iter::once(&data.normal)
                .chain(&data.faulty)
                .map(|s| crate::collect::to_episode_set(&ccfg, s))
                .collect();
            (sets, Some(summary))
        }
    };
    let received = |s: &crate::dataset::EpisodeSet| cfg.collect.sensor.received(s.episodes());
    let normal = received(&sets[0]);
    let faulty: Vec<_> = ccfg
        .faults
        .iter()
        .zip(&sets[1..])
        .map(|(&k, s)| (k, received(s)))
        .collect();
    // The Fig. 3 pair re-simulates one episode: the pipeline's business, not a reader's.
    let trace_pair = if collect {
        trace_pair(&ccfg, &faulty[0].1)?
    } else {
        None
    };
    let files = kinds(&ccfg)
        .map(|k| set_path(data_dir, task, k).display().to_string())
        .collect();
    Ok((
        TaskData {
            task,
            normal,
            faulty,
            trace_pair,
        },
        DataSource {
            task: task.name().into(),
            controller: set_name_of(ccfg.controller).into(),
            collected: summary.is_some(),
            summary,
            files,
        },
    ))
}

fn trace_pair(
    ccfg: &CollectConfig,
    faulty: &[Episode],
) -> Result<Option<(Episode, Episode)>, ExperimentError> {
    let single = |e: &&Episode| e.fault.as_ref().is_some_and(|f| f.joints.len() == 1);
    let pick = faulty
        .iter()
        .filter(single)
        .find(|e| e.fault.as_ref().is_some_and(|f| f.injection_step == 3))
        .or_else(|| faulty.iter().find(single));
    let Some(f) = pick else { return Ok(None) };
    let run = || -> Result<_, CollectError> {
        let mut env = Env::new(ccfg.env_config())?;
        let mut ctl = make_controller(ccfg.controller, ccfg.task, &ccfg.models_dir)?;
        Ok(run_one(&mut env, ctl.as_mut(), f.seed, None)?)
    };
    let rec = run()?;
    let normal = ccfg.sensor.received(vec![Episode::from_record(&rec)]);
    Ok(normal.into_iter().next().map(|n| (n, f.clone())))
}
