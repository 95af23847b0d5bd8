//! `host-trainer pipeline`: collect, train AVRIL and both baselines, evaluate, write a run
//! folder (layout: [`host_trainer::experiment::run`]), print the summary table.
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use clap::Args;
use host_trainer::collect::{ControllerKind, SensorProfile};
use host_trainer::experiment::run::{run_pipeline, RunRequest};
use host_trainer::experiment::{PipelineConfig, Profile};
use host_trainer::method::StateKind;
use sim_host::Task;

/// Arguments of `pipeline`.
#[derive(Args)]
pub struct PipelineArgs {
    /// Built-in profile the configuration starts from.
    #[arg(long, value_enum, default_value_t = Profile::Quick)]
    profile: Profile,
    /// TOML file merged over the profile (e.g. configs/pipeline.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run folder (default: runs/<profile>-<unix time>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Read and write the episode files here instead of <run-dir>/data (files that match the
    /// configuration are reused).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Tasks (default: both).
    #[arg(long, value_enum, num_args = 1..)]
    task: Vec<Task>,
    /// Override the number of rounds.
    #[arg(long, value_parser = super::at_least_one)]
    rounds: Option<usize>,
    /// Evaluate rounds `first-round .. first-round + rounds` only (one slice of the protocol;
    /// `host-trainer merge` joins slices).
    #[arg(long)]
    first_round: Option<usize>,
    /// Override the controller (default: sac when models/<task>_policy.safetensors exists).
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    /// Override the worker threads.
    #[arg(long, value_parser = super::at_least_one)]
    threads: Option<usize>,
    /// The exogenous sensor for training and evaluation alike (default: the config's, clean).
    #[arg(long, value_enum)]
    sensor: Option<SensorProfile>,
    /// sim-host's environment preset (default: the config's, paper): `realistic` enforces the
    /// Panda's joint velocity limits with a protective stop.
    #[arg(long, value_enum)]
    env_preset: Option<sim_host::EnvPreset>,
    /// Fault kinds to collect and evaluate, one faulty set each (default: the config's, the
    /// paper's two); `sim-host run --help` lists the library.
    #[arg(long, num_args = 1.., value_delimiter = ',', value_parser = sim_host::cli::FaultKindParser)]
    faults: Vec<sim_host::FaultKind>,
    /// Set the input of AVRIL and every per-step baseline (k-NN, Mahalanobis, both OC-SVMs):
    /// the observation, or the Markov state (o_t, o_t − o_{t−1}).
    #[arg(long, value_enum)]
    state: Option<StateKind>,
    /// Continue an interrupted run in `--run-dir`: rounds it finished (`rounds/round<r>.json`)
    /// and selection units it finished (`rounds/selection/`) are reloaded, the rest computed;
    /// the results equal an uninterrupted run's. The configuration must be the same.
    #[arg(long, requires = "run_dir")]
    resume: bool,
    /// Run the selection stage only (normal episodes, no faulty episode scored), write
    /// `selection.csv` and `rounds/selection.json`, print the choices and stop; `--resume` in
    /// the same folder later evaluates with this selection (with `--select-only`, it continues
    /// an interrupted selection).
    #[arg(long, conflicts_with_all = ["first_round"])]
    select_only: bool,
    /// Also print the results as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Print the resolved configuration as TOML and exit.
    #[arg(long)]
    print_config: bool,
}

/// The profile, merged with `config` (a TOML file) and the command line's overrides.
pub fn resolve_config(
    profile: Profile,
    config: Option<&Path>,
    rounds: Option<usize>,
    threads: Option<usize>,
) -> anyhow::Result<PipelineConfig> {
    let base = PipelineConfig::profile(profile);
    let mut cfg = match config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            PipelineConfig::merge_toml(&base, &text)
                .with_context(|| format!("in {}", p.display()))?
        }
        None => base,
    };
    if let Some(r) = rounds {
        cfg.protocol.rounds = r;
    }
    if let Some(t) = threads {
        cfg.protocol.threads = t;
    }
    Ok(cfg)
}

/// Runs `pipeline`.
pub fn run(args: PipelineArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut cfg = resolve_config(
        args.profile,
        args.config.as_deref(),
        args.rounds,
        args.threads,
    )?;
    if let Some(f) = args.first_round {
        cfg.protocol.first_round = f;
    }
    if args.controller.is_some() {
        cfg.collect.controller = args.controller;
    }
    if let Some(s) = args.sensor {
        cfg.collect.sensor = s;
    }
    if let Some(p) = args.env_preset {
        cfg.collect.env_preset = p;
    }
    if let Some(s) = args.state {
        cfg.set_state(s);
    }
    if !args.faults.is_empty() {
        cfg.collect.faults = args.faults.clone();
    }
    cfg.validate()?;
    if args.print_config {
        print!("{}", cfg.to_toml_string());
        return Ok(());
    }
    let tasks: Vec<Task> = if args.task.is_empty() {
        Task::ALL.to_vec()
    } else {
        args.task.clone()
    };
    let run_dir = args.run_dir.unwrap_or_else(|| {
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from(format!(
            "runs/{}-{secs}",
            if cfg.profile == Profile::Quick {
                "quick"
            } else {
                "paper"
            }
        ))
    });
    eprintln!(
        "pipeline: profile {:?}, {} rounds, {} episodes per set, run folder {}",
        cfg.profile,
        cfg.protocol.rounds,
        cfg.collect.episodes,
        run_dir.display()
    );
    let req = RunRequest {
        tasks: &tasks,
        run_dir: &run_dir,
        data_dir: args.data.as_deref(),
        progress: true,
        resume: args.resume,
    };
    if args.select_only {
        let selection = host_trainer::experiment::run::select_pipeline(&cfg, &req)?;
        println!(
            "{}",
            host_trainer::experiment::run::selection_report(&selection)
        );
        println!(
            "wall time {:.0} s; selection in {}",
            start.elapsed().as_secs_f64(),
            run_dir.join("selection.csv").display()
        );
        if args.json {
            println!("{}", serde_json::to_string_pretty(&selection)?);
        }
        return Ok(());
    }
    let outcome = run_pipeline(&cfg, &req)?;
    let text = host_trainer::experiment::run::report(&outcome);
    println!("{text}");
    println!(
        "wall time {:.0} s; results in {}",
        start.elapsed().as_secs_f64(),
        run_dir.display()
    );
    for f in outcome.figures.iter().filter(|f| f.starts_with("error")) {
        eprintln!("warning: figure not drawn: {f}");
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcome.summary)?);
    }
    Ok(())
}

/// Arguments of `merge`.
#[derive(Args)]
pub struct MergeArgs {
    /// Run folders that are slices of one protocol (`pipeline --first-round K --rounds N`).
    #[arg(required = true, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// The merged run folder.
    #[arg(long)]
    out: PathBuf,
    /// Also print the summary rows as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `merge`.
pub fn merge(args: MergeArgs) -> anyhow::Result<()> {
    let o = host_trainer::experiment::run::merge_runs(&args.runs, &args.out)?;
    println!("{}", host_trainer::experiment::run::report(&o));
    println!(
        "{} rounds from {} runs; results in {}",
        o.config.protocol.rounds,
        args.runs.len(),
        args.out.display()
    );
    if args.json {
        println!("{}", serde_json::to_string_pretty(&o.summary)?);
    }
    Ok(())
}
