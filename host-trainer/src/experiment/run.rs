//! The whole experiment into a run folder: collect (or reuse) the episodes, run the rounds,
//! write the tables, the per-window scores, the figures and the round-0 AVRIL detector.
//!
//! Run folder layout:
//! ```text
//! <run>/config.toml              the resolved configuration (profile + --config merged)
//! <run>/data/<task>_<set>.safetensors, collect.json   episodes (sim-host format) + summary
//! <run>/windows/round<r>_<task>.csv                   per-window scores r_a of every method
//! <run>/detector/<task>_avril_beta.safetensors        round-0 AVRIL-Beta checkpoint
//! <run>/detector/<task>_avril_beta_f32.blob           its f32 device blob (postcard)
//! <run>/detector/<task>_avril_beta_int8.blob          … int8, calibrated on normal training data
//! <run>/detector/<task>_avril_beta_int16x8.blob       … int16x8 (int8 weights, int16 activations)
//! <run>/detector/<task>_avril_beta_loss.{csv,svg}     its loss curves
//! <run>/auc_a.csv, alarm.csv, delays.csv, summary.csv every round / the summary over rounds
//! <run>/results.json                                  all of it, with seeds, timings, goals
//! <run>/selection.csv                                 every candidate's criterion, the choices
//! <run>/episode_alarm.csv                             per-episode operating points (1 %, 5 %)
//! <run>/summary.txt                                   the printed table
//! <run>/fig5_auc_boxplot.{svg,png}, fig6_prior_ablation.{svg,png}, fig3_reward_trace.{svg,png}
//! <run>/sweep.csv, sweep_<kind>.{svg,png}, sweep_data/   `host-trainer sweep` ([`super::sweep`])
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sim_host::{Env, Task};

use super::config::PipelineConfig;
use super::evaluate::{
    assess, pick, round_seed, run_method, split, AlarmEntry, AucEntry, AvrilArtifacts,
    EpisodeAlarmEntry, Method, MethodScores, RewardTrace, Split, TaskData,
};
use super::selection::{self, SelectionRecord};
use super::{figures, tables};
use crate::collect::{
    collect_task, make_controller, resolve_controller, run_one, set_name_of, set_path, write_task,
    CollectConfig, CollectSummary,
};
use crate::dataset::{read_episodes, Episode};
use crate::method::NormalEpisodes;

/// How the episodes of a task were obtained.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DataSource {
    /// Task.
    pub task: String,
    /// Controller.
    pub controller: String,
    /// Collected on this run (`false`: reused files).
    pub collected: bool,
    /// The collection summary when collected.
    pub summary: Option<CollectSummary>,
    /// Files.
    pub files: Vec<String>,
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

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
) -> Result<(TaskData, DataSource), String> {
    task_data(cfg, task, data_dir, progress, true)
}

/// A task's episodes from `data_dir` as a finished run wrote them; never collects, and fails
/// naming the folder when the files do not match `cfg`.
pub fn load_task(cfg: &PipelineConfig, task: Task, data_dir: &Path) -> Result<TaskData, String> {
    task_data(cfg, task, data_dir, false, false).map(|(d, _)| d)
}

/// A task's normal episodes from `data_dir` as a finished run wrote them (as the detector
/// receives them); refused, naming the file, when they are not what `cfg` collects.
pub fn load_normal(
    cfg: &PipelineConfig,
    task: Task,
    data_dir: &Path,
) -> Result<Vec<Episode>, String> {
    let ccfg = collect_config(cfg, task);
    let path = set_path(data_dir, task, None);
    let set = read_episodes(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    match mismatch(&ccfg, None, &set) {
        Some(why) => Err(format!("{}: {why}", path.display())),
        None => Ok(cfg.collect.sensor.received(set.episodes())),
    }
}

fn task_data(
    cfg: &PipelineConfig,
    task: Task,
    data_dir: &Path,
    progress: bool,
    collect: bool,
) -> Result<(TaskData, DataSource), String> {
    let ccfg = CollectConfig {
        progress,
        ..collect_config(cfg, task)
    };
    std::fs::create_dir_all(data_dir).map_err(|e| format!("{}: {e}", data_dir.display()))?;
    let (sets, summary) = match reusable(&ccfg, data_dir).filter(|_| cfg.collect.reuse || !collect)
    {
        Some(s) => (s, None),
        None if !collect => {
            return Err(format!(
                "{}: no {} episode files matching the run's configuration (controller, seed, \
                 episode count, environment)",
                data_dir.display(),
                task.name()
            ))
        }
        None => {
            // Reuse on and the files differ: they are someone's data, not a stale cache.
            if let Some(why) = overwrite_conflict(&ccfg, data_dir).filter(|_| cfg.collect.reuse) {
                return Err(format!(
                    "refusing to overwrite episodes collected for another configuration, {why}; \
                     give another --data folder, move the files away, or set collect.reuse = \
                     false to recollect in place"
                ));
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
) -> Result<Option<(Episode, Episode)>, String> {
    let single = |e: &&Episode| e.fault.as_ref().is_some_and(|f| f.joints.len() == 1);
    let pick = faulty
        .iter()
        .filter(single)
        .find(|e| e.fault.as_ref().is_some_and(|f| f.injection_step == 3))
        .or_else(|| faulty.iter().find(single));
    let Some(f) = pick else { return Ok(None) };
    let mut env = Env::new(ccfg.env_config())?;
    let mut ctl = make_controller(ccfg.controller, ccfg.task, &ccfg.models_dir)?;
    let rec = run_one(&mut env, ctl.as_mut(), f.seed, None)?;
    let normal = ccfg.sensor.received(vec![Episode::from_record(&rec)]);
    Ok(normal.into_iter().next().map(|n| (n, f.clone())))
}

/// Wall time and notes of one training.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Timing {
    /// Round.
    pub round: usize,
    /// Task.
    pub task: String,
    /// Method.
    pub method: Method,
    /// Training (s).
    pub train_seconds: f64,
    /// Scoring (s).
    pub score_seconds: f64,
    /// Notes.
    pub note: String,
}

/// What a run produced (also `results.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    /// Profile and configuration.
    pub config: PipelineConfig,
    /// Round seeds.
    pub round_seeds: Vec<u64>,
    /// Data sources.
    pub data: Vec<DataSource>,
    /// Every AUC_a entry.
    pub auc: Vec<AucEntry>,
    /// Every alarm entry.
    pub alarm: Vec<AlarmEntry>,
    /// Every per-episode operating point (absent in runs before it existed).
    #[serde(default)]
    pub episode_alarm: Vec<EpisodeAlarmEntry>,
    /// The selection stage's records: every candidate's criterion and the choice.
    #[serde(default)]
    pub selection: Vec<SelectionRecord>,
    /// Summary over rounds.
    pub summary: Vec<tables::SummaryRow>,
    /// The issue's goals on this run.
    pub goals: Vec<tables::Goal>,
    /// Trainings.
    pub timings: Vec<Timing>,
    /// Round-0 AVRIL-Beta blob thresholds per task (single threshold, all validation windows).
    pub blob_thresholds: Vec<(String, f64)>,
    /// Figure files written (or the error that prevented them).
    pub figures: Vec<String>,
    /// Seconds spent collecting / evaluating / in total.
    pub seconds: (f64, f64, f64),
}

fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), String> {
    sim_host::atomic_file::write_atomic(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// The selection stage: per task, every configured method's candidates judged on round 0's
/// normal training and validation episodes only (`selection`), before any round.
fn select_all(
    cfg: &PipelineConfig,
    data: &[TaskData],
    progress: bool,
) -> Result<Vec<SelectionRecord>, String> {
    if !cfg.selection.enabled {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for d in data {
        let t0 = Instant::now();
        let sp = split(cfg, d.normal.len(), 0)?;
        let train = NormalEpisodes::new(pick(&d.normal, &sp.train))?;
        let val = NormalEpisodes::new(pick(&d.normal, &sp.val))?;
        let recs = selection::select_task(cfg, d.task, &cfg.protocol.methods, &train, &val)?;
        if progress {
            let n: usize = recs.iter().map(|r| r.candidates.len()).sum();
            eprintln!(
                "select {}: {n} candidates in {:.0} s",
                d.task.name(),
                t0.elapsed().as_secs_f64()
            );
        }
        out.extend(recs);
    }
    Ok(out)
}

/// The selection stage with its records written (`rounds/selection.json`, `selection.csv`);
/// with `resume` the records of an earlier run of the same configuration are reloaded.
fn selection_stage(
    cfg: &PipelineConfig,
    data: &[TaskData],
    run_dir: &Path,
    progress: bool,
    resume: bool,
) -> Result<Vec<SelectionRecord>, String> {
    let key = resume_key(cfg);
    std::fs::create_dir_all(run_dir.join("rounds")).map_err(err)?;
    let sel_path = run_dir.join("rounds").join("selection.json");
    let earlier = if resume {
        load_record(&sel_path, &key, |f: &SelectionFile| &f.config)?
    } else {
        None
    };
    let selection = match earlier {
        Some(f) => f.records,
        None => {
            let records = select_all(cfg, data, progress)?;
            let file = SelectionFile {
                config: key,
                records,
            };
            write(&sel_path, serde_json::to_string(&file).map_err(err)?)?;
            file.records
        }
    };
    write(
        &run_dir.join("selection.csv"),
        selection::selection_csv(&selection, &cfg.selection.edits),
    )?;
    Ok(selection)
}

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
    /// of its task (`protocol.threads` workers); `done` is called after each job.
    pub fn round(
        &self,
        cfg: &PipelineConfig,
        data: &[TaskData],
        round: usize,
        keep_artifacts: bool,
        done: &(dyn Fn() + Sync),
    ) -> Result<RoundFits, String> {
        let splits: Vec<Split> = data
            .iter()
            .map(|d| split(cfg, d.normal.len(), round))
            .collect::<Result<_, _>>()?;
        let results: Vec<(MethodScores, Option<AvrilArtifacts>)> =
            crate::collect::thread_pool(cfg.protocol.threads)?.install(|| {
                self.jobs
                    .par_iter()
                    .map(|&(t, m)| {
                        let r = run_method(
                            self.config_of(cfg, t, m),
                            &data[t],
                            &splits[t],
                            m,
                            round,
                            keep_artifacts,
                        )?;
                        done();
                        Ok::<_, String>(r)
                    })
                    .collect::<Result<_, _>>()
            })?;
        Ok((splits, results))
    }
}

/// The progress bar of `len` trainings (hidden without `progress`).
pub(crate) fn trainings_bar(len: usize, prefix: &'static str, progress: bool) -> ProgressBar {
    if !progress {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len as u64);
    if let Ok(s) = ProgressStyle::with_template(
        "{prefix:>10} {bar:30} {pos}/{len} trainings {elapsed_precise} eta {eta} {msg}",
    ) {
        b.set_style(s);
    }
    b.set_prefix(prefix);
    b
}

/// Runs the rounds on prepared data and writes everything into `run_dir`.
pub fn run_experiment(
    cfg: &PipelineConfig,
    data: &[TaskData],
    sources: Vec<DataSource>,
    run_dir: &Path,
    progress: bool,
) -> Result<Outcome, String> {
    run_experiment_resuming(cfg, data, sources, run_dir, progress, false)
}

/// One finished round as `rounds/round<r>.json` records it: what `--resume` reloads instead
/// of recomputing. Written atomically once the round's files are all on disk.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RoundRecord {
    /// The run's configuration (TOML, threads left out): a resumed run must match it.
    config: String,
    round: usize,
    seed: u64,
    auc: Vec<AucEntry>,
    alarm: Vec<AlarmEntry>,
    episode_alarm: Vec<EpisodeAlarmEntry>,
    timings: Vec<Timing>,
    thresholds: Vec<(String, f64)>,
    traces: Vec<(String, RewardTrace)>,
}

/// The selection stage's records with the configuration they were made for.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SelectionFile {
    config: String,
    records: Vec<SelectionRecord>,
}

/// The configuration as a resumed run must find it (the thread count may differ).
fn resume_key(cfg: &PipelineConfig) -> String {
    let mut c = cfg.clone();
    c.protocol.threads = 1;
    c.to_toml_string()
}

/// A record file of an earlier, interrupted run of the same configuration, if there is one.
fn load_record<T: serde::de::DeserializeOwned>(
    path: &Path,
    key: &str,
    config_of: impl Fn(&T) -> &str,
) -> Result<Option<T>, String> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(None);
    };
    let rec: T = serde_json::from_str(&text).map_err(|e| {
        format!(
            "{}: unreadable, cannot resume from it ({e})",
            path.display()
        )
    })?;
    if config_of(&rec) != key {
        return Err(format!(
            "{}: written by a run of another configuration; resume with the same config, or \
             start a new run folder",
            path.display()
        ));
    }
    Ok(Some(rec))
}

/// [`run_experiment`], and with `resume` the rounds (and the selection) an interrupted run of
/// the same configuration finished in `run_dir` are reloaded instead of recomputed: the result
/// is the one an uninterrupted run gives (every round and the selection are seeded).
pub fn run_experiment_resuming(
    cfg: &PipelineConfig,
    data: &[TaskData],
    sources: Vec<DataSource>,
    run_dir: &Path,
    progress: bool,
    resume: bool,
) -> Result<Outcome, String> {
    cfg.validate()?;
    let start = Instant::now();
    let key = resume_key(cfg);
    std::fs::create_dir_all(run_dir.join("rounds")).map_err(err)?;
    for sub in ["windows", "detector"] {
        std::fs::create_dir_all(run_dir.join(sub)).map_err(err)?;
    }
    let selection = selection_stage(cfg, data, run_dir, progress, resume)?;
    let fits = Fits::new(cfg, data, &cfg.protocol.methods, &selection);
    let jobs = &fits.jobs;
    let config_of = |t: usize, m: Method| fits.config_of(cfg, t, m);
    let bar = trainings_bar(cfg.protocol.rounds * jobs.len(), "evaluate", progress);
    let mut auc = Vec::new();
    let mut alarm = Vec::new();
    let mut episode_alarm = Vec::new();
    let mut timings = Vec::new();
    let mut thresholds = Vec::new();
    let mut traces: Vec<(String, RewardTrace)> = Vec::new();
    let mut round_seeds = Vec::new();
    let first = cfg.protocol.first_round;
    for round in first..first + cfg.protocol.rounds {
        round_seeds.push(round_seed(cfg, round));
        let record_path = run_dir.join("rounds").join(format!("round{round:02}.json"));
        if resume {
            if let Some(r) = load_record(&record_path, &key, |r: &RoundRecord| &r.config)? {
                auc.extend(r.auc);
                alarm.extend(r.alarm);
                episode_alarm.extend(r.episode_alarm);
                timings.extend(r.timings);
                thresholds.extend(r.thresholds);
                traces.extend(r.traces);
                bar.inc(jobs.len() as u64);
                continue;
            }
        }
        let at = (
            auc.len(),
            alarm.len(),
            episode_alarm.len(),
            timings.len(),
            thresholds.len(),
            traces.len(),
        );
        let (splits, results) = fits.round(cfg, data, round, round == first, &|| bar.inc(1))?;
        let mut per_task: Vec<Vec<(Method, MethodScores)>> = vec![Vec::new(); data.len()];
        for (&(t, m), (scores, art)) in jobs.iter().zip(results) {
            let r = assess(config_of(t, m), &data[t], round, m, &scores)?;
            auc.extend(r.auc);
            alarm.extend(r.alarm);
            episode_alarm.extend(r.episode_alarm);
            timings.push(Timing {
                round,
                task: data[t].task.name().into(),
                method: m,
                train_seconds: scores.train_seconds,
                score_seconds: scores.score_seconds,
                note: scores.note.clone(),
            });
            if let Some(a) = art {
                let stem = run_dir
                    .join("detector")
                    .join(format!("{}_avril_beta", data[t].task.name()));
                write(&stem.with_extension("safetensors"), &a.checkpoint)?;
                write(
                    &PathBuf::from(format!("{}_f32.blob", stem.display())),
                    &a.blob,
                )?;
                for (scheme, bytes) in &a.quantized {
                    write(
                        &PathBuf::from(format!(
                            "{}_{}.blob",
                            stem.display(),
                            scheme.replace('-', "_")
                        )),
                        bytes,
                    )?;
                }
                write(
                    &PathBuf::from(format!("{}_loss.csv", stem.display())),
                    &a.loss_csv,
                )?;
                write(
                    &PathBuf::from(format!("{}_loss.svg", stem.display())),
                    &a.loss_svg,
                )?;
                thresholds.push((data[t].task.name().to_string(), a.blob_threshold));
                if let Some(tr) = a.trace {
                    traces.push((data[t].task.name().to_string(), tr));
                }
            }
            per_task[t].push((m, scores));
        }
        for (t, scores) in per_task.iter().enumerate() {
            let csv = tables::windows_csv(
                round,
                &data[t],
                &splits[t],
                scores,
                cfg.protocol.window,
                (cfg.protocol.save_windows > 0).then_some(cfg.protocol.save_windows),
            );
            write(
                &run_dir
                    .join("windows")
                    .join(format!("round{round:02}_{}.csv", data[t].task.name())),
                csv,
            )?;
        }
        let record = RoundRecord {
            config: key.clone(),
            round,
            seed: round_seed(cfg, round),
            auc: auc[at.0..].to_vec(),
            alarm: alarm[at.1..].to_vec(),
            episode_alarm: episode_alarm[at.2..].to_vec(),
            timings: timings[at.3..].to_vec(),
            thresholds: thresholds[at.4..].to_vec(),
            traces: traces[at.5..].to_vec(),
        };
        write(&record_path, serde_json::to_string(&record).map_err(err)?)?;
        let partial = tables::summarise(&auc, &[]);
        let beta: Vec<String> = partial
            .iter()
            .filter(|r| r.method == Method::AvrilBeta && r.joints == "all")
            .map(|r| format!("{} {} {:.3}", r.task, r.fault.name(), r.auc_a.mean))
            .collect();
        bar.set_message(format!(
            "round {round} done; AVRIL Beta: {}",
            beta.join(", ")
        ));
    }
    bar.finish_and_clear();

    let (summary, goals, figs) =
        write_results(cfg, run_dir, &auc, &alarm, &episode_alarm, &traces)?;
    let eval_s = start.elapsed().as_secs_f64();
    let collect_s: f64 = sources
        .iter()
        .filter_map(|s| s.summary.as_ref().map(|c| c.seconds))
        .fold(0.0, |a, b| a + b);
    let outcome = Outcome {
        config: cfg.clone(),
        round_seeds,
        data: sources,
        auc,
        alarm,
        episode_alarm,
        selection,
        summary,
        goals,
        timings,
        blob_thresholds: thresholds,
        figures: figs,
        seconds: (collect_s, eval_s, collect_s + eval_s),
    };
    Ok(outcome)
}

/// What [`write_results`] computed: the summary, the goals, the figure files (or why one is
/// missing).
type Written = (Vec<tables::SummaryRow>, Vec<tables::Goal>, Vec<String>);

/// Tables, figures and the Fig. 3 traces of a run's entries into `run_dir`.
fn write_results(
    cfg: &PipelineConfig,
    run_dir: &Path,
    auc: &[AucEntry],
    alarm: &[AlarmEntry],
    episode_alarm: &[EpisodeAlarmEntry],
    traces: &[(String, RewardTrace)],
) -> Result<Written, String> {
    let summary = tables::summarise(auc, alarm);
    let goals = tables::goals(&summary);
    write(
        &run_dir.join("auc_a.csv"),
        tables::auc_csv(auc, cfg.protocol.latest_injection),
    )?;
    write(&run_dir.join("alarm.csv"), tables::alarm_csv(alarm))?;
    write(&run_dir.join("delays.csv"), tables::delays_csv(alarm))?;
    write(
        &run_dir.join("episode_alarm.csv"),
        tables::episode_alarm_csv(episode_alarm),
    )?;
    write(&run_dir.join("summary.csv"), tables::summary_csv(&summary))?;
    let values = tables::auc_values(auc);
    let mut figs = Vec::new();
    for r in [
        figures::write_fig5(run_dir, &values),
        figures::write_fig6(run_dir, &values),
        figures::write_fig3(run_dir, traces),
    ] {
        match r {
            Ok(files) => figs.extend(files.iter().map(|p| p.display().to_string())),
            Err(e) => figs.push(format!("error: {e}")),
        }
    }
    let traces_json = serde_json::to_string_pretty(traces).map_err(err)?;
    write(&run_dir.join("fig3_reward_trace.json"), traces_json)?;
    Ok((summary, goals, figs))
}

/// Copies every file of `from` (one level) into `to`.
fn copy_files(from: &Path, to: &Path) -> Result<(), String> {
    let Ok(entries) = std::fs::read_dir(from) else {
        return Ok(());
    };
    std::fs::create_dir_all(to).map_err(|e| format!("{}: {e}", to.display()))?;
    for e in entries.flatten() {
        if e.path().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name()))
                .map_err(|x| format!("{}: {x}", e.path().display()))?;
        }
    }
    Ok(())
}

/// Joins run folders that are slices of one protocol (`protocol.first_round`, `rounds`; every
/// other setting equal) into `out`, as one run over all their rounds would have written it:
/// every entry, summary, goals, tables and Fig. 5/6 over all rounds; Fig. 3, the detector
/// and the data record from the slice with the lowest first round; every per-window file.
pub fn merge_runs(runs: &[PathBuf], out: &Path) -> Result<Outcome, String> {
    let mut parts: Vec<(PathBuf, Outcome)> = Vec::new();
    for r in runs {
        let path = r.join("results.json");
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let o: Outcome =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        parts.push((r.clone(), o));
    }
    parts.sort_by_key(|(_, o)| o.config.protocol.first_round);
    let Some((first_dir, first)) = parts.first().cloned() else {
        return Err("merge needs at least one run folder".into());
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
            return Err(format!(
                "{} was run with another configuration than {} (only rounds, first_round and \
                 threads may differ)",
                dir.display(),
                first_dir.display()
            ));
        }
        let p = &o.config.protocol;
        for r in p.first_round..p.first_round + p.rounds {
            if rounds.contains(&r) {
                return Err(format!("round {r} appears twice ({})", dir.display()));
            }
            rounds.push(r);
        }
    }
    let mut cfg = first.config.clone();
    cfg.protocol.rounds = rounds.len();
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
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
            "  {:<5} {:<13} {} ({} of {}, criterion {})\n",
            r.task,
            r.method.label(),
            c.label,
            r.chosen + 1,
            r.candidates.len(),
            c.criterion.map_or("-".into(), |v| format!("{v:.3}"))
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
pub fn write_outcome(o: &Outcome, run_dir: &Path) -> Result<String, String> {
    write(
        &run_dir.join("results.json"),
        serde_json::to_string_pretty(o).map_err(err)?,
    )?;
    let text = report(o);
    write(&run_dir.join("summary.txt"), &text)?;
    Ok(text)
}

/// The whole pipeline: configuration file, data, rounds, outputs. Returns the outcome.
pub fn run_pipeline(
    cfg: &PipelineConfig,
    tasks: &[Task],
    run_dir: &Path,
    data_dir: Option<&Path>,
    progress: bool,
    resume: bool,
) -> Result<Outcome, String> {
    let (datas, sources) = prepare_run(cfg, tasks, run_dir, data_dir, progress)?;
    let o = run_experiment_resuming(cfg, &datas, sources, run_dir, progress, resume)?;
    write_outcome(&o, run_dir)?;
    Ok(o)
}

/// The selection stage of [`run_pipeline`] alone: collects (or reuses) the episodes, selects
/// every method's configuration on normal episodes and writes the records; no faulty episode
/// is scored. A later `run_pipeline` with `resume` in the same folder reuses this selection.
pub fn select_pipeline(
    cfg: &PipelineConfig,
    tasks: &[Task],
    run_dir: &Path,
    data_dir: Option<&Path>,
    progress: bool,
) -> Result<Vec<SelectionRecord>, String> {
    let (datas, _) = prepare_run(cfg, tasks, run_dir, data_dir, progress)?;
    selection_stage(cfg, &datas, run_dir, progress, false)
}

/// The run folder's configuration written and every task's episodes collected or reused.
fn prepare_run(
    cfg: &PipelineConfig,
    tasks: &[Task],
    run_dir: &Path,
    data_dir: Option<&Path>,
    progress: bool,
) -> Result<(Vec<TaskData>, Vec<DataSource>), String> {
    cfg.validate()?;
    std::fs::create_dir_all(run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
    write(&run_dir.join("config.toml"), cfg.to_toml_string())?;
    let data_dir = data_dir.map_or_else(|| run_dir.join("data"), Path::to_path_buf);
    let mut datas = Vec::new();
    let mut sources = Vec::new();
    for &task in tasks {
        let (d, s) = prepare_task(cfg, task, &data_dir, progress)?;
        datas.push(d);
        sources.push(s);
    }
    let summaries: Vec<&CollectSummary> =
        sources.iter().filter_map(|s| s.summary.as_ref()).collect();
    if !summaries.is_empty() {
        write(
            &data_dir.join("collect.json"),
            serde_json::to_string_pretty(&summaries).map_err(err)?,
        )?;
    }
    Ok((datas, sources))
}
