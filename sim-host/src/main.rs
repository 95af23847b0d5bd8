//! `sim-host` command line: record episodes, check the scripted controller, benchmark, render.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;

use sim_host::bench::{bench_task, BenchPolicy};
use sim_host::check::{par_map, run_check, CheckSettings, EnvCache};
use sim_host::cli::{at_least_one, exit_code, EnvArgs, FaultArgs, FaultChoice, ParamArgs};
use sim_host::dataset::{record_episode, write_episodes, EpisodeRecord};
use sim_host::fault::ValueRange;
use sim_host::plot::{load_font, render_comparison, Signals};
use sim_host::scripted::Scripted;
use sim_host::{EnvConfig, EnvPreset, FaultKind, FaultSpec, Task};

/// Rapier simulation of a Panda arm (Door, Lift) with OSC control, torque faults and an
/// external sensor.
#[derive(Parser, Debug)]
#[command(name = "sim-host", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Record scripted episodes (optionally with faults) to a safetensors file.
    Run(RunArgs),
    /// Scripted success rates per task, and per fault kind and joint.
    Check(CheckArgs),
    /// Single-thread throughput: control steps/s and physics steps/s per task.
    Bench(BenchArgs),
    /// Plot a normal and a faulty episode with the same seed (SVG or PNG).
    Render(RenderArgs),
}

#[derive(Args, Debug)]
struct RunArgs {
    /// Task to run.
    #[arg(long, value_enum)]
    task: Task,
    /// Number of episodes.
    #[arg(long, value_parser = at_least_one, default_value_t = 10)]
    episodes: usize,
    /// First seed (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fault kind injected into every episode.
    #[arg(long, value_enum, default_value_t = FaultChoice::NONE)]
    fault: FaultChoice,
    #[command(flatten)]
    fault_args: FaultArgs,
    #[command(flatten)]
    env: EnvArgs,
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

#[derive(Args, Debug)]
struct CheckArgs {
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum PolicyArg {
    Scripted,
    Random,
    Both,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Minimum control steps per task (whole episodes are run).
    #[arg(long, value_parser = at_least_one, default_value_t = 3000)]
    steps: usize,
    /// Action source.
    #[arg(long, value_enum, default_value_t = PolicyArg::Both)]
    policy: PolicyArg,
    /// Environment preset.
    #[arg(long, value_enum, default_value_t = EnvPreset::Paper)]
    preset: EnvPreset,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum SignalArg {
    Joints,
    Exo,
}

#[derive(Args, Debug)]
struct RenderArgs {
    /// Task to run.
    #[arg(long, value_enum, default_value_t = Task::Door)]
    task: Task,
    /// Seed of both episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fault kind of the faulty episode.
    #[arg(long, value_enum, default_value_t = FaultChoice(Some(FaultKind::StuckAtZero)))]
    fault: FaultChoice,
    /// Faulty joints (1-indexed, comma separated).
    #[arg(long, value_delimiter = ',', default_value = "2")]
    joints: Vec<usize>,
    /// First faulty control step.
    #[arg(long, default_value_t = 3)]
    start_step: usize,
    #[command(flatten)]
    params: ParamArgs,
    /// What to plot.
    #[arg(long, value_enum, default_value_t = SignalArg::Joints)]
    signals: SignalArg,
    #[command(flatten)]
    env: EnvArgs,
    /// TrueType font for the labels (default: DejaVu Sans from the system).
    #[arg(long)]
    font: Option<PathBuf>,
    /// Output file, .svg or .png.
    #[arg(long)]
    out: PathBuf,
}

fn threads(arg: Option<usize>) -> usize {
    arg.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
}

fn bar(n: usize, msg: &str) -> ProgressBar {
    let pb = ProgressBar::new(n as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} episodes ({elapsed}, eta {eta})")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(msg.to_string());
    pb
}

/// Consumers of recorded episodes. `run` feeds every sink; a candump writer (through the CAN
/// codec of detector-core) can be added as another sink.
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

fn ensure_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() && !dir.exists() {
            bail!("output directory {} does not exist", dir.display());
        }
    }
    Ok(())
}

fn cmd_run(a: RunArgs) -> Result<()> {
    let task: Task = a.task;
    let cfg = a.env.build(task)?;
    ensure_parent(&a.out)?;
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    a.fault_args.check_fits(cfg.horizon)?;
    // Fault specs are drawn up front from a seeded RNG, so a run is reproducible.
    let jobs: Vec<(u64, Option<FaultSpec>)> = a
        .fault_args
        .specs(a.fault, a.seed, a.episodes)?
        .into_iter()
        .enumerate()
        .map(|(i, f)| (a.seed + i as u64, f))
        .collect();
    let pb = bar(jobs.len(), "run");
    let make = |_t: Task| cfg.clone();
    let records = par_map(
        &jobs,
        threads(a.threads),
        &|| EnvCache::new(&make),
        &|cache: &mut EnvCache<'_>, (seed, fault): &(u64, Option<FaultSpec>)| {
            let env = cache.get(task)?;
            let mut ctl = Scripted::new(task);
            record_episode(env, *seed, fault.clone(), |e| ctl.act(&e.privileged()))
                .map_err(|e| e.to_string())
        },
        &|| pb.inc(1),
    )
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

fn cmd_check(a: CheckArgs) -> Result<()> {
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

fn cmd_bench(a: BenchArgs) -> Result<()> {
    let policies = match a.policy {
        PolicyArg::Scripted => vec![BenchPolicy::Scripted],
        PolicyArg::Random => vec![BenchPolicy::Random],
        PolicyArg::Both => vec![BenchPolicy::Scripted, BenchPolicy::Random],
    };
    let mut rows = Vec::new();
    for p in policies {
        for task in Task::ALL {
            rows.push(bench_task(task, a.steps, p, a.preset).map_err(anyhow::Error::msg)?);
        }
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "threads": 1,
                "profile": if cfg!(debug_assertions) { "debug" } else { "release" },
                "rows": rows,
            }))?
        );
    } else {
        if cfg!(debug_assertions) {
            eprintln!("warning: debug build; use `cargo run --release` for meaningful figures");
        }
        println!("task  policy    episodes  control steps/s  physics steps/s  (wall, with resets)");
        for r in &rows {
            println!(
                "{:5} {:9} {:8}  {:15.0}  {:15.0}  {:.0}",
                r.task,
                format!("{:?}", r.policy).to_lowercase(),
                r.episodes,
                r.control_steps_per_s,
                r.physics_steps_per_s,
                r.wall_control_steps_per_s
            );
        }
    }
    Ok(())
}

fn cmd_render(a: RenderArgs) -> Result<()> {
    let task: Task = a.task;
    let cfg = a.env.build(task)?;
    ensure_parent(&a.out)?;
    let Some(kind) = a.fault.kind() else {
        bail!("render compares against a faulty episode: pick a --fault kind");
    };
    a.params.check_used_by(&[kind])?;
    if a.joints.iter().any(|&v| v == 0 || v > 7) {
        bail!(
            "--joints takes Panda joint numbers 1..7, got {:?}",
            a.joints
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed ^ 0xfa17_5eed);
    let spec = FaultSpec {
        kind,
        joints: a.joints.iter().map(|v| v - 1).collect(),
        start_step: a.start_step,
        params: a.params.ranges().draw(kind, &mut rng),
    };
    spec.validate()
        .map_err(|e| anyhow::anyhow!("invalid fault: {e}"))?;
    load_font(a.font.as_deref()).map_err(anyhow::Error::msg)?;
    let mut env = sim_host::Env::new(cfg).map_err(anyhow::Error::msg)?;
    let mut ctl = Scripted::new(task);
    let normal = record_episode(&mut env, a.seed, None, |e| ctl.act(&e.privileged()))?;
    let mut ctl = Scripted::new(task);
    let faulty = record_episode(&mut env, a.seed, Some(spec.clone()), |e| {
        ctl.act(&e.privileged())
    })?;
    let joints: Vec<String> = spec.joints.iter().map(|j| (j + 1).to_string()).collect();
    let caption = format!(
        "{} seed {}: normal (blue, {}) vs {} on joint {} from step {} (red, {})",
        task.name(),
        a.seed,
        if normal.final_success() {
            "success"
        } else {
            "failure"
        },
        match spec.params {
            sim_host::fault::FaultParams::None => kind.name().to_string(),
            p => format!("{} ({p})", kind.name()),
        },
        joints.join("+"),
        spec.start_step,
        if faulty.final_success() {
            "success"
        } else {
            "failure"
        },
    );
    let progress_name = match task {
        Task::Door => "door hinge angle (rad)",
        Task::Lift => "cube height above rest (m)",
    };
    let signals = match a.signals {
        SignalArg::Joints => Signals::Joints,
        SignalArg::Exo => Signals::Exo,
    };
    render_comparison(&a.out, &caption, &normal, &faulty, progress_name, signals)
        .map_err(anyhow::Error::msg)?;
    eprintln!("{caption}\nwrote {}", a.out.display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run(a) => cmd_run(a),
        Cmd::Check(a) => cmd_check(a),
        Cmd::Bench(a) => cmd_bench(a),
        Cmd::Render(a) => cmd_render(a),
    };
    exit_code(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;
    use sim_host::fault::FaultParams;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    fn run_args(extra: &[&str]) -> Result<RunArgs, clap::Error> {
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
            Cmd::Run(a) => Ok(a),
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
