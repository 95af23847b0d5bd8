//! `sim-host bench`: single-thread throughput, control and physics steps per second per task.

use anyhow::Result;
use clap::{Args, ValueEnum};

use sim_host::bench::{bench_task, BenchPolicy};
use sim_host::cli::at_least_one;
use sim_host::{EnvPreset, Task};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum PolicyArg {
    Scripted,
    Random,
    Both,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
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

/// Runs `sim-host bench`.
pub fn run(a: BenchArgs) -> Result<()> {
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
