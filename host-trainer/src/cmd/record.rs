//! `host-trainer record`: episodes driven by the shipped SAC policy (or the scripted
//! controller), optionally with one fixed fault, written as an episode file and as the sensor
//! side's candump log. The detectors are trained on SAC episodes, so this is the log an
//! end-to-end test of a shipped detector replays (`sim-host run` records scripted ones).
use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use host_trainer::collect::{make_controller, run_one, ControllerKind, SensorProfile};
use sim_host::fault::{FaultKind, FaultSpec};
use sim_host::{Env, EnvConfig, Task};

/// Arguments of `record`.
#[derive(Args)]
pub struct RecordArgs {
    /// Task.
    #[arg(long, value_enum)]
    task: Task,
    /// Controller (default: the shipped SAC policy).
    #[arg(long, value_enum, default_value_t = ControllerKind::Sac)]
    controller: ControllerKind,
    /// Folder of the shipped policies.
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes to record, back to back.
    #[arg(long, default_value_t = 1, value_parser = super::at_least_one)]
    episodes: usize,
    /// Fault kind injected into every episode (`sim-host run --help` lists the kinds), with
    /// the kind's default parameters.
    #[arg(long, value_parser = sim_host::cli::FaultKindParser)]
    fault: Option<FaultKind>,
    /// Faulty joints as 1-indexed Panda joint numbers, comma separated (1–3 distinct of 1..7).
    #[arg(long, value_delimiter = ',', requires = "fault")]
    joints: Vec<usize>,
    /// First faulty control step (0 = from the first step).
    #[arg(long, default_value_t = 3, requires = "fault")]
    start_step: usize,
    /// Control steps per episode (default: sim-host's, 100).
    #[arg(long, value_parser = super::at_least_one)]
    horizon: Option<usize>,
    /// sim-host's environment preset: `realistic` enforces the Panda's joint velocity limits
    /// with a protective stop (recorded in the episode file).
    #[arg(long, value_enum, default_value_t = sim_host::EnvPreset::Paper)]
    env_preset: sim_host::EnvPreset,
    /// The exogenous sensor: `realistic` adds the pipeline's IMU-like noise and per-episode
    /// bias (`pipeline --sensor realistic`), what a real sensor node would send.
    #[arg(long, value_enum, default_value_t = SensorProfile::Clean)]
    sensor: SensorProfile,
    /// Write the episodes here (safetensors, the layout `sim-host run` writes).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the episodes' sensor frames here (candump `.log`, can/avril.dbc layout).
    #[arg(long)]
    candump: Option<PathBuf>,
    /// Print one JSON line per episode (seed, steps, success) on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `record`.
pub fn run(a: RecordArgs) -> anyhow::Result<()> {
    if a.out.is_none() && a.candump.is_none() {
        bail!("nothing to write: give --out and/or --candump");
    }
    let task: Task = a.task;
    let fault = match a.fault {
        None => None,
        Some(kind) => {
            if a.joints.is_empty() {
                bail!("--fault needs --joints (1–3 Panda joint numbers, e.g. --joints 4)");
            }
            let joints = a
                .joints
                .iter()
                .map(|&j| match j {
                    1..=7 => Ok(j - 1),
                    _ => Err(anyhow::anyhow!("joint {j}: Panda joints are 1..7")),
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            let spec = FaultSpec::new(kind, joints, a.start_step);
            spec.validate()
                .map_err(|e| anyhow::anyhow!("--fault {}: {e}", kind.name()))?;
            Some(spec)
        }
    };
    let mut env_cfg = EnvConfig::with_preset(task, a.env_preset);
    if let Some(h) = a.horizon {
        env_cfg.horizon = h;
    }
    a.sensor.configure(&mut env_cfg);
    env_cfg.validate()?;
    let mut env = Env::new(env_cfg.clone())?;
    let mut controller = make_controller(a.controller, task, &a.models)?;
    let mut records = Vec::with_capacity(a.episodes);
    for i in 0..a.episodes {
        let seed = a.seed.wrapping_add(i as u64);
        let rec = run_one(&mut env, controller.as_mut(), seed, fault.clone())
            .with_context(|| format!("episode of seed {seed}"))?;
        let line = serde_json::json!({
            "seed": seed,
            "steps": rec.len(),
            "success": rec.final_success(),
            "fault": fault.as_ref().map(|f| f.kind.name()),
            "protective_stop": rec.protective_stop(),
        });
        if a.json {
            println!("{line}");
        } else {
            eprintln!("{line}");
        }
        records.push(rec);
    }
    if let Some(path) = &a.out {
        sim_host::dataset::write_episodes(path, &env_cfg, &records)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {} episodes to {}", records.len(), path.display());
    }
    if let Some(path) = &a.candump {
        let frames = sim_host::can_log::episode_frames(&records, 0);
        let start_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        sim_host::atomic_file::write_atomic(
            path,
            sim_host::can_log::candump_text(&frames, "vcan0", start_us),
        )
        .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {} CAN frames to {}", frames.len(), path.display());
    }
    Ok(())
}
