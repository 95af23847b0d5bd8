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
//! <run>/rounds/round<r>.json, selection.json          what `--resume` reloads
//! <run>/rounds/selection/<task>-<n>.json              each finished selection unit (resuming)
//! <run>/rounds/jobs/round<r>_<task>_<method>.json     a running round's finished jobs (resuming)
//! <run>/episode_alarm.csv                             per-episode operating points (1 %, 5 %)
//! <run>/summary.txt                                   the printed table
//!                                                     (`host-trainer status`: the same over the finished rounds, while it runs)
//! <run>/fig5_auc_boxplot.{svg,png}, fig6_prior_ablation.{svg,png}, fig3_reward_trace.{svg,png}
//! <run>/sweep.csv, sweep_<kind>.{svg,png}, sweep_data/   `host-trainer sweep` ([`super::sweep`])
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sim_host::Task;

use super::config::PipelineConfig;
use super::error::ExperimentError;
use super::evaluate::{
    assess, pick, round_seed, split, AlarmEntry, AucEntry, EpisodeAlarmEntry, Method, MethodScores,
    RewardTrace, TaskData,
};
use super::selection::{self, SelectionRecord};
use super::{figures, tables};
use crate::collect::CollectSummary;
use crate::method::NormalEpisodes;

mod data;
mod fits;
mod jobs;
mod merge;
mod report;
mod resume;
mod status;

pub(crate) use data::{collect_config, mismatch};
pub use data::{load_normal, load_task, prepare_task};
pub use fits::{Fits, RoundFits};
pub use jobs::JobCheckpoint;
pub use merge::merge_runs;
pub use report::{report, selection_report, write_outcome};
use resume::{load_record, resume_key, selection_key, RoundRecord, SelectionFile};
pub use status::{run_status, status_markdown, status_report, RunStatus};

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

/// Writes a run-folder file atomically, naming it on failure.
pub(crate) fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), ExperimentError> {
    sim_host::atomic_file::write_atomic(path, bytes).map_err(|e| ExperimentError::io(path, e))
}

/// Creates a folder and its parents, naming it on failure.
pub(crate) fn create_dir(dir: &Path) -> Result<(), ExperimentError> {
    std::fs::create_dir_all(dir).map_err(|e| ExperimentError::io(dir, e))
}

/// The selection stage: per task, every configured method's candidates judged on round 0's
/// normal training and validation episodes only (`selection`), before any round.
fn select_all(
    cfg: &PipelineConfig,
    data: &[TaskData],
    checkpoint: &selection::Checkpoint,
    progress: bool,
) -> Result<Vec<SelectionRecord>, ExperimentError> {
    if !cfg.selection.enabled {
        return Ok(Vec::new());
    }
    let t0 = Instant::now();
    let mut sets = Vec::new();
    for d in data {
        let sp = split(cfg, d.normal.len(), 0)?;
        let train = NormalEpisodes::new(pick(&d.normal, &sp.train))?;
        let val = NormalEpisodes::new(pick(&d.normal, &sp.val))?;
        sets.push((d.task, train, val));
    }
    let tasks: Vec<selection::TaskEpisodes> = sets
        .iter()
        .map(|(task, train, val)| selection::TaskEpisodes {
            task: *task,
            train,
            val,
        })
        .collect();
    // All tasks in one work list, so the workers never wait for a task's last candidate.
    let mut out = Vec::new();
    for (d, (recs, worker_s)) in data.iter().zip(selection::select_tasks(
        cfg,
        &cfg.protocol.methods,
        &tasks,
        Some(checkpoint),
        progress,
    )?) {
        if progress {
            let n: usize = recs.iter().map(|r| r.candidates.len()).sum();
            eprintln!(
                "select {}: {n} candidates, {worker_s:.0} s of worker time",
                d.task.name()
            );
        }
        out.extend(recs);
    }
    if progress {
        eprintln!("selection in {:.0} s", t0.elapsed().as_secs_f64());
    }
    Ok(out)
}

/// The selection stage with its records written (`rounds/selection.json`, `selection.csv`);
/// with `resume` the records of an earlier run of the same configuration are reloaded, or,
/// when it stopped inside the selection, the units it finished (`rounds/selection/`).
fn selection_stage(
    cfg: &PipelineConfig,
    data: &[TaskData],
    run_dir: &Path,
    progress: bool,
    resume: bool,
) -> Result<Vec<SelectionRecord>, ExperimentError> {
    let key = selection_key(cfg);
    create_dir(&run_dir.join("rounds"))?;
    let sel_path = run_dir.join("rounds").join("selection.json");
    let earlier = if resume {
        load_record(&sel_path, &key, |f: &SelectionFile| &f.config)?
    } else {
        None
    };
    let selection = match earlier {
        Some(f) => f.records,
        None => {
            let units = run_dir.join("rounds").join("selection");
            let checkpoint = selection::Checkpoint::new(&units, key.clone(), resume);
            let records = select_all(cfg, data, &checkpoint, progress)?;
            let file = SelectionFile {
                config: key,
                records,
            };
            write(&sel_path, serde_json::to_string(&file)?)?;
            file.records
        }
    };
    write(
        &run_dir.join("selection.csv"),
        selection::selection_csv(&selection, &cfg.selection.edits),
    )?;
    Ok(selection)
}

/// Runs the rounds on prepared data and writes everything into `run_dir`.
pub fn run_experiment(
    cfg: &PipelineConfig,
    data: &[TaskData],
    sources: Vec<DataSource>,
    run_dir: &Path,
    progress: bool,
) -> Result<Outcome, ExperimentError> {
    run_experiment_resuming(cfg, data, sources, run_dir, progress, false)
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
) -> Result<Outcome, ExperimentError> {
    cfg.validate()?;
    let start = Instant::now();
    let key = resume_key(cfg);
    create_dir(&run_dir.join("rounds"))?;
    for sub in ["windows", "detector"] {
        create_dir(&run_dir.join(sub))?;
    }
    let selection = selection_stage(cfg, data, run_dir, progress, resume)?;
    let fits = Fits::new(cfg, data, &cfg.protocol.methods, &selection);
    let job_files = JobCheckpoint::new(run_dir, key.clone(), resume);
    let jobs = &fits.jobs;
    let config_of = |t: usize, m: Method| fits.config_of(cfg, t, m);
    let len = (cfg.protocol.rounds * jobs.len()) as u64;
    let bar = progress::bar(len, "evaluate", "trainings", progress);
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
        let (splits, results) =
            fits.round(cfg, data, round, round == first, Some(&job_files), &|| {
                bar.inc(1)
            })?;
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
        write(&record_path, serde_json::to_string(&record)?)?;
        job_files.clear(round);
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
) -> Result<Written, ExperimentError> {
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
    let traces_json = serde_json::to_string_pretty(traces)?;
    write(&run_dir.join("fig3_reward_trace.json"), traces_json)?;
    Ok((summary, goals, figs))
}

/// Where and how a pipeline (or its selection stage alone) runs.
#[derive(Debug, Clone, Copy)]
pub struct RunRequest<'a> {
    /// Tasks, in order.
    pub tasks: &'a [Task],
    /// The run folder.
    pub run_dir: &'a Path,
    /// The episode folder (absent: `<run>/data`); files that match the configuration are reused.
    pub data_dir: Option<&'a Path>,
    /// Show progress bars and stage lines on stderr.
    pub progress: bool,
    /// Continue an interrupted run of the same configuration in `run_dir`.
    pub resume: bool,
}

/// The whole pipeline: configuration file, data, rounds, outputs. Returns the outcome.
pub fn run_pipeline(
    cfg: &PipelineConfig,
    req: &RunRequest<'_>,
) -> Result<Outcome, ExperimentError> {
    let (datas, sources) = prepare_run(cfg, req)?;
    let o = run_experiment_resuming(cfg, &datas, sources, req.run_dir, req.progress, req.resume)?;
    write_outcome(&o, req.run_dir)?;
    Ok(o)
}

/// The selection stage of [`run_pipeline`] alone: collects (or reuses) the episodes, selects
/// every method's configuration on normal episodes and writes the records; no faulty episode
/// is scored. A later `run_pipeline` with `resume` in the same folder reuses this selection;
/// with `resume` this one continues an interrupted selection (or reloads a finished one).
pub fn select_pipeline(
    cfg: &PipelineConfig,
    req: &RunRequest<'_>,
) -> Result<Vec<SelectionRecord>, ExperimentError> {
    let (datas, _) = prepare_run(cfg, req)?;
    selection_stage(cfg, &datas, req.run_dir, req.progress, req.resume)
}

/// The run folder's configuration written and every task's episodes collected or reused.
fn prepare_run(
    cfg: &PipelineConfig,
    req: &RunRequest<'_>,
) -> Result<(Vec<TaskData>, Vec<DataSource>), ExperimentError> {
    let RunRequest {
        tasks,
        run_dir,
        data_dir,
        progress,
        ..
    } = *req;
    cfg.validate()?;
    create_dir(run_dir)?;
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
            serde_json::to_string_pretty(&summaries)?,
        )?;
    }
    Ok((datas, sources))
}
