//! The environments SAC trains on: a small trait, the pendulum, and sim-host's Door and Lift.

use anyhow::{anyhow, Result};
use sim_host::{Env, EnvConfig, Task, ACTION_DIM};

use super::buffer::ReplayBuffer;
use crate::pendulum::Pendulum;

/// One transition's outcome.
#[derive(Clone, Debug)]
pub struct EnvStep {
    /// Next observation.
    pub obs: Vec<f32>,
    /// Reward.
    pub reward: f32,
    /// A true terminal state (no bootstrapping). None of our tasks has one.
    pub terminal: bool,
    /// The episode ends here (time limit).
    pub done: bool,
    /// Task success at this step, where the task defines it.
    pub success: Option<bool>,
}

/// What the trainer needs from an environment. Actions are normalised to [−1, 1].
pub trait SacEnv {
    /// Observation length.
    fn obs_dim(&self) -> usize;
    /// Action length.
    fn act_dim(&self) -> usize;
    /// Starts an episode from `seed`.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Applies `action`.
    fn step(&mut self, action: &[f32]) -> EnvStep;
    /// Task name (`pendulum`, `door`, `lift`).
    fn name(&self) -> String;
}

/// [`Pendulum`] as a [`SacEnv`].
#[derive(Default)]
pub struct PendulumEnv(pub Pendulum);

impl SacEnv for PendulumEnv {
    fn obs_dim(&self) -> usize {
        3
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.0.reset(seed).to_vec()
    }
    fn step(&mut self, action: &[f32]) -> EnvStep {
        let (o, r, done) = self.0.step(action.first().copied().unwrap_or(0.0));
        EnvStep {
            obs: o.to_vec(),
            reward: r,
            terminal: false,
            done,
            success: None,
        }
    }
    fn name(&self) -> String {
        "pendulum".into()
    }
}

/// sim-host's in-process [`Env`] (Door or Lift) as a [`SacEnv`].
pub struct SimEnv {
    /// The environment.
    pub env: Env,
}

/// Parses `door` / `lift`.
pub fn parse_task(s: &str) -> Result<Task> {
    s.parse::<Task>().map_err(|e| anyhow!(e))
}

/// The sim-host configuration SAC uses for `task` (`EnvConfig::new` with the horizon override).
pub fn env_config(task: Task, horizon: Option<usize>) -> EnvConfig {
    let mut c = EnvConfig::new(task);
    if let Some(h) = horizon {
        c.horizon = h;
    }
    c
}

impl SimEnv {
    /// A new environment.
    pub fn new(cfg: EnvConfig) -> Result<Self> {
        Ok(SimEnv {
            env: Env::new(cfg).map_err(|e| anyhow!("sim-host: {e}"))?,
        })
    }
}

/// Clamps a slice into a 7-D action.
pub fn to_action(a: &[f32]) -> [f32; ACTION_DIM] {
    std::array::from_fn(|i| a.get(i).copied().unwrap_or(0.0).clamp(-1.0, 1.0))
}

impl SacEnv for SimEnv {
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn act_dim(&self) -> usize {
        ACTION_DIM
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.env.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> EnvStep {
        let s = self.env.step(&to_action(action));
        EnvStep {
            obs: s.obs,
            reward: s.reward,
            terminal: false,
            done: s.done,
            success: Some(s.info.success),
        }
    }
    fn name(&self) -> String {
        self.env.config().task.name().into()
    }
}

/// Scripted-controller demonstrations for the RLPD-style seeding: `episodes` episodes on seeds
/// `seed_base + i`, keeping only successful ones. Returns the buffer and the number kept.
pub fn scripted_demos(
    cfg: &EnvConfig,
    episodes: usize,
    seed_base: u64,
) -> Result<(ReplayBuffer, usize)> {
    let mut env = SimEnv::new(cfg.clone())?;
    let obs_dim = env.obs_dim();
    let mut buf = ReplayBuffer::new(episodes.max(1) * cfg.horizon, obs_dim, ACTION_DIM);
    let mut kept = 0;
    for i in 0..episodes {
        let mut ctl = sim_host::scripted::Scripted::new(cfg.task);
        let mut obs = env.reset(seed_base + i as u64);
        let mut tr = Vec::with_capacity(cfg.horizon);
        let success = loop {
            let a = ctl.act(&env.env.privileged());
            let s = env.step(&a);
            tr.push((obs.clone(), a, s.reward, s.obs.clone()));
            obs = s.obs;
            if s.done {
                break s.success.unwrap_or(false);
            }
        };
        if success {
            kept += 1;
            for (o, a, r, n) in &tr {
                buf.push(o, a, *r, n, false);
            }
        }
    }
    Ok((buf, kept))
}
