//! `sim-host` command line: record episodes, check the scripted controller, benchmark, render.
//!
//! Each subcommand lives in its own module under `src/cmd/`.

use clap::{Parser, Subcommand};

use sim_host::cli::exit_code;

mod cmd;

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
    Run(cmd::run::RunArgs),
    /// Scripted success rates per task, and per fault kind and joint.
    Check(cmd::check::CheckArgs),
    /// Single-thread throughput: control steps/s and physics steps/s per task.
    Bench(cmd::bench::BenchArgs),
    /// Plot a normal and a faulty episode with the same seed (SVG or PNG).
    Render(cmd::render::RenderArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run(a) => cmd::run::run(a),
        Cmd::Check(a) => cmd::check::run(a),
        Cmd::Bench(a) => cmd::bench::run(a),
        Cmd::Render(a) => cmd::render::run(a),
    };
    exit_code(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
