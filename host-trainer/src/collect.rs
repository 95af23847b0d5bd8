//! Episode collection with the paper's protocol (Section IV-B): per task, N normal episodes
//! (successful ones only: seeds are drawn in order until N succeed, the failures are counted)
//! and N faulty episodes per fault kind (stuck-at-zero, stuck-at-constant), each on 1–3 random
//! joints from a control step uniform in [1, 5] (`FaultSpec::sample`). Faulty episodes are kept
//! whatever their outcome.
//!
//! Episodes run in parallel (a local rayon pool of `threads` workers, one `Env` and one
//! controller per worker task), are recorded by `sim_host::dataset::record_episode` and written in
//! sim-host's episode format, one file per task × set, with the controller, the collection seed
//! and the counts in the file's metadata.
//!
//! Seeds: with collection seed S, the normal set tries episode seeds S·2³² + i (i = 0, 1, …),
//! stuck-at-zero uses S·2³² + 2²⁴ + i, stuck-at-constant S·2³² + 2²⁵ + i (i < N), so no two sets
//! share a seed. The fault specs of a set come from one ChaCha8 stream seeded by S and the kind,
//! drawn in episode order, so a collection is reproducible and independent of the thread count.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use progress::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sim_host::dataset::{record_episode, EpisodeRecord};
use sim_host::{
    Env, EnvConfig, EnvPreset, FaultError, FaultKind, FaultSpec, ParamRanges, PoolError, Task,
};

use crate::controller::{Controller, ScriptedController};
use crate::dataset::{write_episodes, EpisodeSet};
use crate::error::{CollectError, ControllerError};

mod sensor;
pub use sensor::SensorProfile;

/// Both fault kinds, in the order sets are collected and reported.
pub const FAULT_KINDS: [FaultKind; 2] = [FaultKind::StuckAtZero, FaultKind::StuckAtConstant];

/// Which controller drives the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// sim-host's scripted waypoint controller.
    Scripted,
    /// The trained SAC policy `models/<task>_policy.safetensors`.
    Sac,
}

/// Where the shipped SAC policy of `task` lives under `models_dir`.
pub fn policy_path(models_dir: &Path, task: Task) -> PathBuf {
    models_dir.join(format!("{}_policy.safetensors", task.name()))
}

/// The controller to use: the explicit choice, else `sac` when the task's policy file exists
/// under `models_dir`, else `scripted`.
pub fn resolve_controller(
    choice: Option<ControllerKind>,
    task: Task,
    models_dir: &Path,
) -> ControllerKind {
    choice.unwrap_or(if policy_path(models_dir, task).exists() {
        ControllerKind::Sac
    } else {
        ControllerKind::Scripted
    })
}

/// Builds a controller: the scripted one, or the SAC policy `models_dir/<task>_policy.safetensors`
/// (`host_trainer::sac::SacController`; a missing file or a policy of another task is an error).
pub fn make_controller(
    kind: ControllerKind,
    task: Task,
    models_dir: &Path,
) -> Result<Box<dyn Controller>, ControllerError> {
    match kind {
        ControllerKind::Scripted => Ok(Box::new(ScriptedController::new(task))),
        ControllerKind::Sac => {
            let path = policy_path(models_dir, task);
            let c = match crate::sac::controller::SacController::load(&path) {
                Ok(c) => c,
                Err(e) => {
                    let message = format!("{e:#}");
                    return Err(ControllerError::SacLoad { path, message });
                }
            };
            if let Some(t) = c.task() {
                if t != task.name() {
                    return Err(ControllerError::WrongTask {
                        path,
                        found: t.to_string(),
                        want: task,
                    });
                }
            }
            // A policy of another observation length would act on every step with the zero
            // action (its fallback): refuse it before it records a single episode.
            let want = Env::new(sim_host::EnvConfig::new(task))?.obs_dim();
            if c.obs_dim() != want {
                return Err(ControllerError::ObsDim {
                    path,
                    policy: c.obs_dim(),
                    task,
                    env: want,
                });
            }
            Ok(Box::new(c))
        }
    }
}

/// What to collect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectConfig {
    /// Task.
    pub task: Task,
    /// Episodes per set (normal, and each fault kind); the paper: 1000.
    pub episodes: usize,
    /// Controller.
    pub controller: ControllerKind,
    /// Folder of the shipped policies.
    pub models_dir: PathBuf,
    /// Collection seed S (see the module docs).
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// Control steps per episode (`None`: sim-host's default, 100).
    pub horizon: Option<usize>,
    /// Injection steps, inclusive (the paper: 1..=5).
    pub fault_start: (usize, usize),
    /// The fault kinds, one faulty set each (the paper: [`FAULT_KINDS`]).
    pub faults: Vec<FaultKind>,
    /// Fault parameters, fixed or ranges drawn per episode (unset: each kind's default).
    pub params: ParamRanges,
    /// Give up on the normal set after this many attempts per requested episode.
    pub max_attempts_per_episode: usize,
    /// The exogenous sensor: exact, or IMU-like noise with a per-episode bias.
    pub sensor: SensorProfile,
    /// sim-host's environment preset: `paper` (default) or `realistic` (the Panda's joint
    /// velocity limits and its protective stop, a floor; `sim_host::reflex`).
    pub env_preset: EnvPreset,
    /// Show progress bars.
    pub progress: bool,
}

impl CollectConfig {
    /// The paper's protocol for `task` with `episodes` per set and the scripted controller.
    pub fn new(task: Task, episodes: usize) -> Self {
        Self {
            task,
            episodes,
            controller: ControllerKind::Scripted,
            models_dir: PathBuf::from("models"),
            seed: 0,
            threads: default_threads(),
            horizon: None,
            fault_start: (1, 5),
            faults: FAULT_KINDS.to_vec(),
            params: ParamRanges::default(),
            max_attempts_per_episode: 4,
            sensor: SensorProfile::Clean,
            env_preset: EnvPreset::Paper,
            progress: true,
        }
    }

    /// The environment configuration.
    pub fn env_config(&self) -> EnvConfig {
        let mut cfg = EnvConfig::with_preset(self.task, self.env_preset);
        if let Some(h) = self.horizon {
            cfg.horizon = h;
        }
        self.sensor.configure(&mut cfg);
        cfg
    }

    fn base_seed(&self) -> u64 {
        self.seed.wrapping_shl(32)
    }
}

/// All cores (at least 1).
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A local rayon pool of `threads` workers (at least 1), what a `threads` setting means.
pub fn thread_pool(threads: usize) -> Result<rayon::ThreadPool, PoolError> {
    sim_host::check::thread_pool(threads)
}

/// `f` over `items` on a local pool of `threads` workers that take the items in list order, as
/// from one queue (a long job early in the list starts early, as the list was ordered for), with
/// the results in list order. rayon's `par_iter` would instead split the list in halves.
pub fn map_in_order<T: Sync, R: Send>(
    threads: usize,
    items: &[T],
    f: impl Fn(&T) -> R + Sync,
) -> Result<Vec<R>, PoolError> {
    let mut out: Vec<(usize, R)> = thread_pool(threads)?.install(|| {
        items
            .iter()
            .enumerate()
            .par_bridge()
            .map(|(i, t)| (i, f(t)))
            .collect()
    });
    out.sort_unstable_by_key(|&(i, _)| i);
    Ok(out.into_iter().map(|(_, r)| r).collect())
}

/// The name of a set: `normal` or the fault kind's (`stuck_at_zero`, `stuck_at_constant`).
pub fn set_name(kind: Option<FaultKind>) -> &'static str {
    kind.map_or("normal", FaultKind::name)
}

/// One collected set with how it was obtained.
#[derive(Debug, Clone)]
pub struct CollectedSet {
    /// `None` for normal operation.
    pub fault_kind: Option<FaultKind>,
    /// The kept episodes.
    pub records: Vec<EpisodeRecord>,
    /// Episodes simulated for this set (normal: successes + failures up to the N-th success).
    pub attempts: usize,
    /// Episodes that failed the task among `attempts` (dropped from a normal set, kept in a
    /// faulty one).
    pub failures: usize,
    /// Wall time (s).
    pub seconds: f64,
}

/// Summary of one set (for JSON).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SetSummary {
    /// `normal`, `stuck_at_zero` or `stuck_at_constant`.
    pub set: String,
    /// The file written.
    pub file: String,
    /// Episodes kept.
    pub episodes: usize,
    /// Episodes simulated.
    pub attempts: usize,
    /// Failed episodes among them.
    pub failures: usize,
    /// First and last episode seed.
    pub seeds: (u64, u64),
    /// Wall time (s).
    pub seconds: f64,
    /// Simulated episodes per second.
    pub episodes_per_s: f64,
}

/// Summary of a task's collection (for JSON).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CollectSummary {
    /// Task name.
    pub task: String,
    /// Controller used (`scripted`, `sac`).
    pub controller: String,
    /// Collection seed.
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// Control steps per episode.
    pub horizon: usize,
    /// The sets.
    pub sets: Vec<SetSummary>,
    /// Total wall time (s).
    pub seconds: f64,
    /// Simulated episodes per second over all sets.
    pub episodes_per_s: f64,
}

struct Worker {
    env: Env,
    controller: Box<dyn Controller>,
}

/// Runs `jobs` (seed, fault) in parallel and returns their records in job order.
fn run_jobs(
    cfg: &CollectConfig,
    env_cfg: &EnvConfig,
    jobs: &[(u64, Option<FaultSpec>)],
    pb: &ProgressBar,
) -> Result<Vec<EpisodeRecord>, CollectError> {
    // A controller that cannot be built is reported before any thread starts.
    make_controller(cfg.controller, cfg.task, &cfg.models_dir)?;
    let init = || -> Result<Worker, ControllerError> {
        Ok(Worker {
            env: Env::new(env_cfg.clone())?,
            controller: make_controller(cfg.controller, cfg.task, &cfg.models_dir)?,
        })
    };
    thread_pool(cfg.threads)?.install(|| {
        jobs.par_iter()
            .map_init(init, |w, (seed, fault)| {
                let w = w.as_mut().map_err(|e| e.clone())?;
                let r = run_one(&mut w.env, w.controller.as_mut(), *seed, fault.clone())?;
                pb.inc(1);
                Ok(r)
            })
            .collect()
    })
}

/// Records one episode of `controller` on `env` from `seed` with an optional fault.
pub fn run_one(
    env: &mut Env,
    controller: &mut dyn Controller,
    seed: u64,
    fault: Option<FaultSpec>,
) -> Result<EpisodeRecord, FaultError> {
    // record_episode resets the env; the controller is reset right after, before its first act.
    let mut first = true;
    record_episode(env, seed, fault, |e| {
        if first {
            controller.reset(seed);
            first = false;
        }
        controller.act(&e.observation(), e)
    })
}

/// Collects the normal set: seeds in order until `cfg.episodes` succeed.
pub fn collect_normal(cfg: &CollectConfig) -> Result<CollectedSet, CollectError> {
    let env_cfg = cfg.env_config();
    env_cfg.validate()?;
    let start = Instant::now();
    let n = cfg.episodes;
    let pb = progress::bar(n as u64, "normal", "episodes", cfg.progress);
    let mut kept: Vec<EpisodeRecord> = Vec::with_capacity(n);
    let (mut attempts, mut failures) = (0usize, 0usize);
    let max_attempts = n.saturating_mul(cfg.max_attempts_per_episode.max(1)) + 16;
    let mut next = 0u64;
    while kept.len() < n {
        if attempts >= max_attempts {
            return Err(CollectError::TooFewSuccesses {
                kept: kept.len(),
                wanted: n,
                attempts,
            });
        }
        let need = n - kept.len();
        let batch = (need + need / 8 + cfg.threads).min(max_attempts - attempts);
        let jobs: Vec<(u64, Option<FaultSpec>)> = (0..batch as u64)
            .map(|i| (cfg.base_seed().wrapping_add(next + i), None))
            .collect();
        next += batch as u64;
        let records = run_jobs(cfg, &env_cfg, &jobs, &ProgressBar::hidden())?;
        // Keep seed order; stop counting at the n-th success.
        for r in records {
            if kept.len() == n {
                break;
            }
            attempts += 1;
            if r.final_success() {
                kept.push(r);
                pb.inc(1);
            } else {
                failures += 1;
            }
        }
    }
    pb.finish_and_clear();
    Ok(CollectedSet {
        fault_kind: None,
        records: kept,
        attempts,
        failures,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The fault specs of a faulty set, drawn in episode order from the set's stream.
pub fn fault_specs(cfg: &CollectConfig, kind: FaultKind) -> Vec<FaultSpec> {
    let stream = match kind {
        FaultKind::StuckAtZero => 0x5a45_524f,
        FaultKind::StuckAtConstant => 0x434f_4e53,
        // The library's other kinds: one stream each.
        other => 0x4b49_4e44 + other as u64,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ (stream << 16) ^ 0xfa17);
    let (lo, hi) = cfg.fault_start;
    (0..cfg.episodes)
        .map(|_| {
            let mut spec = FaultSpec::sample(&mut rng, kind, lo..=hi);
            // Unset parameters draw nothing, so default sets are the ones collected before
            // parameters were configurable.
            spec.params = cfg.params.draw(kind, &mut rng);
            spec
        })
        .collect()
}

/// Collects the faulty set of `kind` (every episode kept).
pub fn collect_faulty(cfg: &CollectConfig, kind: FaultKind) -> Result<CollectedSet, CollectError> {
    let env_cfg = cfg.env_config();
    env_cfg.validate()?;
    let (lo, hi) = cfg.fault_start;
    if lo > hi || hi >= env_cfg.horizon {
        return Err(CollectError::Injection {
            lo,
            hi,
            horizon: env_cfg.horizon,
        });
    }
    cfg.params
        .check(kind)
        .map_err(|error| CollectError::Params { kind, error })?;
    let start = Instant::now();
    let offset = match kind {
        FaultKind::StuckAtZero => 1u64 << 24,
        FaultKind::StuckAtConstant => 1u64 << 25,
        // Seeds apart from every other set's, as the paper kinds' are.
        other => (24 + other as u64) << 24,
    };
    let jobs: Vec<(u64, Option<FaultSpec>)> = fault_specs(cfg, kind)
        .into_iter()
        .enumerate()
        .map(|(i, f)| (cfg.base_seed().wrapping_add(offset + i as u64), Some(f)))
        .collect();
    let pb = progress::bar(jobs.len() as u64, kind.name(), "episodes", cfg.progress);
    let records = run_jobs(cfg, &env_cfg, &jobs, &pb)?;
    pb.finish_and_clear();
    let failures = records.iter().filter(|r| !r.final_success()).count();
    Ok(CollectedSet {
        fault_kind: Some(kind),
        attempts: records.len(),
        failures,
        records,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The file of a task × set in a collection folder: `<task>_<set>.safetensors`.
pub fn set_path(dir: &Path, task: Task, kind: Option<FaultKind>) -> PathBuf {
    dir.join(format!("{}_{}.safetensors", task.name(), set_name(kind)))
}

/// The episode set (records + metadata) of a collected set.
pub fn to_episode_set(cfg: &CollectConfig, set: &CollectedSet) -> EpisodeSet {
    let mut attrs = BTreeMap::new();
    attrs.insert("set".into(), set_name(set.fault_kind).into());
    attrs.insert(
        "controller".into(),
        serde_json::to_value(cfg.controller)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default(),
    );
    attrs.insert("collect_seed".into(), cfg.seed.to_string());
    attrs.insert("attempts".into(), set.attempts.to_string());
    attrs.insert("failures".into(), set.failures.to_string());
    attrs.insert(
        "fault_start".into(),
        format!("{}..={}", cfg.fault_start.0, cfg.fault_start.1),
    );
    attrs.insert(
        "writer".into(),
        format!("host-trainer {} collect", env!("CARGO_PKG_VERSION")),
    );
    EpisodeSet {
        attrs,
        config: cfg.env_config(),
        records: set.records.clone(),
    }
}

/// A collected task: its normal set and one faulty set per kind.
#[derive(Debug, Clone)]
pub struct TaskCollection {
    /// Normal set.
    pub normal: CollectedSet,
    /// Faulty sets, in the order of [`CollectConfig::faults`].
    pub faulty: Vec<CollectedSet>,
}

/// Collects a task's three sets.
pub fn collect_task(cfg: &CollectConfig) -> Result<TaskCollection, CollectError> {
    if cfg.episodes == 0 {
        return Err(CollectError::NoEpisodes);
    }
    let normal = collect_normal(cfg)?;
    let faulty = cfg
        .faults
        .iter()
        .map(|&k| collect_faulty(cfg, k))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(TaskCollection { normal, faulty })
}

/// Writes a task's sets into `dir` and returns the summary.
pub fn write_task(
    cfg: &CollectConfig,
    data: &TaskCollection,
    dir: &Path,
) -> Result<CollectSummary, CollectError> {
    let mut sets = Vec::new();
    for set in std::iter::once(&data.normal).chain(&data.faulty) {
        let path = set_path(dir, cfg.task, set.fault_kind);
        write_episodes(&path, &to_episode_set(cfg, set))?;
        let seeds = (
            set.records.first().map_or(0, |r| r.seed),
            set.records.last().map_or(0, |r| r.seed),
        );
        sets.push(SetSummary {
            set: set_name(set.fault_kind).into(),
            file: path.display().to_string(),
            episodes: set.records.len(),
            attempts: set.attempts,
            failures: set.failures,
            seeds,
            seconds: set.seconds,
            episodes_per_s: set.attempts as f64 / set.seconds.max(1e-9),
        });
    }
    let seconds: f64 = sets.iter().map(|s| s.seconds).sum();
    let attempts: usize = sets.iter().map(|s| s.attempts).sum();
    Ok(CollectSummary {
        task: cfg.task.name().into(),
        controller: set_name_of(cfg.controller).into(),
        seed: cfg.seed,
        threads: cfg.threads,
        horizon: cfg.env_config().horizon,
        sets,
        seconds,
        episodes_per_s: attempts as f64 / seconds.max(1e-9),
    })
}

/// The controller's name in files and summaries.
pub fn set_name_of(kind: ControllerKind) -> &'static str {
    match kind {
        ControllerKind::Scripted => "scripted",
        ControllerKind::Sac => "sac",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_in_order_keeps_list_order_whatever_finishes_first() {
        let items: Vec<u64> = (0..40).collect();
        // Early items take longest, so they finish last.
        let out = map_in_order(2, &items, |&i| {
            std::thread::sleep(std::time::Duration::from_millis((40 - i) / 4));
            i * 10
        })
        .unwrap();
        assert_eq!(out, items.iter().map(|i| i * 10).collect::<Vec<_>>());
        assert!(map_in_order(1, &[] as &[u8], |&x| x).unwrap().is_empty());
    }

    #[test]
    fn a_policy_of_another_observation_length_is_refused() {
        use crate::sac::{Sac, SacConfig};
        let dir = std::env::temp_dir().join(format!("ht-policy-dim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let want = Env::new(sim_host::EnvConfig::new(Task::Door))
            .unwrap()
            .obs_dim();
        let cfg = SacConfig {
            hidden: vec![8],
            ..SacConfig::default()
        };
        let meta = || std::collections::HashMap::from([("task".to_string(), "door".to_string())]);
        let path = policy_path(&dir, Task::Door);
        Sac::new(&cfg, want + 3, sim_host::ACTION_DIM)
            .unwrap()
            .save_policy(&path, meta())
            .unwrap();
        let e = make_controller(ControllerKind::Sac, Task::Door, &dir)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("observation values") && e.contains(&want.to_string()),
            "{e}"
        );
        Sac::new(&cfg, want, sim_host::ACTION_DIM)
            .unwrap()
            .save_policy(&path, meta())
            .unwrap();
        assert!(make_controller(ControllerKind::Sac, Task::Door, &dir).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn tiny(task: Task) -> CollectConfig {
        CollectConfig {
            horizon: Some(8),
            threads: 2,
            progress: false,
            ..CollectConfig::new(task, 3)
        }
    }

    #[test]
    fn fault_specs_follow_the_protocol_and_are_reproducible() {
        let cfg = CollectConfig::new(Task::Door, 200);
        let a = fault_specs(&cfg, FaultKind::StuckAtZero);
        assert_eq!(a, fault_specs(&cfg, FaultKind::StuckAtZero));
        assert_ne!(a, fault_specs(&cfg, FaultKind::StuckAtConstant));
        for s in &a {
            assert!((1..=5).contains(&s.start_step));
            assert!((1..=3).contains(&s.joints.len()));
            assert!(s.validate().is_ok());
        }
        for n in 1..=3 {
            assert!(a.iter().any(|s| s.joints.len() == n));
        }
    }

    #[test]
    fn controller_choice_defaults_to_sac_only_with_a_policy() {
        let none = Path::new("/nonexistent-models");
        assert_eq!(
            resolve_controller(None, Task::Door, none),
            ControllerKind::Scripted
        );
        assert_eq!(
            resolve_controller(Some(ControllerKind::Sac), Task::Door, none),
            ControllerKind::Sac
        );
        assert!(make_controller(ControllerKind::Sac, Task::Door, none).is_err());
    }

    #[test]
    fn tiny_collection_is_reproducible_and_thread_independent() {
        let cfg = tiny(Task::Lift);
        let f1 = collect_faulty(&cfg, FaultKind::StuckAtConstant).unwrap();
        let f2 = collect_faulty(
            &CollectConfig {
                threads: 1,
                ..cfg.clone()
            },
            FaultKind::StuckAtConstant,
        )
        .unwrap();
        assert_eq!(f1.records, f2.records);
        assert_eq!(f1.records.len(), 3);
        assert!(f1.records.iter().all(|r| r.fault.is_some() && r.len() == 8));
        let seeds: Vec<u64> = f1.records.iter().map(|r| r.seed).collect();
        assert_eq!(seeds, vec![1 << 25, (1 << 25) + 1, (1 << 25) + 2]);
        // Eight steps are too short to lift: every normal attempt fails and collection gives up.
        let err = collect_normal(&cfg).unwrap_err().to_string();
        assert!(err.contains("succeeded"), "{err}");
    }

    #[test]
    fn the_env_preset_reaches_the_episodes_and_their_files() {
        assert_eq!(tiny(Task::Lift).env_config().preset, EnvPreset::Paper);
        let cfg = CollectConfig {
            env_preset: EnvPreset::Realistic,
            horizon: Some(20),
            ..tiny(Task::Lift)
        };
        assert_eq!(cfg.env_config().preset, EnvPreset::Realistic);
        let set = collect_faulty(&cfg, FaultKind::StuckAtConstant).unwrap();
        // a torque stuck anywhere within the limit trips the Panda's velocity reflex
        assert!(set.records.iter().any(|r| r.protective_stop().is_some()));
        let file = to_episode_set(&cfg, &set);
        let back =
            crate::dataset::episodes_from_bytes(&crate::dataset::episodes_to_bytes(&file).unwrap())
                .unwrap();
        assert_eq!(back.config, cfg.env_config());
        assert_eq!(back.records, set.records);
    }
}
