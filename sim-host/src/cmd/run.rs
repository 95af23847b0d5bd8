//! `sim-host run`: record scripted episodes (optionally with faults) to a safetensors file and,
//! optionally, a candump log.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use rayon::prelude::*;
use sim_host::check::{thread_pool, EnvCache};
use sim_host::cli::{at_least_one, EpisodeArgs};
use sim_host::dataset::{record_episode, write_episodes, EpisodeRecord};
use sim_host::scripted::Scripted;
use sim_host::{CheckError, EnvConfig, Task};

use super::{ensure_parent, threads};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Task to run.
    #[arg(long, value_enum)]
    task: Task,
    /// Number of episodes.
    #[arg(long, value_parser = at_least_one, default_value_t = 10)]
    episodes: usize,
    #[command(flatten)]
    episode: EpisodeArgs,
    /// Keep only episodes that succeed (the paper's normal-operation data).
    #[arg(long)]
    only_success: bool,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = at_least_one)]
    threads: Option<usize>,
    /// Output safetensors file.
    #[arg(long)]
    out: PathBuf,
    /// Also write the episodes as CAN frames to this candump `.log` (can/avril.dbc layout).
    #[arg(long)]
    candump: Option<PathBuf>,
}

/// Consumers of recorded episodes: `run` feeds every sink (the safetensors file, and the
/// candump log when asked for).
trait EpisodeSink {
    fn finish(&mut self, cfg: &EnvConfig, episodes: &[EpisodeRecord]) -> Result<String>;
}

struct SafetensorsSink {
    path: PathBuf,
}

impl EpisodeSink for SafetensorsSink {
    fn finish(&mut self, cfg: &EnvConfig, episodes: &[EpisodeRecord]) -> Result<String> {
        write_episodes(&self.path, cfg, episodes)
            .with_context(|| format!("writing {}", self.path.display()))?;
        Ok(format!(
            "wrote {} episodes to {}",
            episodes.len(),
            self.path.display()
        ))
    }
}

/// Writes the kept episodes as the sensor side's CAN frames, in candump format.
struct CandumpSink {
    path: PathBuf,
}

impl EpisodeSink for CandumpSink {
    fn finish(&mut self, _cfg: &EnvConfig, episodes: &[EpisodeRecord]) -> Result<String> {
        let frames = sim_host::can_log::episode_frames(episodes, 0);
        let start_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        sim_host::atomic_file::write_atomic(
            &self.path,
            sim_host::can_log::candump_text(&frames, "vcan0", start_us),
        )
        .with_context(|| format!("writing {}", self.path.display()))?;
        Ok(format!(
            "wrote {} CAN frames to {}",
            frames.len(),
            self.path.display()
        ))
    }
}

/// Runs `sim-host run`.
pub fn run(a: RunArgs) -> Result<()> {
    let task: Task = a.task;
    let cfg = a.episode.env.build(task)?;
    ensure_parent(&a.out)?;
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let jobs = a.episode.jobs(cfg.horizon, a.episodes)?;
    let pb = progress::bar(jobs.len() as u64, "run", "episodes", true);
    let make = |_t: Task| cfg.clone();
    let records = thread_pool(threads(a.threads))
        .map_err(CheckError::from)
        .and_then(|pool| {
            pool.install(|| {
                jobs.par_iter()
                    .map_init(
                        || EnvCache::new(&make),
                        |cache, (seed, fault)| {
                            let env = cache.get(task)?;
                            let mut ctl = Scripted::new(task);
                            let r = record_episode(env, *seed, fault.clone(), |e| {
                                ctl.act(&e.privileged())
                            })?;
                            pb.inc(1);
                            Ok(r)
                        },
                    )
                    .collect::<Result<Vec<_>, CheckError>>()
            })
        })
        .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let total = records.len();
    let ok = records.iter().filter(|r| r.final_success()).count();
    let kept: Vec<EpisodeRecord> = if a.only_success {
        records.into_iter().filter(|r| r.final_success()).collect()
    } else {
        records
    };
    if kept.is_empty() {
        bail!("no episode to write ({ok}/{total} succeeded)");
    }
    let mut sinks: Vec<Box<dyn EpisodeSink>> = vec![Box::new(SafetensorsSink {
        path: a.out.clone(),
    })];
    if let Some(path) = &a.candump {
        ensure_parent(path)?;
        sinks.push(Box::new(CandumpSink { path: path.clone() }));
    }
    eprintln!("{ok}/{total} episodes succeeded");
    for s in sinks.iter_mut() {
        eprintln!("{}", s.finish(&cfg, &kept)?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cli, Cmd};
    use clap::Parser;
    use sim_host::fault::FaultParams;
    use sim_host::FaultKind;

    /// The episode options of `sim-host run --task door --out x.safetensors EXTRA…`.
    fn run_args(extra: &[&str]) -> Result<EpisodeArgs, clap::Error> {
        let mut argv = vec![
            "sim-host",
            "run",
            "--task",
            "door",
            "--out",
            "x.safetensors",
        ];
        argv.extend_from_slice(extra);
        match Cli::try_parse_from(argv)?.cmd {
            Cmd::Run(a) => Ok(a.episode),
            _ => unreachable!(),
        }
    }

    #[test]
    fn run_flags_become_fault_specs() {
        let a = run_args(&[
            "--fault",
            "partial-torque-loss",
            "--gain",
            "0.2..0.4",
            "--start-step",
            "10..20",
            "--joints",
            "2,5",
        ])
        .unwrap();
        let specs = a.fault_args.specs(a.fault, a.seed, 20).unwrap();
        for s in specs.iter().map(|s| s.as_ref().unwrap()) {
            assert_eq!(s.kind, FaultKind::PartialTorqueLoss);
            assert_eq!(s.joints, vec![1, 4]);
            assert!((10..=20).contains(&s.start_step));
            assert!(matches!(s.params, FaultParams::Gain(g) if (0.2..=0.4).contains(&g)));
        }
        // the same command line gives the same specs
        assert_eq!(specs, a.fault_args.specs(a.fault, a.seed, 20).unwrap());
        // defaults: the kind's documented parameters
        let a = run_args(&["--fault", "joint-friction", "--start-step", "7"]).unwrap();
        let s = a.fault_args.specs(a.fault, 0, 1).unwrap()[0]
            .clone()
            .unwrap();
        assert_eq!(s.start_step, 7);
        assert_eq!(
            s.params,
            FaultParams::Friction {
                viscous: 5.0,
                coulomb: 0.0
            }
        );
        // negative values where they make sense
        let a = run_args(&["--fault", "torque-offset", "--offset", "-3"]).unwrap();
        let s = a.fault_args.specs(a.fault, 0, 1).unwrap()[0]
            .clone()
            .unwrap();
        assert_eq!(s.params, FaultParams::OffsetNm(-3.0));
        let a = run_args(&["--fault", "sensor-drift", "--drift", "-0.01..-0.001"]).unwrap();
        let s = a.fault_args.specs(a.fault, 0, 1).unwrap()[0]
            .clone()
            .unwrap();
        assert!(matches!(s.params, FaultParams::DriftPerStep(r) if (-0.01..=-0.001).contains(&r)));
        // sensor faults take the joints carrying IMU nodes
        let a = run_args(&["--fault", "sensor-dropout", "--joints", "4,7"]).unwrap();
        let s = a.fault_args.specs(a.fault, 0, 1).unwrap()[0]
            .clone()
            .unwrap();
        assert_eq!(s.joints, vec![3, 6]);
        let a = run_args(&["--fault", "sensor-freeze", "--joints", "2"]).unwrap();
        assert!(a.fault_args.specs(a.fault, 0, 1).is_err());
        // a parameter of another kind, a parameter without a fault, a bad range: refused
        let a = run_args(&["--fault", "torque-offset", "--gain", "0.5"]).unwrap();
        assert!(a.fault_args.specs(a.fault, 0, 1).is_err());
        let a = run_args(&["--delay", "3"]).unwrap();
        assert!(a.fault_args.specs(a.fault, 0, 1).is_err());
        assert!(run_args(&["--fault", "actuation-delay", "--delay", "9..3"]).is_err());
        let a = run_args(&["--fault", "partial-torque-loss", "--gain", "1.5"]).unwrap();
        assert!(a.fault_args.specs(a.fault, 0, 1).is_err());
        // no fault: no specs
        let a = run_args(&[]).unwrap();
        assert_eq!(a.fault_args.specs(a.fault, 0, 3).unwrap(), vec![None; 3]);
    }
}
