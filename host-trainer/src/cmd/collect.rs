//! `host-trainer collect`: the paper's datasets (issue 4, item 5). See [`host_trainer::collect`].
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use host_trainer::collect::{
    collect_task, default_threads, resolve_controller, write_task, CollectConfig, ControllerKind,
};
use sim_host::Task;

/// Episodes per set of the quick profile.
pub const QUICK_EPISODES: usize = 100;

/// Arguments of `collect`.
#[derive(Args)]
pub struct CollectArgs {
    /// Task(s) to collect; repeat or give both (default: both).
    #[arg(long, value_enum, num_args = 1..)]
    task: Vec<Task>,
    /// Episodes per set: normal (successful only) and each fault kind (the paper: 1000).
    #[arg(long, value_parser = super::at_least_one)]
    episodes: Option<usize>,
    /// Quick profile: 100 episodes per set unless --episodes is given.
    #[arg(long)]
    quick: bool,
    /// Controller (default: sac if models/<task>_policy.safetensors exists, else scripted).
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    /// Folder of the shipped policies.
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Collection seed (episode seeds and fault draws derive from it; see the docs).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Control steps per episode (default: sim-host's, 100).
    #[arg(long)]
    horizon: Option<usize>,
    /// sim-host's environment preset: `realistic` enforces the Panda's joint velocity limits
    /// with a protective stop.
    #[arg(long, value_enum, default_value_t = sim_host::EnvPreset::Paper)]
    env_preset: sim_host::EnvPreset,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = super::at_least_one)]
    threads: Option<usize>,
    /// Output folder (created); files `<task>_<set>.safetensors` and `collect.json`.
    #[arg(long, default_value = "data/episodes")]
    out: PathBuf,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `collect`.
pub fn run(args: CollectArgs) -> anyhow::Result<()> {
    let episodes = args
        .episodes
        .unwrap_or(if args.quick { QUICK_EPISODES } else { 1000 });
    if episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    if args.threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    let tasks: Vec<Task> = if args.task.is_empty() {
        Task::ALL.to_vec()
    } else {
        args.task.clone()
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut summaries = Vec::new();
    for task in tasks {
        let cfg = CollectConfig {
            controller: resolve_controller(args.controller, task, &args.models),
            models_dir: args.models.clone(),
            seed: args.seed,
            threads: args.threads.unwrap_or_else(default_threads),
            horizon: args.horizon,
            env_preset: args.env_preset,
            ..CollectConfig::new(task, episodes)
        };
        eprintln!(
            "collect {}: {episodes} episodes per set, controller {:?}, seed {}",
            task.name(),
            cfg.controller,
            cfg.seed
        );
        let data = collect_task(&cfg)?;
        let summary = write_task(&cfg, &data, &args.out)?;
        for s in &summary.sets {
            eprintln!(
                "  {:<18} {} kept, {} attempts, {} failed, {:.1} episodes/s -> {}",
                s.set, s.episodes, s.attempts, s.failures, s.episodes_per_s, s.file
            );
        }
        summaries.push(summary);
    }
    let json = serde_json::to_string_pretty(&summaries)?;
    let manifest = args.out.join("collect.json");
    sim_host::atomic_file::write_atomic(&manifest, &json)
        .with_context(|| format!("writing {}", manifest.display()))?;
    if args.json {
        println!("{json}");
    }
    Ok(())
}
