//! The SAC training loop: exploration, replay (with optional demonstrations), updates,
//! deterministic evaluation, progress bar, learning curve, checkpoint and resume.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::agent::{Sac, UpdateStats};
use super::buffer::{Batch, ReplayBuffer};
use super::checkpoint::{checkpoint_path, load_checkpoint, parse_pos, save_checkpoint};
use super::config::SacConfig;
pub use super::curve::plot_curve;
use super::env::SacEnv;
use crate::stats;

/// First seed of the fixed evaluation episodes run during training.
pub const TRAIN_EVAL_SEED_BASE: u64 = 2_000_000_000;
/// First seed of `sac eval` (never used for training, demonstrations or in-training evaluation).
pub const FRESH_EVAL_SEED_BASE: u64 = 3_000_000_000;
/// First seed of the scripted demonstrations.
pub const DEMO_SEED_BASE: u64 = 1_000_000_000;

/// Seed of training episode `ep` (disjoint from the evaluation and demonstration seeds for
/// `seed ≥ 1`).
pub fn train_seed(seed: u64, ep: u64) -> u64 {
    (seed << 32).wrapping_add(ep)
}

/// One training episode of the learning curve.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Environment steps at the episode's end.
    pub step: usize,
    /// Undiscounted return.
    pub ret: f32,
    /// Success at the last step (sim-host tasks).
    pub success: Option<bool>,
}

/// One deterministic evaluation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalRow {
    /// Environment steps when it ran.
    pub step: usize,
    /// Mean return.
    pub mean_return: f32,
    /// Success rate (sim-host tasks).
    pub success_rate: Option<f32>,
}

/// Everything of a run besides tensors (stored as JSON in the checkpoint's metadata).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TrainState {
    /// Environment steps done.
    pub step: usize,
    /// Training episodes finished.
    pub episodes: u64,
    /// Learning curve.
    pub curve: Vec<EpisodeRow>,
    /// Evaluations.
    pub evals: Vec<EvalRow>,
    /// Best evaluation so far (success rate, then mean return).
    pub best: Option<EvalRow>,
    /// Word position of the exploration RNG.
    pub explore_rng_pos: String,
    /// Word position of the replay-sampling RNG.
    pub sample_rng_pos: String,
    /// Seconds spent in `env.step` (this and earlier sessions).
    pub env_seconds: f64,
    /// Seconds spent in gradient updates.
    pub update_seconds: f64,
    /// Wall seconds of training (all sessions).
    pub wall_seconds: f64,
    /// Demonstration episodes kept.
    pub demo_kept: usize,
}

/// Result of [`evaluate`].
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Episodes.
    pub episodes: usize,
    /// First seed (episode i uses `seed_base + i`).
    pub seed_base: u64,
    /// Mean return.
    pub mean_return: f32,
    /// Standard deviation of the return.
    pub std_return: f32,
    /// Success rate, where the task defines success (last step of the episode).
    pub success_rate: Option<f32>,
    /// Returns per episode.
    pub returns: Vec<f32>,
    /// Wall seconds.
    pub seconds: f64,
}

/// Deterministic (tanh μ) evaluation on seeds `seed_base..seed_base + episodes`.
pub fn evaluate(
    sac: &Sac,
    env: &mut dyn SacEnv,
    episodes: usize,
    seed_base: u64,
) -> Result<EvalReport> {
    let t0 = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut returns, mut succ, mut has_succ) = (Vec::new(), 0usize, false);
    for i in 0..episodes {
        let mut obs = env.reset(seed_base + i as u64);
        let mut ret = 0.0f32;
        loop {
            let a = sac.act(&obs, true, &mut rng)?;
            let s = env.step(&a);
            ret += s.reward;
            obs = s.obs;
            if s.done || s.terminal {
                if let Some(ok) = s.success {
                    has_succ = true;
                    succ += ok as usize;
                }
                break;
            }
        }
        returns.push(ret);
    }
    let n = returns.len().max(1) as f32;
    Ok(EvalReport {
        episodes,
        seed_base,
        mean_return: stats::mean(&returns),
        std_return: stats::population_std(&returns),
        success_rate: has_succ.then(|| succ as f32 / n),
        returns,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Options of [`train`] besides the config.
pub struct TrainOptions {
    /// Run folder (checkpoint, config, curve, policies); `None` keeps nothing on disk.
    pub run_dir: Option<PathBuf>,
    /// Continue from `run_dir/checkpoint.safetensors`.
    pub resume: bool,
    /// Draw a progress bar (stderr).
    pub progress: bool,
    /// Metadata added to the saved policies (task, env config…).
    pub policy_meta: HashMap<String, String>,
    /// Stop after this many wall seconds in this session (checkpointing first); `None` = no limit.
    pub max_seconds: Option<f64>,
}

/// Summary of a finished (or stopped) training session.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// Task.
    pub task: String,
    /// Master seed.
    pub seed: u64,
    /// Environment steps done.
    pub steps: usize,
    /// Gradient updates done.
    pub updates: u64,
    /// Training episodes.
    pub episodes: u64,
    /// Last evaluation.
    pub last_eval: Option<EvalRow>,
    /// Best evaluation.
    pub best_eval: Option<EvalRow>,
    /// Env steps per second of `env.step` time.
    pub env_steps_per_s: f64,
    /// Gradient updates per second of update time.
    pub updates_per_s: f64,
    /// Environment steps per wall second (everything included).
    pub wall_steps_per_s: f64,
    /// Wall seconds of training (all sessions).
    pub wall_seconds: f64,
    /// Demonstration episodes kept.
    pub demo_kept: usize,
    /// Whether `total_steps` was reached.
    pub finished: bool,
}

fn better(a: &EvalRow, b: Option<&EvalRow>) -> bool {
    match b {
        None => true,
        Some(b) => {
            let (sa, sb) = (a.success_rate.unwrap_or(0.0), b.success_rate.unwrap_or(0.0));
            sa > sb || (sa == sb && a.mean_return > b.mean_return)
        }
    }
}

fn sample_batch(
    cfg: &SacConfig,
    buf: &ReplayBuffer,
    demos: Option<&ReplayBuffer>,
    rng: &mut ChaCha8Rng,
) -> Batch {
    let mut b = Batch::default();
    let n_demo = match demos {
        Some(d) if d.len > 0 => {
            if buf.len == 0 {
                cfg.batch_size
            } else {
                (cfg.batch_size as f32 * cfg.demo_ratio).round() as usize
            }
        }
        _ => 0,
    };
    if let Some(d) = demos {
        d.sample_into(n_demo, rng, true, &mut b);
    }
    buf.sample_into(cfg.batch_size - n_demo, rng, false, &mut b);
    b
}

/// Trains `cfg.total_steps` environment steps on `env` (evaluating on `eval_env`), seeding the
/// replay with `demos` if given. Resumable from `opts.run_dir`.
pub fn train(
    cfg: &SacConfig,
    env: &mut dyn SacEnv,
    eval_env: &mut dyn SacEnv,
    demos: Option<ReplayBuffer>,
    opts: &TrainOptions,
) -> Result<(Sac, TrainReport)> {
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let mut sac = Sac::new(cfg, od, ad)?;
    let mut buf = ReplayBuffer::new(cfg.buffer_size, od, ad);
    let mut explore = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5ac0_0003);
    let mut sampler = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5ac0_0004);
    let demos = demos.filter(|d| d.len > 0);
    let mut st = TrainState {
        demo_kept: demos.as_ref().map_or(0, |d| d.len),
        ..Default::default()
    };
    if let Some(dir) = &opts.run_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        if opts.resume {
            if !checkpoint_path(dir).exists() {
                bail!(
                    "--resume: no checkpoint at {}",
                    checkpoint_path(dir).display()
                );
            }
            st = load_checkpoint(dir, &mut sac, &mut buf)?;
            explore.set_word_pos(parse_pos(&st.explore_rng_pos));
            sampler.set_word_pos(parse_pos(&st.sample_rng_pos));
            eprintln!(
                "resumed at step {} ({} updates, {} episodes)",
                st.step, sac.updates, st.episodes
            );
        } else if checkpoint_path(dir).exists() {
            bail!(
                "{} already holds a checkpoint: pass --resume to continue it or choose another --run-dir",
                dir.display()
            );
        }
        sim_host::atomic_file::write_atomic(dir.join("config.toml"), cfg.to_toml_string())?;
    }
    // Behaviour-cloning pre-training on the demonstrations (fresh runs only).
    if st.step == 0 && cfg.bc_pretrain_steps > 0 {
        if let Some(d) = demos.as_ref() {
            let mut last = 0.0;
            for _ in 0..cfg.bc_pretrain_steps {
                let mut b = Batch::default();
                d.sample_into(cfg.batch_size, &mut sampler, true, &mut b);
                last = sac.bc_step(&b)?;
            }
            eprintln!(
                "behaviour-cloning pre-training: {} steps, final MSE {last:.4}",
                cfg.bc_pretrain_steps
            );
        }
    }
    let pb = progress::bar(cfg.total_steps as u64, "SAC", "steps", opts.progress);
    pb.set_position(st.step as u64);
    let session = Instant::now();
    let wall0 = st.wall_seconds;
    let mut obs = env.reset(train_seed(cfg.seed, st.episodes));
    let mut ep_ret = 0.0f32;
    let mut next_eval = st
        .step
        .checked_div(cfg.eval_every)
        .map_or(usize::MAX, |k| (k + 1) * cfg.eval_every);
    let mut next_ckpt = (st.step / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
    let mut last_stats = UpdateStats::default();
    let learn_ok = |buf: &ReplayBuffer, step: usize| {
        step >= cfg.learning_starts && (buf.len >= cfg.batch_size || demos.is_some())
    };
    let mut stopped_early = false;
    while st.step < cfg.total_steps {
        let a: Vec<f32> = if st.step < cfg.learning_starts && demos.is_none() {
            (0..ad)
                .map(|_| explore.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            sac.act(&obs, false, &mut explore)?
        };
        let t0 = Instant::now();
        let s = env.step(&a);
        st.env_seconds += t0.elapsed().as_secs_f64();
        buf.push(&obs, &a, s.reward, &s.obs, s.terminal);
        ep_ret += s.reward;
        st.step += 1;
        obs = s.obs;
        if learn_ok(&buf, st.step) && st.step % cfg.train_every == 0 {
            let t1 = Instant::now();
            for _ in 0..cfg.updates_per_step {
                let b = sample_batch(cfg, &buf, demos.as_ref(), &mut sampler);
                last_stats = sac.update(&b)?;
            }
            st.update_seconds += t1.elapsed().as_secs_f64();
        }
        pb.set_position(st.step as u64);
        if s.done || s.terminal {
            st.curve.push(EpisodeRow {
                step: st.step,
                ret: ep_ret,
                success: s.success,
            });
            st.episodes += 1;
            ep_ret = 0.0;
            obs = env.reset(train_seed(cfg.seed, st.episodes));
            if st.step >= next_eval {
                next_eval += cfg.eval_every;
                let r = evaluate(&sac, eval_env, cfg.eval_episodes, TRAIN_EVAL_SEED_BASE)?;
                let row = EvalRow {
                    step: st.step,
                    mean_return: r.mean_return,
                    success_rate: r.success_rate,
                };
                if better(&row, st.best.as_ref()) {
                    st.best = Some(row.clone());
                    if let Some(dir) = &opts.run_dir {
                        let mut m = opts.policy_meta.clone();
                        m.insert("step".into(), st.step.to_string());
                        m.insert("seed".into(), cfg.seed.to_string());
                        sac.save_policy(&dir.join("best_policy.safetensors"), m)?;
                    }
                }
                let line = format!(
                    "eval @ {}: return {:.1}{} (α {:.3}, Q {:.1}, critic loss {:.3}{})",
                    st.step,
                    r.mean_return,
                    r.success_rate
                        .map_or(String::new(), |s| format!(", success {:.0}%", 100.0 * s)),
                    last_stats.alpha,
                    last_stats.q_mean,
                    last_stats.critic_loss,
                    if last_stats.bc_mse > 0.0 {
                        format!(", bc {:.4}", last_stats.bc_mse)
                    } else {
                        String::new()
                    },
                );
                if pb.is_hidden() {
                    eprintln!("{line}");
                } else {
                    pb.println(line);
                }
                st.evals.push(row);
            }
            let recent = &st.curve[st.curve.len().saturating_sub(20)..];
            let mr = stats::mean(&recent.iter().map(|r| r.ret).collect::<Vec<_>>());
            let sr = recent.iter().filter(|r| r.success == Some(true)).count() as f32
                / recent.len().max(1) as f32;
            let has_s = recent.iter().any(|r| r.success.is_some());
            pb.set_message(format!(
                "return {mr:.1}{} ep {}",
                if has_s {
                    format!(" success {:.0}%", 100.0 * sr)
                } else {
                    String::new()
                },
                st.episodes
            ));
            let out_of_time = opts
                .max_seconds
                .is_some_and(|m| session.elapsed().as_secs_f64() >= m);
            if st.step >= next_ckpt || st.step >= cfg.total_steps || out_of_time {
                next_ckpt = (st.step / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
                st.explore_rng_pos = explore.get_word_pos().to_string();
                st.sample_rng_pos = sampler.get_word_pos().to_string();
                st.wall_seconds = wall0 + session.elapsed().as_secs_f64();
                if let Some(dir) = &opts.run_dir {
                    save_checkpoint(dir, &sac, &buf, &st)?;
                }
            }
            if out_of_time && st.step < cfg.total_steps {
                stopped_early = true;
                break;
            }
        }
    }
    pb.finish_and_clear();
    st.wall_seconds = wall0 + session.elapsed().as_secs_f64();
    if let Some(dir) = &opts.run_dir {
        let mut m = opts.policy_meta.clone();
        m.insert("step".into(), st.step.to_string());
        m.insert("seed".into(), cfg.seed.to_string());
        sac.save_policy(&dir.join("policy.safetensors"), m)?;
    }
    let report = TrainReport {
        task: env.name(),
        seed: cfg.seed,
        steps: st.step,
        updates: sac.updates,
        episodes: st.episodes,
        last_eval: st.evals.last().cloned(),
        best_eval: st.best.clone(),
        env_steps_per_s: st.step as f64 / st.env_seconds.max(1e-9),
        updates_per_s: sac.updates as f64 / st.update_seconds.max(1e-9),
        wall_steps_per_s: st.step as f64 / st.wall_seconds.max(1e-9),
        wall_seconds: st.wall_seconds,
        demo_kept: st.demo_kept,
        finished: !stopped_early && st.step >= cfg.total_steps,
    };
    Ok((sac, report))
}
