//! The normal-operation controller that drives the arm while episodes are collected: the
//! paper's SAC policy, or the scripted waypoint controller of sim-host (the reference the SAC
//! policy is measured against, and a stand-in until a trained policy ships).

use sim_host::{Env, Task, ACTION_DIM};

/// Chooses the next action of an episode.
pub trait Controller: Send {
    /// Starts a new episode (called after `Env::reset*`).
    fn reset(&mut self, seed: u64);
    /// The action for the current state; `obs` is the controller observation of the last step.
    fn act(&mut self, obs: &[f32], env: &Env) -> [f32; ACTION_DIM];
    /// A short name for metadata and logs (`scripted`, `sac:models/door.safetensors`).
    fn name(&self) -> String;
}

/// sim-host's scripted waypoint controller (uses privileged scene state, not `obs`).
pub struct ScriptedController {
    inner: sim_host::scripted::Scripted,
}

impl ScriptedController {
    /// The scripted controller for `task`.
    pub fn new(task: Task) -> Self {
        Self {
            inner: sim_host::scripted::Scripted::new(task),
        }
    }
}

impl Controller for ScriptedController {
    fn reset(&mut self, _seed: u64) {
        self.inner.reset();
    }

    fn act(&mut self, _obs: &[f32], env: &Env) -> [f32; ACTION_DIM] {
        self.inner.act(&env.privileged())
    }

    fn name(&self) -> String {
        "scripted".into()
    }
}
