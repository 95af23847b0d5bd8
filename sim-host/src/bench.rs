//! Single-thread throughput measurement of the environment.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::env::{Env, EnvConfig};
use crate::error::ConfigError;
use crate::reflex::EnvPreset;
use crate::scripted::Scripted;
use crate::tasks::Task;

/// Which actions drive the benchmark episodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BenchPolicy {
    /// The scripted controller (contacts, grasping: the realistic load).
    Scripted,
    /// Uniform random actions in [−1, 1] (seeded).
    Random,
}

/// Throughput of one task.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    /// Task name.
    pub task: String,
    /// Policy.
    pub policy: BenchPolicy,
    /// Environment preset.
    pub preset: EnvPreset,
    /// Episodes that ended in a protective stop (realistic preset).
    pub protective_stops: usize,
    /// Episodes run.
    pub episodes: usize,
    /// Control steps run.
    pub control_steps: usize,
    /// Physics steps run.
    pub physics_steps: usize,
    /// Time inside `Env::step` (s).
    pub step_seconds: f64,
    /// Wall time including resets and the policy (s).
    pub wall_seconds: f64,
    /// Control steps per second of `Env::step` time.
    pub control_steps_per_s: f64,
    /// Physics steps per second of `Env::step` time.
    pub physics_steps_per_s: f64,
    /// Control steps per wall second (resets and policy included).
    pub wall_control_steps_per_s: f64,
}

/// Runs whole episodes of `task` in `preset` on this thread until at least `min_steps`
/// control steps.
pub fn bench_task(
    task: Task,
    min_steps: usize,
    policy: BenchPolicy,
    preset: EnvPreset,
) -> Result<BenchRow, ConfigError> {
    let cfg = EnvConfig::with_preset(task, preset);
    let substeps = cfg.substeps;
    let mut env = Env::new(cfg)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut steps, mut episodes, mut in_step) = (0usize, 0usize, 0.0f64);
    let mut protective_stops = 0;
    let t0 = Instant::now();
    while steps < min_steps.max(1) {
        env.reset(episodes as u64);
        let mut ctl = Scripted::new(task);
        loop {
            let a: [f32; 7] = match policy {
                BenchPolicy::Scripted => ctl.act(&env.privileged()),
                BenchPolicy::Random => std::array::from_fn(|_| rng.random_range(-1.0..=1.0)),
            };
            let ts = Instant::now();
            let s = env.step(&a);
            in_step += ts.elapsed().as_secs_f64();
            steps += 1;
            if s.done {
                break;
            }
        }
        episodes += 1;
        protective_stops += env.protective_stop().is_some() as usize;
    }
    let wall = t0.elapsed().as_secs_f64();
    Ok(BenchRow {
        task: task.name().into(),
        policy,
        preset,
        protective_stops,
        episodes,
        control_steps: steps,
        physics_steps: steps * substeps,
        step_seconds: in_step,
        wall_seconds: wall,
        control_steps_per_s: steps as f64 / in_step.max(1e-9),
        physics_steps_per_s: (steps * substeps) as f64 / in_step.max(1e-9),
        wall_control_steps_per_s: steps as f64 / wall.max(1e-9),
    })
}
