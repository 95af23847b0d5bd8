//! SAC hyperparameters ([`SacConfig`]), read from and written to TOML.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::ConfigError;

/// Every hyperparameter of a SAC run. `Default` gives the CleanRL / Stable-Baselines3 values
/// (`sac_continuous_action.py`, SB3 `SAC`): 256×256 ReLU networks, batch 256, γ = 0.99,
/// τ = 0.005, Adam lr = 3·10⁻⁴ for actor, critics and temperature, automatic entropy tuning
/// towards −|A|, replay buffer 10⁶, one gradient update per environment step. The extra keys
/// (`demo_*`, `bc_*`, `horizon`) are the documented speed-ups of issue 4 and are off by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Master seed: network init, replay sampling, exploration noise and episode seeds derive from it.
    pub seed: u64,
    /// Hidden layer widths of the actor and of each critic (`[256, 256]`).
    pub hidden: Vec<usize>,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Discount γ (0.99).
    pub gamma: f32,
    /// Polyak coefficient τ of the target critics (0.005).
    pub tau: f32,
    /// Actor learning rate (3e-4).
    pub actor_lr: f64,
    /// Critic learning rate (3e-4).
    pub critic_lr: f64,
    /// Temperature learning rate (3e-4).
    pub alpha_lr: f64,
    /// Automatic entropy tuning (true); when false α stays at `init_alpha`.
    pub autotune: bool,
    /// Initial temperature α (1.0, SB3 `ent_coef = "auto"`).
    pub init_alpha: f64,
    /// Target entropy; `None` means −dim(A) (SB3/CleanRL).
    pub target_entropy: Option<f64>,
    /// Replay buffer capacity in transitions (10⁶).
    pub buffer_size: usize,
    /// Environment steps with uniform random actions before learning starts (5000, CleanRL).
    pub learning_starts: usize,
    /// Gradient updates per environment step (1).
    pub updates_per_step: usize,
    /// Environment steps between rounds of `updates_per_step` updates (1; 2 halves the
    /// update-to-data ratio, SB3's `train_freq`).
    pub train_every: usize,
    /// Actor and temperature updated every `policy_frequency` critic updates (1, SB3).
    pub policy_frequency: usize,
    /// Lower and upper bound of the policy's log σ (−5, 2; CleanRL's tanh rescaling).
    pub log_std_min: f32,
    /// Upper bound of log σ.
    pub log_std_max: f32,
    /// Total environment steps of a training run.
    pub total_steps: usize,
    /// Episode length (control steps). For sim-host tasks it overrides `EnvConfig::horizon`; the
    /// pendulum always uses 200 (Pendulum-v1).
    pub horizon: Option<usize>,
    /// Deterministic evaluation every this many environment steps (0 = never during training).
    pub eval_every: usize,
    /// Episodes per evaluation during training.
    pub eval_episodes: usize,
    /// Checkpoint (weights, optimiser moments, replay buffer, RNG position, curve) every this
    /// many environment steps, at the next episode end. A killed run loses at most this much.
    pub checkpoint_every: usize,
    /// Speed-up (RLPD-style): episodes of sim-host's scripted controller put into a separate
    /// demonstration buffer before training (0 = none). Only successful episodes are kept.
    pub demo_episodes: usize,
    /// Fraction of every minibatch drawn from the demonstration buffer (RLPD: 0.5).
    pub demo_ratio: f32,
    /// Speed-up: weight of a behaviour-cloning term ‖tanh(μ(s)) − a_demo‖² on the demonstration
    /// part of the batch added to the actor loss (SAC+BC; 0 = plain SAC). When > 0 the SAC actor
    /// term is divided by the batch mean |Q| (TD3+BC's normalisation) so the weight is scale-free.
    pub bc_weight: f32,
    /// Speed-up: behaviour-cloning gradient steps on the demonstrations before SAC starts.
    pub bc_pretrain_steps: usize,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            seed: 1,
            hidden: vec![256, 256],
            batch_size: 256,
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            autotune: true,
            init_alpha: 1.0,
            target_entropy: None,
            buffer_size: 1_000_000,
            learning_starts: 5000,
            updates_per_step: 1,
            train_every: 1,
            policy_frequency: 1,
            log_std_min: -5.0,
            log_std_max: 2.0,
            total_steps: 1_000_000,
            horizon: None,
            eval_every: 10_000,
            eval_episodes: 10,
            checkpoint_every: 10_000,
            demo_episodes: 0,
            demo_ratio: 0.5,
            bc_weight: 0.0,
            bc_pretrain_steps: 0,
        }
    }
}

impl SacConfig {
    /// Parses a TOML document (missing keys take the defaults, unknown keys are an error).
    pub fn from_toml_str(s: &str) -> Result<SacConfig, ConfigError> {
        let c: SacConfig =
            toml::from_str(s).map_err(|e| ConfigError::parse("bad SAC config", e))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads a TOML file.
    pub fn from_file(path: &Path) -> Result<SacConfig, ConfigError> {
        let s = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_toml_str(&s).map_err(|e| e.in_file(path))
    }

    /// The TOML text of this configuration.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }

    /// Checks ranges; every error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut errs = Vec::new();
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            errs.push("hidden must be a non-empty list of positive widths");
        }
        if self.batch_size == 0 {
            errs.push("batch_size must be > 0");
        }
        if !(0.0..1.0).contains(&self.gamma) {
            errs.push("gamma must be in [0, 1)");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            errs.push("tau must be in (0, 1]");
        }
        for lr in [self.actor_lr, self.critic_lr, self.alpha_lr] {
            if !(lr > 0.0 && lr.is_finite()) {
                errs.push("learning rates must be positive");
                break;
            }
        }
        if !(self.init_alpha > 0.0 && self.init_alpha.is_finite()) {
            errs.push("init_alpha must be positive");
        }
        if self.buffer_size < self.batch_size {
            errs.push("buffer_size must be >= batch_size");
        }
        if self.updates_per_step == 0 || self.policy_frequency == 0 || self.train_every == 0 {
            errs.push("updates_per_step, train_every and policy_frequency must be > 0");
        }
        if self.log_std_min >= self.log_std_max {
            errs.push("log_std_min must be < log_std_max");
        }
        if self.horizon == Some(0) {
            errs.push("horizon must be > 0");
        }
        if !(0.0..=1.0).contains(&self.demo_ratio) {
            errs.push("demo_ratio must be in [0, 1]");
        }
        if !(self.bc_weight >= 0.0 && self.bc_weight.is_finite()) {
            errs.push("bc_weight must be >= 0");
        }
        if self.checkpoint_every == 0 {
            errs.push("checkpoint_every must be > 0");
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Domain(errs.join("; ")))
        }
    }
}
