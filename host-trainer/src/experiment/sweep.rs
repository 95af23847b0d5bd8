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

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, ParamRanges, Task};

use super::config::PipelineConfig;
use super::evaluate::{assess, Method, MethodScores, TaskData, EPISODE_FAR};
use super::figures;
use super::run::{collect_config, load_normal, mismatch, trainings_bar, Fits, Outcome};
use super::tables::Stats;
use crate::collect::{collect_faulty, to_episode_set, CollectConfig};
use crate::dataset::{read_episodes, write_episodes};

/// What `host-trainer sweep` reads from its `--config` TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// Faulty episodes per task and severity value (absent: the run's `collect.episodes`, so the
    /// default-value point reproduces the run's set).
    #[serde(default)]
    pub episodes: Option<usize>,
    /// The run's first `rounds` rounds are refitted (absent: all of them).
    #[serde(default)]
    pub rounds: Option<usize>,
    /// Tasks (empty: the run's).
    #[serde(default)]
    pub tasks: Vec<Task>,
    /// Methods (empty: the run's `protocol.methods`).
    #[serde(default)]
    pub methods: Vec<Method>,
    /// The swept parameters, one `[[axis]]` table each.
    pub axis: Vec<Axis>,
}

/// One swept parameter of one fault kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// Fault kind.
    pub kind: FaultKind,
    /// The `[collect.params]` key it sets (`gain`, `offset_nm`, `delay_physics_steps`,
    /// `viscous`, `coulomb_nm`, `period_steps`, `drift_per_step`).
    pub param: String,
    /// Its values, in plotting order.
    pub values: Vec<f64>,
}

impl SweepConfig {
    /// Reads and checks a sweep configuration.
    pub fn from_toml(text: &str) -> Result<SweepConfig, String> {
        let c: SweepConfig = toml::from_str(text).map_err(|e| format!("sweep config: {e}"))?;
        if c.axis.is_empty() {
            return Err("sweep config: no [[axis]]".into());
        }
        if c.episodes == Some(0) || c.rounds == Some(0) {
            return Err("sweep config: episodes and rounds must be at least 1".into());
        }
        for (i, a) in c.axis.iter().enumerate() {
            if a.values.is_empty() {
                return Err(format!("sweep config: axis {} has no values", i + 1));
            }
            if c.axis[..i]
                .iter()
                .any(|b| b.kind == a.kind && b.param == a.param)
            {
                return Err(format!(
                    "sweep config: {} {} is swept twice",
                    a.kind.name(),
                    a.param
                ));
            }
        }
        Ok(c)
    }
}

/// One severity value of one axis: the parameters every episode of its set is drawn with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeverityPoint {
    /// Fault kind.
    pub kind: FaultKind,
    /// The swept key.
    pub param: String,
    /// Its value.
    pub value: f64,
    /// The run's parameters with the swept key set to `value`.
    pub params: ParamRanges,
}

/// `base` with `param` set to the fixed `value`, checked by sim-host (the key exists, `kind`
/// reads it, the value makes a valid fault).
pub fn severity_point(
    base: &ParamRanges,
    kind: FaultKind,
    param: &str,
    value: f64,
) -> Result<SeverityPoint, String> {
    let with = |p: &ParamRanges| -> Result<ParamRanges, String> {
        let mut t = toml::Value::try_from(p).map_err(|e| e.to_string())?;
        if let toml::Value::Table(t) = &mut t {
            // sim-host parses the text form, so an integer key refuses a fractional value.
            t.insert(param.into(), toml::Value::String(format!("{value}")));
        }
        t.try_into()
            .map_err(|e: toml::de::Error| format!("{} {param} = {value}: {e}", kind.name()))
    };
    if !with(&ParamRanges::default())?.unused_by(kind).is_empty() {
        return Err(format!("{} does not read {param}", kind.name()));
    }
    let params = with(base)?;
    params
        .check(kind)
        .map_err(|e| format!("{} {param} = {value}: {e}", kind.name()))?;
    Ok(SeverityPoint {
        kind,
        param: param.into(),
        value,
        params,
    })
}

/// The axis label of a swept key, with its unit.
pub fn param_label(param: &str) -> String {
    match param {
        "gain" => "torque gain g (command × g)".into(),
        "offset_nm" => "torque offset b (N·m)".into(),
        "delay_physics_steps" => "actuation delay d (physics steps of 2 ms)".into(),
        "viscous" => "added viscous friction c (N·m·s/rad)".into(),
        "coulomb_nm" => "added Coulomb friction F (N·m)".into(),
        "period_steps" => "stuck half period k (control steps)".into(),
        "drift_per_step" => "sensor drift r (per control step)".into(),
        other => other.into(),
    }
}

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
    /// operating points ([`EPISODE_FAR`]).
    pub detected_at_episode_far: Vec<(f64, f64)>,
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

fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), String> {
    sim_host::atomic_file::write_atomic(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// A finished run's record: `<run>/results.json`.
pub fn read_run(run_dir: &Path) -> Result<Outcome, String> {
    let path = run_dir.join("results.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "{}: {e} (sweep needs a finished pipeline run)",
            path.display()
        )
    })?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// The faulty set of `ccfg.task` at `point`: the matching file in `dir`, else collected and
/// written there.
fn point_set(
    ccfg: &CollectConfig,
    point: &SeverityPoint,
    index: usize,
    dir: &Path,
) -> Result<(Vec<crate::dataset::Episode>, PointSet), String> {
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
            write_episodes(&path, &s).map_err(|e| format!("{}: {e}", path.display()))?;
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
pub fn run_sweep(sweep: &SweepConfig, req: &SweepRequest<'_>) -> Result<SweepOutcome, String> {
    let run = read_run(req.run_dir)?;
    let mut cfg: PipelineConfig = run.config.clone();
    if let Some(t) = req.threads {
        cfg.protocol.threads = t;
    }
    let tasks: Vec<Task> = if sweep.tasks.is_empty() {
        run.data
            .iter()
            .map(|d| <Task as clap::ValueEnum>::from_str(&d.task, true))
            .collect::<Result<_, _>>()?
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
        return Err(format!(
            "the sweep asks for {n_rounds} rounds, the run has {}",
            p.rounds
        ));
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
    std::fs::create_dir_all(&sweep_dir).map_err(|e| format!("{}: {e}", sweep_dir.display()))?;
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
    let bar = trainings_bar(rounds.len() * fits.jobs.len(), "sweep", req.progress);
    let mut entries = Vec::new();
    for &round in &rounds {
        let (_, results) = fits.round(&cfg, &data, round, false, &|| bar.inc(1))?;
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
        serde_json::to_string_pretty(&outcome).map_err(|e| e.to_string())?,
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
) -> Result<Vec<SweepEntry>, String> {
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
                .map(|e| (e.target_episode_far, e.detected_within_horizon))
                .collect(),
        });
    }
    Ok(out)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The rows over rounds, in point, task and method order.
pub fn summarise(
    points: &[SeverityPoint],
    sets: &[PointSet],
    entries: &[SweepEntry],
) -> Vec<SweepRow> {
    let mut rows = Vec::new();
    for set in sets {
        let Some(point) = points.get(set.point) else {
            continue;
        };
        let mine: Vec<&SweepEntry> = entries
            .iter()
            .filter(|e| e.point == set.point && e.task == set.task)
            .collect();
        let mut methods: Vec<Method> = Vec::new();
        for e in &mine {
            if !methods.contains(&e.method) {
                methods.push(e.method);
            }
        }
        for m in methods {
            let of: Vec<&SweepEntry> = mine.iter().copied().filter(|e| e.method == m).collect();
            let aucs: Vec<f64> = of.iter().filter_map(|e| e.auc_a).collect();
            let detected = EPISODE_FAR
                .iter()
                .map(|&far| {
                    let v: Vec<f64> = of
                        .iter()
                        .filter_map(|e| {
                            e.detected_at_episode_far
                                .iter()
                                .find(|d| d.0 == far)
                                .map(|d| d.1)
                        })
                        .collect();
                    (far, mean(&v))
                })
                .collect();
            let per_step: Vec<f64> = of.iter().map(|e| e.detected_per_step).collect();
            rows.push(SweepRow {
                kind: point.kind,
                param: point.param.clone(),
                value: point.value,
                task: set.task.clone(),
                method: m,
                auc_a: Stats::of(&aucs),
                detected_at_episode_far: detected,
                detected_per_step: mean(&per_step),
                task_success: set.task_success,
                episodes: set.episodes,
            });
        }
    }
    rows
}

/// `sweep.csv`: one row per kind × value × task × method; empty AUC_a where no injection step
/// had both normal and faulty windows.
pub fn sweep_csv(rows: &[SweepRow]) -> String {
    use std::fmt::Write;
    let mut s = String::from("kind,param,value,task,method,rounds,auc_a,auc_a_std");
    for far in EPISODE_FAR {
        let _ = write!(s, ",detected_at_{}pct_episode_far", far * 100.0);
    }
    s.push_str(",detected_per_step,task_success,episodes\n");
    for r in rows {
        let (n, mean, std) = r.auc_a.map_or((0, String::new(), String::new()), |a| {
            (a.n, format!("{:.6}", a.mean), format!("{:.6}", a.std))
        });
        let _ = write!(
            s,
            "{},{},{},{},{},{n},{mean},{std}",
            r.kind.name(),
            r.param,
            r.value,
            r.task,
            r.method.key()
        );
        for (_, d) in &r.detected_at_episode_far {
            let _ = write!(s, ",{d:.4}");
        }
        let _ = writeln!(
            s,
            ",{:.4},{:.4},{}",
            r.detected_per_step, r.task_success, r.episodes
        );
    }
    s
}

/// The printed tables: per task and axis, AUC_a (mean over rounds) per value and method, the
/// controller's success, and the detection at 1 % per-episode false alarms of the best method.
pub fn report(o: &SweepOutcome) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let mut methods: Vec<Method> = Vec::new();
    for r in &o.rows {
        if !methods.contains(&r.method) {
            methods.push(r.method);
        }
    }
    let mut tasks: Vec<&str> = Vec::new();
    for set in &o.sets {
        if !tasks.contains(&set.task.as_str()) {
            tasks.push(&set.task);
        }
    }
    for axis in &o.config.axis {
        for task in &tasks {
            let _ = writeln!(
                s,
                "\n{task}, {} ({}): AUC_a, mean over {} rounds",
                axis.kind.name(),
                param_label(&axis.param),
                o.rounds.len()
            );
            let _ = write!(s, "{:>8} {:>8}", axis.param_short(), "success");
            for m in &methods {
                let _ = write!(s, " {:>13}", m.label());
            }
            let _ = writeln!(s, " {:>13}", "det. 1 % AVRIL");
            for &v in &axis.values {
                let rows: Vec<&SweepRow> = o
                    .rows
                    .iter()
                    .filter(|r| r.kind == axis.kind && r.param == axis.param && r.value == v)
                    .filter(|r| r.task == *task)
                    .collect();
                let Some(first) = rows.first() else { continue };
                let _ = write!(s, "{v:>8} {:>7.0}%", 100.0 * first.task_success);
                for m in &methods {
                    let a = rows.iter().find(|r| r.method == *m).and_then(|r| r.auc_a);
                    let _ = write!(
                        s,
                        " {:>13}",
                        a.map_or("-".into(), |a| format!("{:.3}", a.mean))
                    );
                }
                let det = rows
                    .iter()
                    .find(|r| r.method == Method::AvrilBeta)
                    .and_then(|r| r.detected_at_episode_far.first())
                    .map_or("-".into(), |d| format!("{:.2}", d.1));
                let _ = writeln!(s, " {det:>13}");
            }
        }
    }
    let _ = writeln!(
        s,
        "\nrounds {:?}; collect {:.0} s, fit and score {:.0} s",
        o.rounds, o.seconds.0, o.seconds.1
    );
    s
}

impl Axis {
    /// A column header for the swept key.
    fn param_short(&self) -> &str {
        match self.param.as_str() {
            "gain" => "g",
            "offset_nm" => "b",
            "delay_physics_steps" => "d",
            "viscous" => "c",
            "coulomb_nm" => "F",
            "period_steps" => "k",
            "drift_per_step" => "r",
            other => other,
        }
    }
}

/// One figure per axis, `sweep_<kind>[_<param>]`: AUC_a against the value, a line per method,
/// a panel per task.
fn write_figures(dir: &Path, o: &SweepOutcome) -> Vec<String> {
    let mut out = Vec::new();
    for axis in &o.config.axis {
        // A kind swept along one parameter is named by the kind alone.
        let twice = o.config.axis.iter().filter(|a| a.kind == axis.kind).count() > 1;
        let stem: PathBuf = dir.join(if twice {
            format!("sweep_{}_{}", axis.kind.name(), axis.param)
        } else {
            format!("sweep_{}", axis.kind.name())
        });
        let mut panels: Vec<figures::SeverityPanel> = Vec::new();
        for row in o
            .rows
            .iter()
            .filter(|r| r.kind == axis.kind && r.param == axis.param)
        {
            let Some(a) = row.auc_a else { continue };
            let p = match panels.iter().position(|p| p.task == row.task) {
                Some(i) => &mut panels[i],
                None => {
                    panels.push(figures::SeverityPanel {
                        task: row.task.clone(),
                        curves: Vec::new(),
                    });
                    let last = panels.len() - 1;
                    &mut panels[last]
                }
            };
            match p.curves.iter_mut().find(|c| c.0 == row.method) {
                Some(c) => c.1.push((row.value, a.mean)),
                None => p.curves.push((row.method, vec![(row.value, a.mean)])),
            }
        }
        for p in &mut panels {
            for c in &mut p.curves {
                c.1.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
        }
        let title = format!(
            "{}: AUC_a against severity",
            axis.kind.name().replace('_', "-")
        );
        match figures::write_severity(&stem, &title, &param_label(&axis.param), &panels) {
            Ok(files) => out.extend(files.iter().map(|p| p.display().to_string())),
            Err(e) => out.push(format!("error: {e}")),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_sets_only_the_swept_key_and_sim_host_checks_it() {
        let base = ParamRanges {
            coulomb_nm: Some(sim_host::fault::ValueRange::fixed(1.0)),
            ..ParamRanges::default()
        };
        let p = severity_point(&base, FaultKind::JointFriction, "viscous", 12.5).unwrap();
        assert_eq!(
            p.params.viscous,
            Some(sim_host::fault::ValueRange::fixed(12.5))
        );
        assert_eq!(p.params.coulomb_nm, base.coulomb_nm, "the other key stays");
        let d = severity_point(
            &base,
            FaultKind::ActuationDelay,
            "delay_physics_steps",
            25.0,
        );
        assert_eq!(
            d.unwrap().params.delay_physics_steps,
            Some(sim_host::fault::ValueRange::fixed(25))
        );
        for (kind, param, value, why) in [
            (FaultKind::PartialTorqueLoss, "gain", 1.5, "gain"),
            (
                FaultKind::PartialTorqueLoss,
                "offset_nm",
                2.0,
                "does not read",
            ),
            (FaultKind::ActuationDelay, "delay_physics_steps", 2.5, "2.5"),
            (FaultKind::TorqueOffset, "bogus", 1.0, "bogus"),
        ] {
            let e = severity_point(&base, kind, param, value).unwrap_err();
            assert!(e.contains(why), "{param} = {value}: {e}");
        }
    }

    #[test]
    fn the_shipped_sweep_config_is_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let short = dir.join("sweep-fault-library-short.toml");
        SweepConfig::from_toml(&std::fs::read_to_string(short).unwrap()).unwrap();
        let path = dir.join("sweep-fault-library.toml");
        let c = SweepConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
        let kinds: Vec<FaultKind> = c.axis.iter().map(|a| a.kind).collect();
        for k in [
            FaultKind::PartialTorqueLoss,
            FaultKind::TorqueOffset,
            FaultKind::ActuationDelay,
            FaultKind::JointFriction,
        ] {
            assert!(kinds.contains(&k), "{}", k.name());
        }
        for a in &c.axis {
            for &v in &a.values {
                severity_point(&ParamRanges::default(), a.kind, &a.param, v).unwrap();
            }
        }
        assert!(SweepConfig::from_toml("episodes = 3\n").is_err());
        assert!(SweepConfig::from_toml(
            "[[axis]]\nkind = \"torque_offset\"\nparam = \"offset_nm\"\nvalues = []\n"
        )
        .is_err());
    }
}
