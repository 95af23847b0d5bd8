//! `host-trainer sweep`: severity sweeps over a finished pipeline run (AUC_a against a fault
//! parameter per method; [`host_trainer::experiment::sweep`] has the protocol and the files).
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use host_trainer::experiment::sweep::{report, run_sweep, SweepConfig, SweepRequest};

/// Arguments of `sweep`.
#[derive(Args)]
pub struct SweepArgs {
    /// The sweep's TOML: the swept parameters and their values (e.g.
    /// configs/sweep-fault-library.toml).
    #[arg(long)]
    config: PathBuf,
    /// A finished `pipeline` run folder (its results.json, selection records and normal
    /// episodes are read; sweep.csv, sweep.json, sweep.txt and sweep_<kind>.svg/png are
    /// written into it).
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's episode folder, if it was given `--data` (default: <run-dir>/data).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Where the sweep's faulty episodes are written and reused from (default:
    /// <run-dir>/sweep_data).
    #[arg(long)]
    sweep_data: Option<PathBuf>,
    /// Worker threads (default: the run's).
    #[arg(long, value_parser = super::at_least_one)]
    threads: Option<usize>,
    /// Also print the rows as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `sweep`.
pub fn run(args: SweepArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("reading {}", args.config.display()))?;
    let sweep =
        SweepConfig::from_toml(&text).with_context(|| format!("in {}", args.config.display()))?;
    let outcome = run_sweep(
        &sweep,
        &SweepRequest {
            run_dir: &args.run_dir,
            data_dir: args.data.as_deref(),
            sweep_data_dir: args.sweep_data.as_deref(),
            threads: args.threads,
            progress: true,
        },
    )?;
    println!("{}", report(&outcome));
    println!(
        "wall time {:.0} s; sweep.csv and the figures in {}",
        start.elapsed().as_secs_f64(),
        args.run_dir.display()
    );
    for f in outcome.figures.iter().filter(|f| f.starts_with("error")) {
        eprintln!("warning: figure not drawn: {f}");
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcome.rows)?);
    }
    Ok(())
}
