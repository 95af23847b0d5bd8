//! `sim-host check`: the success rates of the scripted controller and of the shipped SAC
//! policies per task, and per fault kind and joint.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use sim_host::check::{
    check_jobs, driven_check_jobs, run_check, CheckReport, CheckSettings, SacPolicies,
};
use sim_host::cli::{at_least_one, FaultChoice, ParamArgs};
use sim_host::fault::ValueRange;
use sim_host::{EnvPreset, FaultKind};

use super::{ensure_parent, threads};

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
    /// Folder of the SAC policies (`<task>_policy.safetensors`, as host-trainer writes them):
    /// each task with a policy file gets SAC rows on the same episodes; a task without one is
    /// checked scripted only, with a message.
    #[arg(long, value_name = "DIR", default_value = "models")]
    policy_dir: PathBuf,
    /// Scripted controller only: no SAC rows.
    #[arg(long, conflicts_with = "policy_dir")]
    no_sac: bool,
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
    let sac = if a.no_sac {
        None
    } else {
        let p = SacPolicies::load(&a.policy_dir).map_err(anyhow::Error::msg)?;
        if a.json {
            // the text report carries them; JSON on stdout must stay parseable
            for m in &p.missing {
                eprintln!("{m}");
            }
        }
        Some(p)
    };
    let n = driven_check_jobs(&check_jobs(&s), sac.as_ref()).len();
    let pb = progress::bar(n as u64, "check", "episodes", true);
    let report = run_check(&s, sac.as_ref(), &|| pb.inc(1)).map_err(anyhow::Error::msg)?;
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
    print_report(&report, &a.start_step);
    Ok(())
}

/// A success rate in percent, or `-` for a row that was not run.
fn percent(rate: Option<f64>) -> String {
    rate.map_or("-".into(), |r| format!("{:.1}%", 100.0 * r))
}

/// Prints the report as text: fault-free success, protective stops (realistic preset), success
/// per kind (scripted and SAC side by side), per kind and joint.
fn print_report(report: &CheckReport, start_step: &ValueRange<usize>) {
    let s = &report.settings;
    let sac = report.sac.as_ref().filter(|r| !r.policies.is_empty());
    let realistic = s.preset == EnvPreset::Realistic;
    println!(
        "{}, {} threads, {:.1} s{}",
        if sac.is_some() {
            "scripted controller and SAC policies"
        } else {
            "scripted controller"
        },
        s.threads,
        report.elapsed_s,
        if realistic { ", realistic preset" } else { "" }
    );
    let mut sections = vec![("scripted", &report.scripted)];
    if let Some(r) = sac {
        for p in &r.policies {
            println!(
                "  SAC policy of {}: {} (hidden {:?})",
                p.task, p.path, p.hidden
            );
        }
        sections.push(("SAC", &r.rows));
    }
    for m in report.sac.iter().flat_map(|r| &r.missing) {
        println!("  {m}");
    }
    for (name, rows) in &sections {
        println!("{name}, fault-free:");
        for t in &rows.tasks {
            println!(
                "  {:5} {:4}/{:4} success ({:5.1}%), mean final progress {:.3}",
                t.task,
                t.outcome.successes,
                t.outcome.episodes,
                100.0 * t.outcome.success_rate,
                t.outcome.mean_progress
            );
        }
    }
    if realistic {
        // Episodes that ended in a protective stop, and the fastest joint relative to its limit.
        for (name, rows) in &sections {
            println!("{name}, protective stops (episodes), peak joint speed / limit:");
            for t in &rows.tasks {
                println!(
                    "  {:5} {:20} {:4}/{:4}  {:.2}",
                    t.task,
                    "fault-free",
                    t.outcome.protective_stops,
                    t.outcome.episodes,
                    t.outcome.max_speed_ratio
                );
            }
            for k in &rows.kinds {
                println!(
                    "  {:5} {:20} {:4}/{:4}  {:.2}",
                    k.task,
                    k.kind.name(),
                    k.outcome.protective_stops,
                    k.outcome.episodes,
                    k.outcome.max_speed_ratio
                );
            }
        }
    }
    if report.scripted.kinds.is_empty() {
        return;
    }
    println!(
        "single-joint faults (injected at a step in {start_step}), success rate over all joints:"
    );
    if let Some(r) = sac {
        println!(
            "  task  kind                 scripted  fault-free     SAC  fault-free  parameters"
        );
        for k in &report.scripted.kinds {
            let sk = r
                .rows
                .kinds
                .iter()
                .find(|x| x.task == k.task && x.kind == k.kind);
            println!(
                "  {:5} {:20} {:>8}  {:>9}  {:>6}  {:>9}   {}",
                k.task,
                k.kind.name(),
                percent(Some(k.outcome.success_rate)),
                percent(k.fault_free_success_rate),
                percent(sk.map(|x| x.outcome.success_rate)),
                percent(sk.and_then(|x| x.fault_free_success_rate)),
                k.params
            );
        }
    } else {
        println!("  task  kind                  success  fault-free  parameters");
        for k in &report.scripted.kinds {
            println!(
                "  {:5} {:20} {:6.1}%  {:>9}   {}",
                k.task,
                k.kind.name(),
                100.0 * k.outcome.success_rate,
                percent(k.fault_free_success_rate),
                k.params
            );
        }
    }
    for (name, rows) in &sections {
        println!("{name}, per joint (sensor faults: the joint carrying the IMU node):");
        println!("  task  kind                    j1     j2     j3     j4     j5     j6     j7");
        for k in &rows.kinds {
            let row: Vec<String> = (1..=7)
                .map(|jn| {
                    rows.faults
                        .iter()
                        .find(|f| f.task == k.task && f.kind == k.kind && f.joint == jn)
                        .map_or("     -".into(), |f| {
                            format!("{:5.0}%", 100.0 * f.outcome.success_rate)
                        })
                })
                .collect();
            println!("  {:5} {:20} {}", k.task, k.kind.name(), row.join("  "));
        }
    }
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

    #[test]
    fn check_runs_with_sac_rows_from_the_command_line() {
        let dir = std::env::temp_dir().join(format!("check-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("check.json");
        let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        let args = [
            "sim-host",
            "check",
            "--episodes",
            "1",
            "--fault-episodes",
            "1",
            "--horizon",
            "10",
            "--kinds",
            "stuck-at-zero",
            "--threads",
            "2",
            "--policy-dir",
        ];
        let mut argv: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        argv.push(models.display().to_string());
        argv.extend(["--out".to_string(), out.display().to_string()]);
        let Cmd::Check(a) = Cli::try_parse_from(&argv).unwrap().cmd else {
            unreachable!()
        };
        run(a).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(v["sac"]["kinds"].as_array().map(Vec::len), Some(2), "{v}");
        assert_eq!(v["kinds"].as_array().map(Vec::len), Some(2), "{v}");
        let _ = std::fs::remove_dir_all(&dir);
        // --no-sac drops the SAC rows; with --policy-dir it is a contradiction
        let Cmd::Check(a) = Cli::try_parse_from(["sim-host", "check", "--no-sac"])
            .unwrap()
            .cmd
        else {
            unreachable!()
        };
        assert!(a.no_sac);
        assert!(
            Cli::try_parse_from(["sim-host", "check", "--no-sac", "--policy-dir", "m"]).is_err()
        );
    }
}
