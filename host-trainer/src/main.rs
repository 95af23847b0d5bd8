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
    /// What a pipeline run folder holds so far, finished or running: the selection, the
    /// finished rounds and the tables over them (reads only).
    Status(cmd::status::StatusArgs),
    /// Severity sweeps over a finished pipeline run: AUC_a against a fault parameter (g, b, d,
    /// c), one line per method, the run's methods refitted on its normal episodes.
    Sweep(cmd::sweep::SweepArgs),
    /// AVRIL alone under variants of its configuration (the paper's open readings).
    Ablation(cmd::ablation::AblationArgs),
    /// Record SAC-driven (or scripted) episodes, optionally faulty, as an episode file and a
    /// candump log: what an end-to-end test of a shipped detector replays.
    Record(cmd::record::RecordArgs),
    /// Export a trained detector as f32 and int8 blobs for the firmware.
    Export(cmd::export::ExportArgs),
    /// Compare f32 and int8 (and other schemes) detectors: AUC_a, reward error, sizes, cost.
    QuantReport(cmd::export::QuantReportArgs),
    /// Re-lay detector blobs of format 3 as this build's format 4, in place (deterministic;
    /// the encoder computes the same bits from either).
    UpgradeBlob(cmd::upgrade::UpgradeArgs),
    /// How much each fault of a collection changes what the detector sees within the 3-step
    /// horizon, against the same episode replayed without it; with a pipeline run, each
    /// method's detection rate by that visibility.
    Visibility(cmd::visibility::VisibilityArgs),
}

/// mimalloc instead of glibc's malloc: candle allocates a fresh buffer for every op's output,
/// and glibc's consolidation of those 10–100 KiB blocks cost ~15 % of an AVRIL training step.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let cli = Cli::parse();
    // candle's CPU matmuls use RAYON_NUM_THREADS threads, and without the variable they look the
    // core count up again (parsing /proc/cpuinfo) on every matmul: 9 % of a pipeline's time. The
    // commands parallelise across whole jobs themselves (`--threads`), and on 2 cores one candle
    // thread was 2.5–7× faster per SAC update than two, so candle runs single-threaded unless
    // the user sets the variable. Set before any thread exists.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let result = match cli.command {
        Command::Sac(c) => cmd::sac::run(c),
        Command::Collect(a) => cmd::collect::run(a),
        Command::Pipeline(a) => cmd::pipeline::run(a),
        Command::Merge(a) => cmd::pipeline::merge(a),
        Command::Status(a) => cmd::status::run(a),
        Command::Sweep(a) => cmd::sweep::run(a),
        Command::Ablation(a) => cmd::ablation::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::QuantReport(a) => cmd::export::run_quant_report(a),
        Command::UpgradeBlob(a) => cmd::upgrade::run(a),
        Command::Visibility(a) => cmd::visibility::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
