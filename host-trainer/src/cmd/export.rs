//! `host-trainer export` and `host-trainer quant-report`.
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use clap::Args;
use host_trainer::avril::checkpoint;
use host_trainer::dataset::{read_episodes, Episode};
use host_trainer::export::{quantize, report, Scheme, ThresholdPolicy};

/// Arguments of `export`.
#[derive(Args)]
pub struct ExportArgs {
    /// Trained AVRIL checkpoint (safetensors, written by `pipeline` or `train_avril`).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Normal-operation episodes (sim-host episode file) for int8 calibration and the alarm
    /// threshold: training or validation data, never faults.
    #[arg(long)]
    pub normal: PathBuf,
    /// Target false-alarm rate per normal episode (the alarm latches).
    #[arg(long, default_value_t = 0.01, value_parser = super::rate)]
    pub far: f64,
    /// Alarm window, control steps (the paper: 3).
    #[arg(long, default_value_t = 3, value_parser = super::window)]
    pub window: u8,
    /// Model id written into the blobs (reported in the status frame).
    #[arg(long, default_value_t = 1)]
    pub model_id: u32,
    /// Output folder.
    #[arg(long, default_value = "runs/export")]
    pub out: PathBuf,
    /// File name prefix: `<prefix>_int8.blob`, `<prefix>_export.json` (e.g. the task name).
    #[arg(long, default_value = "detector")]
    pub prefix: String,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `quant-report`.
#[derive(Args)]
pub struct QuantReportArgs {
    /// A finished `pipeline` run folder: every task with a detector checkpoint is reported,
    /// calibrated on the run's first round's training episodes and scored on its held-out
    /// normal episodes and every faulty episode (the split the checkpoint was trained with).
    #[arg(long, conflicts_with_all = ["checkpoint", "task", "calibration", "normal", "faulty"])]
    pub run: Option<PathBuf>,
    /// The run's episode folder, when not `<run>/data` (the pipeline's `--data`).
    #[arg(long, requires = "run")]
    pub data: Option<PathBuf>,
    /// Trained AVRIL checkpoint of the task (without `--run`).
    #[arg(long, required_unless_present = "run")]
    pub checkpoint: Option<PathBuf>,
    /// Task name for the table (door, lift).
    #[arg(long, required_unless_present = "run")]
    pub task: Option<String>,
    /// Normal training episodes: int8 calibration only.
    #[arg(long, required_unless_present = "run")]
    pub calibration: Option<PathBuf>,
    /// Held-out normal episodes for AUC_a.
    #[arg(long, required_unless_present = "run")]
    pub normal: Option<PathBuf>,
    /// Faulty episode files, one per fault kind, as `NAME=PATH` (e.g. `stuck-at-zero=sz.safetensors`).
    #[arg(long, value_delimiter = ',', required_unless_present = "run")]
    pub faulty: Vec<String>,
    /// Alarm window written into the report's blobs and used for AUC_a (without `--run`; with
    /// it, the run's f32 blob says).
    #[arg(long, default_value_t = 3, value_parser = super::window, conflicts_with = "run")]
    pub window: u8,
    /// Alarm threshold written into the report's blobs (without `--run`; AUC_a does not use
    /// it).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = super::finite_f32, conflicts_with = "run")]
    pub threshold: f32,
    /// Count instructions per inference of each blob with callgrind (needs valgrind).
    #[arg(long)]
    pub instructions: bool,
    /// The output of `scripts/mcu.sh --json`: adds its Cortex-M4 columns (flash, RAM with the
    /// stack, instructions per inference and per MAC of the shipped blob of the same task and
    /// scheme; the same layer shapes, so the same costs).
    #[arg(long)]
    pub mcu: Option<PathBuf>,
    /// Output folder (table, JSON, plot, blobs).
    #[arg(long, default_value = "runs/quant-report")]
    pub out: PathBuf,
    /// Print the rows as JSON.
    #[arg(long)]
    pub json: bool,
}

fn normal_episodes(path: &Path) -> Result<Vec<Episode>> {
    let set = read_episodes(path).with_context(|| format!("reading {}", path.display()))?;
    let eps: Vec<Episode> = set
        .episodes()
        .into_iter()
        .filter(|e| e.is_normal())
        .collect();
    if eps.is_empty() {
        anyhow::bail!("{} holds no normal episode", path.display());
    }
    Ok(eps)
}

/// Runs `export`.
pub fn run(a: ExportArgs) -> Result<()> {
    let (model, cfg) = checkpoint::load(&a.checkpoint).map_err(|e| anyhow!("{e}"))?;
    cfg.reading.check_device()?;
    let normal = normal_episodes(&a.normal)?;
    let calib = &normal;
    // The firmware's alarm latches for the rest of the episode, so the rate that matters to an
    // operator is per episode: calibrate on each normal episode's lowest window mean, so that at
    // most `far` of the normal episodes ever alarm. The f32 blob's rewards on the CAN-quantized
    // observations, what the device computes, set it for every scheme: the clean observations'
    // rewards sit higher, and a state that differences positions feels the 0.25 mm steps.
    let f32_blob = quantize(&model, Scheme::F32, a.model_id, calib, a.window, 0.0)?
        .to_bytes()
        .map_err(|e| anyhow!("f32: {e}"))?;
    let traces = report::device_rewards(&f32_blob, &normal)?;
    let threshold = ThresholdPolicy::EpisodeMinimum
        .calibrate(&traces, usize::from(a.window), a.far)
        .map_err(|e| anyhow!("{e}"))? as f32;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut files = serde_json::Map::new();
    for scheme in Scheme::ALL {
        let bytes = quantize(&model, scheme, a.model_id, calib, a.window, threshold)?
            .to_bytes()
            .map_err(|e| anyhow!("{scheme}: {e}"))?;
        let name = format!("{}_{}.blob", a.prefix, scheme.name().replace('-', "_"));
        let path = a.out.join(&name);
        sim_host::atomic_file::write_atomic(&path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
        // File names only: the record stays valid wherever the folder is moved.
        files.insert(
            scheme.name().into(),
            serde_json::json!({"file": name, "bytes": bytes.len()}),
        );
    }
    let summary = serde_json::json!({
        "checkpoint": a.checkpoint.file_name().map(|f| f.to_string_lossy().into_owned()),
        "normal": a.normal.file_name().map(|f| f.to_string_lossy().into_owned()),
        "prior": format!("{:?}", cfg.prior),
        "calibration_episodes": normal.len(), "calibration_observations": calib.iter().map(|e| e.exo.len()).sum::<usize>(),
        "window": a.window, "false_alarm_rate": a.far, "threshold": threshold, "model_id": a.model_id,
        "blobs": files,
    });
    sim_host::atomic_file::write_atomic(
        a.out.join(format!("{}_export.json", a.prefix)),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if a.json {
        println!("{summary}");
    } else {
        println!(
            "wrote {} (threshold {threshold:.4}: at most {:.1}% of {} normal episodes alarm)",
            a.out.display(),
            100.0 * a.far,
            traces.len()
        );
    }
    Ok(())
}

/// Instructions per inference of a blob, by callgrind over the `infer_count` example.
fn count_instructions(blob: &Path) -> Result<u64> {
    let exe = std::env::current_exe()?;
    let bin = exe
        .parent()
        .map(|d| d.join("examples").join("infer_count"))
        .filter(|p| p.exists());
    let bin = bin.ok_or_else(|| {
        anyhow!("build it first: cargo build --release -p detector-core --example infer_count")
    })?;
    let run = |n: &str| -> Result<u64> {
        let out = std::env::temp_dir().join(format!("cg-{}-{n}.out", std::process::id()));
        let status = std::process::Command::new("valgrind")
            .args([
                "--tool=callgrind",
                &format!("--callgrind-out-file={}", out.display()),
            ])
            .arg(&bin)
            .args(["--blob", &blob.display().to_string(), n])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .context("running valgrind")?;
        anyhow::ensure!(status.success(), "valgrind failed");
        let text = std::fs::read_to_string(&out)?;
        let _ = std::fs::remove_file(&out);
        text.lines()
            .find_map(|l| l.strip_prefix("summary: "))
            .and_then(|v| v.trim().parse().ok())
            .ok_or_else(|| anyhow!("no callgrind summary"))
    };
    let n = 2000u64;
    Ok((run(&n.to_string())? - run("0")?) / n)
}

/// One task's rows: every scheme's blob written to `out`, run through detector-core.
fn report_task(
    task: &str,
    checkpoint_path: &Path,
    calib: &[Episode],
    normal: &[Episode],
    faulty: &[(String, Vec<Episode>)],
    alarm: (u8, f32),
    a: &QuantReportArgs,
) -> Result<Vec<report::ReportRow>> {
    let (model, cfg) = checkpoint::load(checkpoint_path).map_err(|e| anyhow!("{e}"))?;
    cfg.reading.check_device()?;
    let mut blobs = Vec::new();
    for scheme in Scheme::ALL {
        let bytes = quantize(&model, scheme, 1, calib, alarm.0, alarm.1)?
            .to_bytes()
            .map_err(|e| anyhow!("{scheme}: {e}"))?;
        let path = a
            .out
            .join(format!("{task}_{}.blob", scheme.name().replace('-', "_")));
        sim_host::atomic_file::write_atomic(&path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
        let instr = if a.instructions {
            Some(count_instructions(&path)?)
        } else {
            None
        };
        blobs.push((scheme.name().to_string(), bytes, instr));
    }
    report::task_rows(task, &blobs, normal, faulty)
}

/// The rows of every task of a pipeline run folder.
fn report_run(run: &Path, a: &QuantReportArgs) -> Result<Vec<report::ReportRow>> {
    use host_trainer::experiment::{evaluate::split, run::load_task, PipelineConfig};
    let cfg_path = run.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path).with_context(|| {
        format!(
            "reading {} (is this a pipeline run folder?)",
            cfg_path.display()
        )
    })?;
    let cfg = PipelineConfig::merge_toml(&PipelineConfig::quick(), &text)
        .map_err(|e| anyhow!("{}: {e}", cfg_path.display()))?;
    let data_dir = a.data.clone().unwrap_or_else(|| run.join("data"));
    let mut rows = Vec::new();
    for task in [sim_host::Task::Door, sim_host::Task::Lift] {
        let ckpt = run
            .join("detector")
            .join(format!("{}_avril_beta.safetensors", task.name()));
        if !ckpt.exists() {
            continue;
        }
        let data = load_task(&cfg, task, &data_dir).map_err(|e| anyhow!("{e}"))?;
        // The run's first round trained the checkpoint: calibrate on its training episodes,
        // score on its held-out normal episodes.
        let sp =
            split(&cfg, data.normal.len(), cfg.protocol.first_round).map_err(|e| anyhow!("{e}"))?;
        let pick = |idx: &[usize]| -> Vec<Episode> {
            idx.iter().map(|&i| data.normal[i].clone()).collect()
        };
        let calib = pick(&sp.train);
        let faulty: Vec<(String, Vec<Episode>)> = data
            .faulty
            .iter()
            .map(|(k, eps)| (k.name().to_string(), eps.clone()))
            .collect();
        // Window and threshold as the run's own device blob carries them.
        let blob_path = run
            .join("detector")
            .join(format!("{}_avril_beta_f32.blob", task.name()));
        let blob = std::fs::read(&blob_path)
            .with_context(|| format!("reading {}", blob_path.display()))?;
        let meta = detector_core::blob::ModelBlob::parse(&blob)
            .map_err(|e| anyhow!("{}: {e}", blob_path.display()))?
            .meta;
        rows.extend(report_task(
            task.name(),
            &ckpt,
            &calib,
            &pick(&sp.eval),
            &faulty,
            (meta.window_len, meta.alarm_threshold),
            a,
        )?);
    }
    anyhow::ensure!(
        !rows.is_empty(),
        "{} has no detector/<task>_avril_beta.safetensors",
        run.display()
    );
    Ok(rows)
}

/// The rows of one task given as files.
fn report_files(a: &QuantReportArgs) -> Result<Vec<report::ReportRow>> {
    let need = |v: &Option<PathBuf>, flag: &str| {
        v.clone()
            .ok_or_else(|| anyhow!("{flag} is required without --run"))
    };
    let task = a
        .task
        .clone()
        .ok_or_else(|| anyhow!("--task is required without --run"))?;
    let calib = normal_episodes(&need(&a.calibration, "--calibration")?)?;
    let normal = normal_episodes(&need(&a.normal, "--normal")?)?;
    let mut faulty = Vec::new();
    for spec in &a.faulty {
        let (name, path) = spec
            .split_once('=')
            .ok_or_else(|| anyhow!("--faulty takes NAME=PATH, got {spec:?}"))?;
        let set = read_episodes(Path::new(path)).with_context(|| format!("reading {path}"))?;
        let eps: Vec<Episode> = set
            .episodes()
            .into_iter()
            .filter(|e| !e.is_normal())
            .collect();
        anyhow::ensure!(!eps.is_empty(), "{path} holds no faulty episode");
        faulty.push((name.to_string(), eps));
    }
    anyhow::ensure!(!faulty.is_empty(), "--faulty is required without --run");
    report_task(
        &task,
        &need(&a.checkpoint, "--checkpoint")?,
        &calib,
        &normal,
        &faulty,
        (a.window, a.threshold),
        a,
    )
}

/// Runs `quant-report`.
pub fn run_quant_report(a: QuantReportArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut rows = match &a.run {
        Some(run) => report_run(run, &a)?,
        None => report_files(&a)?,
    };
    if let Some(path) = &a.mcu {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let figures =
            report::read_target_figures(&text).with_context(|| format!("in {}", path.display()))?;
        report::attach_target_figures(&mut rows, &figures);
    }
    let stem = match (&a.run, &a.task) {
        (None, Some(t)) => format!("{t}_quant_report"),
        _ => "quant_report".to_string(),
    };
    let table = report::markdown(&rows);
    sim_host::atomic_file::write_atomic(a.out.join(format!("{stem}.md")), &table)?;
    sim_host::atomic_file::write_atomic(
        a.out.join(format!("{stem}.json")),
        serde_json::to_string_pretty(&rows)?,
    )?;
    let plot_path = a.out.join(format!("{stem}.svg"));
    match plotting::load_font(None)
        .map_err(|e| anyhow!(e))
        .and_then(|()| report::plot(&rows, &plot_path))
    {
        Ok(()) => eprintln!("wrote {}", plot_path.display()),
        Err(e) => eprintln!("warning: no plot ({e}); the table and JSON are written"),
    }
    if a.json {
        println!("{}", serde_json::to_string(&rows)?);
    } else {
        print!("{table}");
    }
    Ok(())
}
