//! Severity sweeps over a finished pipeline run (issue 14): AUC_a against the severity of one
//! fault parameter — partial torque loss g, torque offset b, actuation delay d, added joint
//! friction c, or any other parameter of sim-host's library — one curve per method.
//!
//! **Zero-shot discipline.** The sweep chooses nothing. It reads the run's resolved
//! configuration and its selection records (`results.json`), refits every method on the run's
//! normal episodes with the pipeline's own code ([`Fits`]: the same splits, seeds and selected
//! configurations, so round r here fits what round r of the run fitted), and only then scores
//! faulty episodes. The operating points' thresholds are calibrated on normal validation
//! windows by the pipeline's [`assess`], as in the run; no faulty episode feeds any threshold.
//!
//! **Episodes.** Per task and severity value, `episodes` faulty episodes driven by the run's
//! controller in the run's environment, from the run's collection seed through
//! [`collect_faulty`]: the episode seeds, faulty joints and injection steps are those of the
//! run's set of that kind, every other parameter is the run's (`[collect.params]`, else the
//! kind's default), and only the swept parameter changes from point to point. With the run's
//! episode count, the point at the kind's default value is the run's own faulty set, and its
//! AUC_a equals the run's per-kind table.
//!
//! Output in the run folder:
//! ```text
//! <run>/sweep.csv                  kind, param, value, task, method, AUC_a and detection over rounds
//! <run>/sweep.json                 the configuration, every round's entries, the episode sets, rows
//! <run>/sweep.txt                  the printed tables
//! <run>/sweep_<kind>.{svg,png}     AUC_a against the swept parameter, one line per method and a
//!                                  panel per task
//! <run>/sweep_data/<task>_<kind>_<param>_<value>.safetensors   the faulty episodes (reused
//!                                  when they match)
//! ```

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, Task};

use super::config::PipelineConfig;
use super::error::ExperimentError;
use super::evaluate::{assess, Method, MethodScores, TaskData, ThresholdShape};
use super::run::{collect_config, create_dir, load_normal, mismatch, write, Fits, Outcome};
use super::tables::Stats;
use crate::collect::{collect_faulty, to_episode_set, CollectConfig};
use crate::dataset::{read_episodes, write_episodes};

mod config;
mod figures;
mod tables;

pub use config::{param_label, severity_point, Axis, SeverityPoint, SweepConfig};
use figures::write_figures;
pub use tables::{report, summarise, sweep_csv};

/// The faulty set of one task at one severity point.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PointSet {
    /// Task.
    pub task: String,
    /// Index into [`SweepOutcome::points`].
    pub point: usize,
    /// The episode file.
    pub file: String,
    /// Simulated for this sweep (`false`: a matching file was reused).
    pub collected: bool,
    /// Episodes.
    pub episodes: usize,
    /// Share of them in which the controller still succeeded at the task.
    pub task_success: f64,
    /// First and last episode seed.
    pub seeds: (u64, u64),
}

/// One round × task × point × method.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepEntry {
    /// Round.
    pub round: usize,
    /// Task.
    pub task: String,
    /// Index into [`SweepOutcome::points`].
    pub point: usize,
    /// Method.
    pub method: Method,
    /// AUC_a (Eq. 7) over the configured injection steps, all faulty joints.
    pub auc_a: Option<f64>,
    /// Detected within `alarm.horizon` steps at per-step thresholds (`alarm.false_alarm_rate`
    /// per window on normal validation windows).
    pub detected_per_step: f64,
    /// (target per-episode false-alarm rate, detected within the horizon) at the deployable
    /// operating points ([`EPISODE_FAR`](super::evaluate::EPISODE_FAR)).
    pub detected_at_episode_far: Vec<(f64, f64)>,
    /// The same over the faulty episodes that end in task failure (`None`: none failed;
    /// absent in sweeps before it was recorded).
    #[serde(default)]
    pub failed_detected_at_episode_far: Vec<(f64, Option<f64>)>,
}

/// A row of `sweep.csv`: one task × point × method over the rounds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepRow {
    /// Fault kind.
    pub kind: FaultKind,
    /// The swept key.
    pub param: String,
    /// Its value.
    pub value: f64,
    /// Task.
    pub task: String,
    /// Method.
    pub method: Method,
    /// AUC_a over rounds (`None`: no injection step had both sides).
    pub auc_a: Option<Stats>,
    /// Detection within the horizon at 1 % and 5 % per-episode false alarms, mean over rounds.
    pub detected_at_episode_far: Vec<(f64, f64)>,
    /// The same over the faulty episodes that end in task failure, mean over the rounds that
    /// have one (`None`: no faulty episode failed the task).
    #[serde(default)]
    pub failed_detected_at_episode_far: Vec<(f64, Option<f64>)>,
    /// Detection within the horizon at per-step thresholds, mean over rounds.
    pub detected_per_step: f64,
    /// The controller's task success under this fault.
    pub task_success: f64,
    /// Faulty episodes.
    pub episodes: usize,
}

/// What a sweep produced (also `sweep.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepOutcome {
    /// The run folder swept.
    pub run: String,
    /// The sweep configuration.
    pub config: SweepConfig,
    /// Rounds refitted.
    pub rounds: Vec<usize>,
    /// Every severity point.
    pub points: Vec<SeverityPoint>,
    /// Every task × point set.
    pub sets: Vec<PointSet>,
    /// Every round's entries.
    pub entries: Vec<SweepEntry>,
    /// The rows over rounds.
    pub rows: Vec<SweepRow>,
    /// Figure files written (or the error that prevented one).
    pub figures: Vec<String>,
    /// Seconds spent collecting / fitting and scoring.
    pub seconds: (f64, f64),
}

/// A finished run's record: `<run>/results.json`.
pub fn read_run(run_dir: &Path) -> Result<Outcome, ExperimentError> {
    let path = run_dir.join("results.json");
    let text = std::fs::read_to_string(&path).map_err(|error| ExperimentError::NotARun {
        path: path.clone(),
        error,
    })?;
    serde_json::from_str(&text).map_err(|error| ExperimentError::Json { path, error })
}

/// The faulty set of `ccfg.task` at `point`: the matching file in `dir`, else collected and
/// written there.
fn point_set(
    ccfg: &CollectConfig,
    point: &SeverityPoint,
    index: usize,
    dir: &Path,
) -> Result<(Vec<crate::dataset::Episode>, PointSet), ExperimentError> {
    let ccfg = CollectConfig {
        params: point.params.clone(),
        ..ccfg.clone()
    };
    let path = dir.join(format!(
        "{}_{}_{}_{}.safetensors",
        ccfg.task.name(),
        point.kind.name(),
        point.param,
        point.value
    ));
    let earlier = read_episodes(&path)
        .ok()
        .filter(|s| mismatch(&ccfg, Some(point.kind), s).is_none());
    let collected = earlier.is_none();
    let set = match earlier {
        Some(s) => s,
        None => {
            let c = collect_faulty(&ccfg, point.kind)?;
            let s = to_episode_set(&ccfg, &c);
            write_episodes(&path, &s).map_err(|error| ExperimentError::Episodes {
                path: path.clone(),
                error,
            })?;
            s
        }
    };
    let n = set.records.len();
    let success = set.records.iter().filter(|r| r.final_success()).count();
    let info = PointSet {
        task: ccfg.task.name().into(),
        point: index,
        file: path.display().to_string(),
        collected,
        episodes: n,
        task_success: success as f64 / n.max(1) as f64,
        seeds: (
            set.records.first().map_or(0, |r| r.seed),
            set.records.last().map_or(0, |r| r.seed),
        ),
    };
    Ok((ccfg.sensor.received(set.episodes()), info))
}

/// Where and how a sweep runs.
#[derive(Debug, Clone)]
pub struct SweepRequest<'a> {
    /// The finished run folder.
    pub run_dir: &'a Path,
    /// The run's episode folder (absent: `<run>/data`).
    pub data_dir: Option<&'a Path>,
    /// Where the sweep's episode files go (absent: `<run>/sweep_data`).
    pub sweep_data_dir: Option<&'a Path>,
    /// Worker threads (absent: the run's).
    pub threads: Option<usize>,
    /// Show progress bars.
    pub progress: bool,
}

/// Runs the sweep `sweep` over the finished run of `req` and writes its files there.
pub fn run_sweep(
    sweep: &SweepConfig,
    req: &SweepRequest<'_>,
) -> Result<SweepOutcome, ExperimentError> {
    let run = read_run(req.run_dir)?;
    let mut cfg: PipelineConfig = run.config.clone();
    if let Some(t) = req.threads {
        cfg.protocol.threads = t;
    }
    let tasks: Vec<Task> = if sweep.tasks.is_empty() {
        run.data
            .iter()
            .map(|d| <Task as clap::ValueEnum>::from_str(&d.task, true))
            .collect::<Result<_, _>>()
            .map_err(ExperimentError::UnknownTask)?
    } else {
        sweep.tasks.clone()
    };
    let methods = if sweep.methods.is_empty() {
        cfg.protocol.methods.clone()
    } else {
        sweep.methods.clone()
    };
    let p = &cfg.protocol;
    let n_rounds = sweep.rounds.unwrap_or(p.rounds);
    if n_rounds > p.rounds {
        return Err(ExperimentError::SweepRounds {
            asked: n_rounds,
            has: p.rounds,
        });
    }
    let rounds: Vec<usize> = (p.first_round..p.first_round + n_rounds).collect();
    let points: Vec<SeverityPoint> = sweep
        .axis
        .iter()
        .flat_map(|a| a.values.iter().map(move |&v| (a, v)))
        .map(|(a, v)| severity_point(&cfg.collect.params, a.kind, &a.param, v))
        .collect::<Result<_, _>>()?;

    let t0 = Instant::now();
    let data_dir = req
        .data_dir
        .map_or_else(|| req.run_dir.join("data"), Path::to_path_buf);
    let sweep_dir = req
        .sweep_data_dir
        .map_or_else(|| req.run_dir.join("sweep_data"), Path::to_path_buf);
    create_dir(&sweep_dir)?;
    let mut data = Vec::new();
    let mut sets = Vec::new();
    for &task in &tasks {
        let ccfg = CollectConfig {
            episodes: sweep.episodes.unwrap_or(cfg.collect.episodes),
            progress: req.progress,
            ..collect_config(&cfg, task)
        };
        let mut faulty = Vec::new();
        for (i, point) in points.iter().enumerate() {
            let (eps, info) = point_set(&ccfg, point, i, &sweep_dir)?;
            if req.progress {
                eprintln!(
                    "sweep {} {} {} = {}: {} episodes, task success {:.0} % ({})",
                    task.name(),
                    point.kind.name(),
                    point.param,
                    point.value,
                    info.episodes,
                    100.0 * info.task_success,
                    if info.collected {
                        "collected"
                    } else {
                        "reused"
                    }
                );
            }
            faulty.push((point.kind, eps));
            sets.push(info);
        }
        data.push(TaskData {
            task,
            normal: load_normal(&cfg, task, &data_dir)?,
            faulty,
            trace_pair: None,
        });
    }
    let collect_s = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let fits = Fits::new(&cfg, &data, &methods, &run.selection);
    let len = (rounds.len() * fits.jobs.len()) as u64;
    let bar = progress::bar(len, "sweep", "trainings", req.progress);
    let mut entries = Vec::new();
    for &round in &rounds {
        let (_, results) = fits.round(&cfg, &data, round, false, None, &|| bar.inc(1))?;
        for (&(t, m), (scores, _)) in fits.jobs.iter().zip(&results) {
            entries.extend(point_entries(
                fits.config_of(&cfg, t, m),
                &data[t],
                round,
                m,
                scores,
            )?);
        }
        bar.set_message(format!("round {round} done"));
    }
    bar.finish_and_clear();
    let fit_s = t1.elapsed().as_secs_f64();

    let rows = summarise(&points, &sets, &entries);
    let mut outcome = SweepOutcome {
        run: req.run_dir.display().to_string(),
        config: sweep.clone(),
        rounds,
        points,
        sets,
        entries,
        rows,
        figures: Vec::new(),
        seconds: (collect_s, fit_s),
    };
    outcome.figures = write_figures(req.run_dir, &outcome);
    write(&req.run_dir.join("sweep.csv"), sweep_csv(&outcome.rows))?;
    write(&req.run_dir.join("sweep.txt"), report(&outcome))?;
    write(
        &req.run_dir.join("sweep.json"),
        serde_json::to_string_pretty(&outcome)?,
    )?;
    Ok(outcome)
}

/// The pipeline's assessment of one method's scores, point by point: each point is judged as
/// the pipeline judges a fault kind (its set alone against the held-out normal episodes).
fn point_entries(
    cfg: &PipelineConfig,
    data: &TaskData,
    round: usize,
    method: Method,
    s: &MethodScores,
) -> Result<Vec<SweepEntry>, ExperimentError> {
    let mut out = Vec::new();
    for (point, ((kind, eps), faulty)) in data.faulty.iter().zip(&s.faulty).enumerate() {
        let one = TaskData {
            task: data.task,
            normal: Vec::new(),
            faulty: vec![(*kind, eps.clone())],
            trace_pair: None,
        };
        let scores = MethodScores {
            val: s.val.clone(),
            eval: s.eval.clone(),
            faulty: vec![faulty.clone()],
            ..MethodScores::default()
        };
        let r = assess(cfg, &one, round, method, &scores)?;
        let all = |j: &String| j == "all";
        out.push(SweepEntry {
            round,
            task: data.task.name().into(),
            point,
            method,
            auc_a: r.auc.iter().find(|e| all(&e.joints)).map(|e| e.auc_a),
            detected_per_step: r
                .alarm
                .iter()
                .find(|e| all(&e.joints))
                .map_or(0.0, |e| e.detected_within_horizon),
            detected_at_episode_far: r
                .episode_alarm
                .iter()
                .filter(|e| e.shape == ThresholdShape::Constant)
                .map(|e| (e.target_episode_far, e.detected_within_horizon))
                .collect(),
            failed_detected_at_episode_far: r
                .episode_alarm
                .iter()
                .filter(|e| e.shape == ThresholdShape::Constant)
                .map(|e| (e.target_episode_far, e.failed_detected_within_horizon))
                .collect(),
        });
    }
    Ok(out)
}
