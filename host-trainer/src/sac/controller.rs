//! A trained SAC policy as a [`Controller`] (deterministic: the mean action tanh μ).

use std::path::Path;

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim_host::{Env, ACTION_DIM};

use super::agent::Sac;
use crate::controller::Controller;

/// A policy loaded from a `sac-policy` safetensors file.
pub struct SacController {
    sac: Sac,
    name: String,
    task: Option<String>,
    rng: ChaCha8Rng,
}

impl SacController {
    /// Loads `path` (written by `sac train`); a missing, foreign or mismatched file is an error.
    pub fn load(path: &Path) -> Result<Self> {
        let (sac, meta) = Sac::load_policy(path)?;
        if sac.act_dim != ACTION_DIM {
            anyhow::bail!(
                "{}: the policy has {} action dimensions, sim-host needs {ACTION_DIM}",
                path.display(),
                sac.act_dim
            );
        }
        Ok(SacController {
            sac,
            name: format!("sac:{}", path.display()),
            task: meta.get("task").cloned(),
            rng: ChaCha8Rng::seed_from_u64(0),
        })
    }

    /// The task recorded in the policy file (`door`, `lift`), if any.
    pub fn task(&self) -> Option<&str> {
        self.task.as_deref()
    }

    /// Observation length the policy expects.
    pub fn obs_dim(&self) -> usize {
        self.sac.obs_dim
    }

    /// The deterministic action for `obs`, or an error if `obs` has the wrong length.
    pub fn try_act(&self, obs: &[f32]) -> Result<[f32; ACTION_DIM]> {
        if obs.len() != self.sac.obs_dim {
            anyhow::bail!(
                "observation has {} values, the policy expects {}",
                obs.len(),
                self.sac.obs_dim
            );
        }
        let mut rng = self.rng.clone();
        let a = self.sac.act(obs, true, &mut rng)?;
        Ok(super::env::to_action(&a))
    }
}

impl Controller for SacController {
    fn reset(&mut self, _seed: u64) {}

    /// The mean action; an observation of the wrong length (a policy for another task) or a
    /// numerical failure gives the zero action (hold still) rather than a panic.
    fn act(&mut self, obs: &[f32], _env: &Env) -> [f32; ACTION_DIM] {
        self.try_act(obs).unwrap_or([0.0; ACTION_DIM])
    }

    fn name(&self) -> String {
        self.name.clone()
    }
}
