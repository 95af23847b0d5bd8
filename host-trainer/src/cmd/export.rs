//! `host-trainer export` and `host-trainer quant-report`.
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use clap::Args;
use detector_core::OBS_DIM;
use host_trainer::avril::checkpoint;
use host_trainer::dataset::{read_episodes, Episode};
use host_trainer::export::{quantize, report, Scheme};
use host_trainer::metrics::window_scores;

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
    #[arg(long, default_value_t = 0.01)]
    pub far: f64,
    /// Alarm window, control steps (the paper: 3).
    #[arg(long, default_value_t = 3)]
    pub window: u8,
    /// Model id written into the blobs (reported in the status frame).
    #[arg(long, default_value_t = 1)]
    pub model_id: u32,
    /// Output folder.
    #[arg(long, default_value = "runs/export")]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `quant-report`.
#[derive(Args)]
pub struct QuantReportArgs {
    /// Trained AVRIL checkpoint of the task.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Task name for the table (door, lift).
    #[arg(long)]
    pub task: String,
    /// Normal training episodes: int8 calibration only.
    #[arg(long)]
    pub calibration: PathBuf,
    /// Held-out normal episodes for AUC_a.
    #[arg(long)]
    pub normal: PathBuf,
    /// Faulty episode files, one per fault kind, as `NAME=PATH` (e.g. `stuck-at-zero=sz.safetensors`).
    #[arg(long, value_delimiter = ',', required = true)]
    pub faulty: Vec<String>,
    /// Count instructions per inference of each blob with callgrind (needs valgrind).
    #[arg(long)]
    pub instructions: bool,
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

fn observations(eps: &[Episode]) -> Vec<[f32; OBS_DIM]> {
    eps.iter().flat_map(|e| e.exo.iter().copied()).collect()
}

/// Runs `export`.
pub fn run(a: ExportArgs) -> Result<()> {
    let (model, cfg) = checkpoint::load(&a.checkpoint).map_err(|e| anyhow!("{e}"))?;
    let normal = normal_episodes(&a.normal)?;
    let calib = observations(&normal);
    // The firmware's alarm latches for the rest of the episode, so the rate that matters to an
    // operator is per episode: calibrate on each normal episode's lowest window mean, so that at
    // most `far` of the normal episodes ever alarm. The f32 model's rewards set it for every scheme.
    let mut windows = Vec::new();
    for ep in &normal {
        let w = window_scores(&model.reward_trace(ep)?, usize::from(a.window));
        if let Some(min) = w.into_iter().reduce(f64::min) {
            windows.push(min);
        }
    }
    let threshold = host_trainer::alarm::calibrate_threshold(&windows, a.far)
        .map_err(|e| anyhow!("{e}"))? as f32;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut files = serde_json::Map::new();
    for scheme in Scheme::ALL {
        let bytes = quantize(&model, scheme, a.model_id, &calib, a.window, threshold)?
            .to_bytes()
            .map_err(|e| anyhow!("{scheme}: {e}"))?;
        let path = a
            .out
            .join(format!("detector_{}.blob", scheme.name().replace('-', "_")));
        std::fs::write(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        files.insert(
            scheme.name().into(),
            serde_json::json!({"path": path.display().to_string(), "bytes": bytes.len()}),
        );
    }
    let summary = serde_json::json!({
        "checkpoint": a.checkpoint.display().to_string(), "prior": format!("{:?}", cfg.prior),
        "calibration_episodes": normal.len(), "calibration_observations": calib.len(),
        "window": a.window, "false_alarm_rate": a.far, "threshold": threshold, "model_id": a.model_id,
        "blobs": files,
    });
    std::fs::write(
        a.out.join("export.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if a.json {
        println!("{summary}");
    } else {
        println!(
            "wrote {} (threshold {threshold:.4}: at most {:.1}% of {} normal episodes alarm)",
            a.out.display(),
            100.0 * a.far,
            windows.len()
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

/// Runs `quant-report`.
pub fn run_quant_report(a: QuantReportArgs) -> Result<()> {
    let (model, _cfg) = checkpoint::load(&a.checkpoint).map_err(|e| anyhow!("{e}"))?;
    let calib = observations(&normal_episodes(&a.calibration)?);
    let normal = normal_episodes(&a.normal)?;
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
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut blobs = Vec::new();
    for scheme in Scheme::ALL {
        let bytes = quantize(&model, scheme, 1, &calib, 3, 0.0)?
            .to_bytes()
            .map_err(|e| anyhow!("{scheme}: {e}"))?;
        let path = a.out.join(format!(
            "{}_{}.blob",
            a.task,
            scheme.name().replace('-', "_")
        ));
        std::fs::write(&path, &bytes)?;
        let instr = if a.instructions {
            Some(count_instructions(&path)?)
        } else {
            None
        };
        blobs.push((scheme.name().to_string(), bytes, instr));
    }
    let rows = report::task_rows(&a.task, &blobs, &normal, &faulty)?;
    let table = report::markdown(&rows);
    std::fs::write(a.out.join(format!("{}_quant_report.md", a.task)), &table)?;
    std::fs::write(
        a.out.join(format!("{}_quant_report.json", a.task)),
        serde_json::to_string_pretty(&rows)?,
    )?;
    let plot_path = a.out.join(format!("{}_quant_report.svg", a.task));
    match sim_host::plot::load_font(None)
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
