//! `host-trainer status`: what a pipeline run folder holds so far, finished or still running
//! ([`host_trainer::experiment::run::run_status`]); reads only, so it can watch a long run.
use std::path::PathBuf;

use clap::Args;
use host_trainer::experiment::run::{run_status, status_markdown, status_report};

/// Arguments of `status`.
#[derive(Args)]
pub struct StatusArgs {
    /// The run folder (`pipeline --run-dir`).
    #[arg(long)]
    run_dir: PathBuf,
    /// Print the finished rounds' AUC_a and 1 % operating-point tables as Markdown instead.
    #[arg(long, conflicts_with = "json")]
    markdown: bool,
    /// Print the whole state as JSON instead (configuration, selection, rounds, summary rows).
    #[arg(long)]
    json: bool,
}

/// Runs `status`.
pub fn run(args: StatusArgs) -> anyhow::Result<()> {
    let status = run_status(&args.run_dir)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&status)?);
    } else if args.markdown {
        print!("{}", status_markdown(&status));
    } else {
        print!("{}", status_report(&status));
    }
    Ok(())
}
