//! `sim-host check`: the scripted controller's success rates per task, and per fault kind and
//! joint.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use sim_host::check::{run_check, CheckSettings};
use sim_host::cli::{at_least_one, FaultChoice, ParamArgs};
use sim_host::fault::ValueRange;
use sim_host::{EnvPreset, FaultKind};

use super::{bar, ensure_parent, threads};

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// Fault-free episodes per task.
    #[arg(long, value_parser = at_least_one, default_value_t = 100)]
    episodes: usize,
    /// Episodes per (task, fault kind, joint) cell; 0 skips the fault table.
    #[arg(long, value_parser = at_least_one, default_value_t = 20)]
    fault_episodes: usize,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Control steps per episode (default 100).
    #[arg(long)]
    horizon: Option<usize>,
    /// Environment preset (`realistic`: the report counts the protective stops).
    #[arg(long, value_enum, default_value_t = EnvPreset::Paper)]
    preset: EnvPreset,
    /// Fault kinds to check, comma separated (default: all ten).
    #[arg(long, value_enum, value_delimiter = ',')]
    kinds: Option<Vec<FaultChoice>>,
    /// Injection step, or a range LO..HI drawn per episode (default: 1..5, the paper's).
    #[arg(long, value_name = "S|LO..HI", default_value = "1..5")]
    start_step: ValueRange<usize>,
    #[command(flatten)]
    params: ParamArgs,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = at_least_one)]
    threads: Option<usize>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Also write the JSON report to this file.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `sim-host check`.
pub fn run(a: CheckArgs) -> Result<()> {
    let kinds: Vec<FaultKind> = match &a.kinds {
        Some(k) => {
            if k.contains(&FaultChoice::NONE) {
                bail!(
                    "--kinds lists fault kinds; `none` is not one (fault-free episodes always run)"
                );
            }
            k.iter().filter_map(|f| f.kind()).collect()
        }
        None => FaultKind::ALL.to_vec(),
    };
    a.params.check_used_by(&kinds)?;
    let mut s = CheckSettings::new(a.episodes, a.fault_episodes, a.seed, threads(a.threads));
    s.horizon = a.horizon;
    s.kinds = kinds;
    s.fault_start = (a.start_step.lo, a.start_step.hi);
    s.params = a.params.ranges();
    s.preset = a.preset;
    if let Some(h) = s.horizon {
        if s.fault_start.1 >= h {
            bail!(
                "--start-step {} does not fit a horizon of {h}",
                a.start_step
            );
        }
    }
    if s.episodes == 0 && s.fault_episodes == 0 {
        bail!("nothing to run: --episodes and --fault-episodes are both 0");
    }
    if let Some(p) = &a.out {
        ensure_parent(p)?;
    }
    let n = sim_host::check::check_jobs(&s).len();
    let pb = bar(n, "check");
    let report = run_check(&s, &|| pb.inc(1)).map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(p) = &a.out {
        sim_host::atomic_file::write_atomic(p, &json)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.json {
        println!("{json}");
        return Ok(());
    }
    let realistic = s.preset == EnvPreset::Realistic;
    println!(
        "scripted controller, {} threads, {:.1} s{}",
        s.threads,
        report.elapsed_s,
        if realistic { ", realistic preset" } else { "" }
    );
    for t in &report.tasks {
        println!(
            "  {:5} {:4}/{:4} success ({:5.1}%), mean final progress {:.3}",
            t.task,
            t.successes,
            t.episodes,
            100.0 * t.success_rate,
            t.mean_progress
        );
    }
    if realistic {
        // Episodes that ended in a protective stop, and the fastest joint relative to its limit.
        println!("protective stops (episodes), peak joint speed / limit:");
        for t in &report.tasks {
            println!(
                "  {:5} {:20} {:4}/{:4}  {:.2}",
                t.task, "fault-free", t.protective_stops, t.episodes, t.max_speed_ratio
            );
        }
        for k in &report.kinds {
            println!(
                "  {:5} {:20} {:4}/{:4}  {:.2}",
                k.task,
                k.kind.name(),
                k.protective_stops,
                k.episodes,
                k.max_speed_ratio
            );
        }
    }
    if !report.kinds.is_empty() {
        println!(
            "single-joint faults (injected at a step in {}), success rate over all joints:",
            a.start_step
        );
        println!("  task  kind                  success  fault-free  parameters");
        for k in &report.kinds {
            println!(
                "  {:5} {:20} {:6.1}%  {:>9}   {}",
                k.task,
                k.kind.name(),
                100.0 * k.success_rate,
                k.fault_free_success_rate
                    .map_or("-".into(), |r| format!("{:.1}%", 100.0 * r)),
                k.params
            );
        }
        println!("per joint (sensor faults: the joint carrying the IMU node):");
        println!("  task  kind                    j1     j2     j3     j4     j5     j6     j7");
        for k in &report.kinds {
            let row: Vec<String> = (1..=7)
                .map(|jn| {
                    report
                        .faults
                        .iter()
                        .find(|f| f.task == k.task && f.kind == k.kind && f.joint == jn)
                        .map_or("     -".into(), |f| {
                            format!("{:5.0}%", 100.0 * f.success_rate)
                        })
                })
                .collect();
            println!("  {:5} {:20} {}", k.task, k.kind.name(), row.join("  "));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cli, Cmd};
    use clap::Parser;

    #[test]
    fn check_takes_kinds_ranges_and_parameters() {
        let cli = Cli::try_parse_from([
            "sim-host",
            "check",
            "--kinds",
            "stuck-at-zero,actuation-delay",
            "--start-step",
            "10..30",
            "--delay",
            "25",
        ])
        .unwrap();
        let Cmd::Check(a) = cli.cmd else {
            unreachable!()
        };
        assert_eq!(
            a.kinds,
            Some(vec![
                FaultChoice(Some(FaultKind::StuckAtZero)),
                FaultChoice(Some(FaultKind::ActuationDelay))
            ])
        );
        assert_eq!(a.start_step, ValueRange { lo: 10, hi: 30 });
        assert_eq!(
            a.params.ranges().delay_physics_steps,
            Some(ValueRange::fixed(25))
        );
        let default = Cli::try_parse_from(["sim-host", "check"]).unwrap();
        let Cmd::Check(d) = default.cmd else {
            unreachable!()
        };
        assert_eq!(d.start_step, ValueRange { lo: 1, hi: 5 });
        assert!(d.kinds.is_none());
    }
}
