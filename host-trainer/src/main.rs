//! `host-trainer`: train, collect, evaluate and export the AVRIL fault detector.
//!
//! Each subcommand lives in its own module under `src/cmd/`.
use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(
    name = "host-trainer",
    version,
    about = "Train, collect, evaluate and export the AVRIL fault detector"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Soft Actor-Critic controller: train, evaluate, the pendulum proof.
    #[command(subcommand)]
    Sac(cmd::sac::SacCommand),
    /// Collect normal and faulty episodes with a controller (the paper's protocol).
    Collect(cmd::collect::CollectArgs),
    /// The whole experiment: collect, train AVRIL and the baselines, evaluate, write a run folder.
    Pipeline(cmd::pipeline::PipelineArgs),
    /// Join pipeline runs that are slices of one protocol into one run folder.
    Merge(cmd::pipeline::MergeArgs),
    /// AVRIL alone under variants of its configuration (the paper's open readings).
    Ablation(cmd::ablation::AblationArgs),
    /// Export a trained detector as f32 and int8 blobs for the firmware.
    Export(cmd::export::ExportArgs),
    /// Compare f32 and int8 (and other schemes) detectors: AUC_a, reward error, sizes, cost.
    QuantReport(cmd::export::QuantReportArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sac(c) => cmd::sac::run(c),
        Command::Collect(a) => cmd::collect::run(a),
        Command::Pipeline(a) => cmd::pipeline::run(a),
        Command::Merge(a) => cmd::pipeline::merge(a),
        Command::Ablation(a) => cmd::ablation::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::QuantReport(a) => cmd::export::run_quant_report(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
