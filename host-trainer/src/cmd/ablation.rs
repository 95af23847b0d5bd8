//! `host-trainer ablation`: AVRIL alone, once per variant of its configuration, on the
//! pipeline's rounds and data ([`host_trainer::experiment::ablation`]).
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use host_trainer::experiment::ablation::{self, AblationEntry, VariantFile};
use host_trainer::experiment::run::prepare_task;
use host_trainer::experiment::Profile;
use rayon::prelude::*;
use sim_host::Task;

/// Arguments of `ablation`.
#[derive(Args)]
pub struct AblationArgs {
    /// The variants (`[[variant]]` tables, e.g. configs/ablation.toml).
    #[arg(long, default_value = "configs/ablation.toml")]
    variants: PathBuf,
    /// Built-in profile the pipeline configuration starts from.
    #[arg(long, value_enum, default_value_t = Profile::Quick)]
    profile: Profile,
    /// TOML file merged over the profile (as for `pipeline`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Episode folder (a pipeline run's `data`; missing or mismatched files are collected).
    #[arg(long)]
    data: PathBuf,
    /// Output folder for ablation.{json,csv,md}.
    #[arg(long)]
    out: PathBuf,
    /// Tasks (default: both).
    #[arg(long, value_enum, num_args = 1..)]
    task: Vec<Task>,
    /// Override the number of rounds.
    #[arg(long, value_parser = super::at_least_one)]
    rounds: Option<usize>,
    /// Only the variants whose names contain one of these strings.
    #[arg(long, num_args = 1..)]
    only: Vec<String>,
    /// Worker threads (default: the profile's).
    #[arg(long, value_parser = super::at_least_one)]
    threads: Option<usize>,
    /// Print the per-round entries as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `ablation`.
pub fn run(args: AblationArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let cfg = super::pipeline::resolve_config(
        args.profile,
        args.config.as_deref(),
        args.rounds,
        args.threads,
    )?;
    cfg.validate()?;
    let text = std::fs::read_to_string(&args.variants)
        .with_context(|| format!("reading {}", args.variants.display()))?;
    let mut file = VariantFile::from_toml_str(&text, &cfg)
        .with_context(|| format!("in {}", args.variants.display()))?;
    if !args.only.is_empty() {
        file.variant
            .retain(|v| args.only.iter().any(|o| v.name.contains(o.as_str())));
        anyhow::ensure!(
            !file.variant.is_empty(),
            "no variant matches --only {:?}",
            args.only
        );
    }
    let tasks: Vec<Task> = if args.task.is_empty() {
        Task::ALL.to_vec()
    } else {
        args.task.clone()
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("{}", args.out.display()))?;
    let data = tasks
        .iter()
        .map(|&t| prepare_task(&cfg, t, &args.data, true).map(|(d, _)| d))
        .collect::<Result<Vec<_>, _>>()?;
    let jobs: Vec<(usize, usize, usize)> = (0..cfg.protocol.rounds)
        .flat_map(|r| {
            let nv = file.variant.len();
            (0..data.len()).flat_map(move |t| (0..nv).map(move |v| (r, t, v)))
        })
        .collect();
    let bar = progress::bar(jobs.len() as u64, "ablation", "trainings", true);
    let pool = host_trainer::collect::thread_pool(cfg.protocol.threads)?;
    let entries: Vec<AblationEntry> = pool.install(|| {
        jobs.par_iter()
            .map(|&(r, t, v)| {
                let e = ablation::run_variant(&cfg, &file.variant[v], &data[t], r)?;
                bar.inc(1);
                Ok(e)
            })
            .collect::<Result<_, host_trainer::experiment::ExperimentError>>()
    })?;
    bar.finish_and_clear();
    let rows = ablation::summarise(&entries, &file.variant);
    let md = ablation::markdown(&rows);
    let record = serde_json::json!({
        "profile": cfg.profile,
        "rounds": cfg.protocol.rounds,
        "protocol": cfg.protocol,
        "variants": file.variant,
        "entries": entries,
        "summary": rows,
        "seconds": start.elapsed().as_secs_f64(),
    });
    let write = |name: &str, text: &str| {
        let p = args.out.join(name);
        sim_host::atomic_file::write_atomic(&p, text)
            .with_context(|| format!("writing {}", p.display()))
    };
    write("ablation.json", &serde_json::to_string_pretty(&record)?)?;
    write("ablation.csv", &ablation::csv(&entries))?;
    write("ablation.md", &md)?;
    println!("{md}");
    println!(
        "{} trainings in {:.0} s; tables in {}",
        entries.len(),
        start.elapsed().as_secs_f64(),
        args.out.display()
    );
    if args.json {
        println!("{}", serde_json::to_string_pretty(&entries)?);
    }
    Ok(())
}
