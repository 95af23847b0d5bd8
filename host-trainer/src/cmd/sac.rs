//! `host-trainer sac …`: the pendulum proof, training on Door/Lift, and evaluation of a policy.
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use host_trainer::sac::env::{env_config, parse_task, scripted_demos};
use host_trainer::sac::train::{DEMO_SEED_BASE, FRESH_EVAL_SEED_BASE};
use host_trainer::sac::{self, PendulumEnv, Sac, SacConfig, SimEnv, TrainOptions};

/// `sac` subcommands.
#[derive(Subcommand)]
pub enum SacCommand {
    /// Train a policy for Door or Lift (resumable).
    Train(TrainArgs),
    /// Evaluate a policy deterministically on fresh seeds.
    Eval(EvalArgs),
    /// Gradient updates per second for a network size (random replay data).
    Bench(BenchArgs),
    /// The known-problem check: SAC on Pendulum-v1 dynamics (mean return ≥ −200 within 20k steps).
    Pendulum(PendulumArgs),
}

/// `sac train`.
#[derive(Args)]
pub struct TrainArgs {
    /// `door` or `lift`.
    #[arg(long)]
    pub task: String,
    /// SAC config (TOML); default `configs/sac-<task>.toml` if it exists, else the
    /// CleanRL/SB3 defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run folder (checkpoint, curve.svg, policies); default `runs/sac-<task>-seed<seed>`.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in `--run-dir` from its checkpoint (its saved config is used).
    #[arg(long)]
    pub resume: bool,
    /// Override `total_steps` (e.g. to extend a resumed run).
    #[arg(long, value_parser = super::at_least_one)]
    pub total_steps: Option<usize>,
    /// Override the seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop this session after this many minutes (checkpointing first; resume later).
    #[arg(long, value_parser = super::positive_f64)]
    pub max_minutes: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `sac eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// `door` or `lift` (must match the policy's task).
    #[arg(long)]
    pub task: String,
    /// Policy file written by `sac train`.
    #[arg(long)]
    pub policy: PathBuf,
    /// Episodes.
    #[arg(long, value_parser = super::at_least_one, default_value_t = 100)]
    pub episodes: usize,
    /// First episode seed (default: the fresh-seed range, never used in training).
    #[arg(long, default_value_t = FRESH_EVAL_SEED_BASE)]
    pub seed_base: u64,
    /// Episode length (default: the policy's training horizon).
    #[arg(long, value_parser = super::at_least_one)]
    pub horizon: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the JSON to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `sac bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Hidden widths, comma-separated.
    #[arg(long, default_value = "256,256", value_delimiter = ',')]
    pub hidden: Vec<usize>,
    /// Observation dimension (47 = Door).
    #[arg(long, value_parser = super::at_least_one, default_value_t = 47)]
    pub obs_dim: usize,
    /// Action dimension.
    #[arg(long, value_parser = super::at_least_one, default_value_t = 7)]
    pub act_dim: usize,
    /// Batch size.
    #[arg(long, value_parser = super::at_least_one, default_value_t = 256)]
    pub batch_size: usize,
    /// Updates to time (after 10 warm-up updates).
    #[arg(long, value_parser = super::at_least_one, default_value_t = 200)]
    pub updates: usize,
}

/// `sac pendulum`.
#[derive(Args)]
pub struct PendulumArgs {
    /// SAC config (TOML); default: the SAC defaults with 20k steps and evaluation every 2k.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Environment steps.
    #[arg(long, value_parser = super::at_least_one, default_value_t = 20_000)]
    pub steps: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Final deterministic evaluation episodes.
    #[arg(long, value_parser = super::at_least_one, default_value_t = 20)]
    pub eval_episodes: usize,
    /// Run folder for the curve and checkpoint (optional).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs a `sac` subcommand.
pub fn run(cmd: SacCommand) -> Result<()> {
    match cmd {
        SacCommand::Train(a) => train(a),
        SacCommand::Eval(a) => eval(a),
        SacCommand::Pendulum(a) => pendulum(a),
        SacCommand::Bench(a) => bench(a),
    }
}

fn bench(a: BenchArgs) -> Result<()> {
    use rand::{Rng, SeedableRng};
    let cfg = SacConfig {
        hidden: a.hidden.clone(),
        batch_size: a.batch_size,
        ..SacConfig::default()
    };
    cfg.validate()?;
    let mut agent = Sac::new(&cfg, a.obs_dim, a.act_dim)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut buf = sac::ReplayBuffer::new(4096, a.obs_dim, a.act_dim);
    for _ in 0..4096 {
        let o: Vec<f32> = (0..a.obs_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let act: Vec<f32> = (0..a.act_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        buf.push(&o, &act, rng.random_range(0.0..1.0), &o, false);
    }
    let mut batch = || {
        let mut b = sac::buffer::Batch::default();
        buf.sample_into(a.batch_size, &mut rng, false, &mut b);
        b
    };
    for _ in 0..10 {
        agent.update(&batch())?;
    }
    let t0 = Instant::now();
    for _ in 0..a.updates {
        agent.update(&batch())?;
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({
            "hidden": a.hidden, "obs_dim": a.obs_dim, "act_dim": a.act_dim, "batch_size": a.batch_size,
            "updates": a.updates, "seconds": dt, "updates_per_s": a.updates as f64 / dt,
            "ms_per_update": 1000.0 * dt / a.updates as f64,
        })
    );
    Ok(())
}

fn load_config(path: Option<&PathBuf>) -> Result<SacConfig> {
    match path {
        Some(p) => Ok(SacConfig::from_file(p)?),
        None => Ok(SacConfig::default()),
    }
}

/// The pendulum run behind `sac pendulum` and the ignored test.
pub fn pendulum_config(steps: usize, seed: u64) -> SacConfig {
    SacConfig {
        seed,
        total_steps: steps,
        eval_every: 2000,
        eval_episodes: 5,
        checkpoint_every: 5000,
        ..SacConfig::default()
    }
}

fn pendulum(a: PendulumArgs) -> Result<()> {
    let mut cfg = match &a.config {
        Some(p) => SacConfig::from_file(p)?,
        None => pendulum_config(a.steps, a.seed),
    };
    cfg.total_steps = a.steps;
    cfg.seed = a.seed;
    let t0 = Instant::now();
    let opts = TrainOptions {
        run_dir: a.run_dir.clone(),
        resume: false,
        progress: !a.json,
        policy_meta: HashMap::from([("task".to_string(), "pendulum".to_string())]),
        max_seconds: None,
    };
    let (agent, report) = sac::train(
        &cfg,
        &mut PendulumEnv::default(),
        &mut PendulumEnv::default(),
        None,
        &opts,
    )?;
    let ev = sac::evaluate(
        &agent,
        &mut PendulumEnv::default(),
        a.eval_episodes,
        FRESH_EVAL_SEED_BASE,
    )?;
    let out = serde_json::json!({
        "task": "pendulum",
        "steps": report.steps,
        "seed": cfg.seed,
        "final_eval": ev,
        "passed": ev.mean_return >= -200.0,
        "train": report,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "config": cfg,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "pendulum: {} steps in {:.0} s, deterministic mean return {:.1} ± {:.1} over {} fresh episodes ({})",
            report.steps,
            t0.elapsed().as_secs_f64(),
            ev.mean_return,
            ev.std_return,
            ev.episodes,
            if ev.mean_return >= -200.0 { "≥ −200: pass" } else { "< −200: FAIL" }
        );
    }
    Ok(())
}

fn train(a: TrainArgs) -> Result<()> {
    let task = parse_task(&a.task)?;
    let config = a.config.clone().or_else(|| {
        let p = PathBuf::from(format!("configs/sac-{}.toml", task.name()));
        p.exists().then(|| {
            eprintln!("config: {}", p.display());
            p
        })
    });
    let mut cfg = load_config(config.as_ref())?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    let run_dir = a
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/sac-{}-seed{}", task.name(), cfg.seed)));
    if a.resume {
        let saved = run_dir.join("config.toml");
        cfg = SacConfig::from_file(&saved)
            .with_context(|| format!("--resume needs the run's {}", saved.display()))?;
    }
    if let Some(n) = a.total_steps {
        cfg.total_steps = n;
    }
    cfg.validate()?;
    let env_cfg = env_config(task, cfg.horizon);
    let mut env = SimEnv::new(env_cfg.clone())?;
    let mut eval_env = SimEnv::new(env_cfg.clone())?;
    let demos = if cfg.demo_episodes > 0 {
        let t0 = Instant::now();
        let (buf, kept) = scripted_demos(&env_cfg, cfg.demo_episodes, DEMO_SEED_BASE)?;
        eprintln!(
            "scripted demonstrations: {kept}/{} successful episodes, {} transitions, {:.1} s",
            cfg.demo_episodes,
            buf.len,
            t0.elapsed().as_secs_f64()
        );
        Some(buf)
    } else {
        None
    };
    let meta = HashMap::from([
        ("task".to_string(), task.name().to_string()),
        ("horizon".to_string(), env_cfg.horizon.to_string()),
        ("env_config".to_string(), serde_json::to_string(&env_cfg)?),
    ]);
    let opts = TrainOptions {
        run_dir: Some(run_dir.clone()),
        resume: a.resume,
        progress: !a.no_progress,
        policy_meta: meta,
        max_seconds: a.max_minutes.map(|m| m * 60.0),
    };
    let (_, report) = sac::train(&cfg, &mut env, &mut eval_env, demos, &opts)?;
    sim_host::atomic_file::write_atomic(
        run_dir.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}: {} steps, {} updates, {:.0} s; env {:.0} steps/s, {:.1} updates/s, {:.1} steps/s overall; best eval {:?}; run folder {}{}",
            report.task,
            report.steps,
            report.updates,
            report.wall_seconds,
            report.env_steps_per_s,
            report.updates_per_s,
            report.wall_steps_per_s,
            report.best_eval,
            run_dir.display(),
            if report.finished { "" } else { " (stopped early: continue with --resume)" }
        );
    }
    Ok(())
}

fn eval(a: EvalArgs) -> Result<()> {
    let task = parse_task(&a.task)?;
    let (agent, meta) = Sac::load_policy(&a.policy)?;
    if let Some(t) = meta.get("task") {
        if t != task.name() {
            bail!(
                "{} is a policy for {t}, not {}",
                a.policy.display(),
                task.name()
            );
        }
    }
    let horizon = match a.horizon {
        Some(h) => Some(h),
        None => meta
            .get("horizon")
            .map(|h| h.parse::<usize>())
            .transpose()
            .context("policy metadata 'horizon'")?,
    };
    let mut env = SimEnv::new(env_config(task, horizon))?;
    use host_trainer::sac::SacEnv;
    if env.obs_dim() != agent.obs_dim {
        bail!(
            "{} expects {} observations, {} has {}",
            a.policy.display(),
            agent.obs_dim,
            task.name(),
            env.obs_dim()
        );
    }
    let ev = sac::evaluate(&agent, &mut env, a.episodes, a.seed_base)?;
    let out = serde_json::json!({
        "task": task.name(),
        "policy": a.policy.display().to_string(),
        "episodes": ev.episodes,
        "seed_base": ev.seed_base,
        "horizon": env.env.config().horizon,
        "success_rate": ev.success_rate,
        "mean_return": ev.mean_return,
        "std_return": ev.std_return,
        "seconds": ev.seconds,
        "training_step": meta.get("step"),
        "training_seed": meta.get("seed"),
    });
    if let Some(p) = &a.out {
        sim_host::atomic_file::write_atomic(p, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{}: success {:.1}% over {} episodes (seeds {}..), mean return {:.2}",
            task.name(),
            100.0 * ev.success_rate.unwrap_or(0.0),
            ev.episodes,
            ev.seed_base,
            ev.mean_return
        );
    }
    Ok(())
}
