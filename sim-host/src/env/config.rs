//! [`EnvConfig`]: everything that defines an environment, with the documented defaults.

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::osc::OscConfig;
use crate::reflex::EnvPreset;
use crate::robot::N_JOINTS;
use crate::sensor::{SensorConfig, DEFAULT_DEAD_BAND};
use crate::tasks::Task;

/// Environment configuration. `EnvConfig::new(task)` gives the documented defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// Task scene.
    pub task: Task,
    /// Control steps per episode.
    pub horizon: usize,
    /// Physics time step (s).
    pub physics_dt: f32,
    /// Physics steps per control step (25 → 20 Hz control at 2 ms physics).
    pub substeps: usize,
    /// Rapier solver iterations (substeps) per physics step.
    pub solver_iterations: usize,
    /// OSC gains and limits.
    pub osc: OscConfig,
    /// External sensor (noise, quantization).
    pub sensor: SensorConfig,
    /// Dead band (Nm) of the torque-direction discretization, per joint.
    pub dead_band: [f32; N_JOINTS],
    /// Uniform noise amplitude (rad) on the initial joint angles (robosuite: 0.02).
    pub init_qpos_noise: f32,
    /// Randomise the object placement from the seed.
    pub randomize_placement: bool,
    /// Door only: the hinge stays latched until the handle is turned (robosuite's `use_latch`).
    pub door_latch: bool,
    /// Environment preset: the paper's world (default), or `realistic`: the Panda's joint
    /// velocity limits enforced by a protective stop, and a floor ([`crate::reflex`]). Left out
    /// of the JSON when `paper`, so paper-preset configs (and their hash) are what they were,
    /// and configs without the key read as `paper`.
    #[serde(default, skip_serializing_if = "EnvPreset::is_paper")]
    pub preset: EnvPreset,
}

impl EnvConfig {
    /// Defaults: horizon 100 control steps (5 s), dt 2 ms, 25 substeps, robosuite OSC gains.
    pub fn new(task: Task) -> EnvConfig {
        EnvConfig {
            task,
            horizon: 100,
            physics_dt: 0.002,
            substeps: 25,
            solver_iterations: 1,
            osc: OscConfig::default(),
            sensor: SensorConfig::default(),
            dead_band: DEFAULT_DEAD_BAND,
            init_qpos_noise: 0.02,
            randomize_placement: true,
            door_latch: true,
            preset: EnvPreset::Paper,
        }
    }

    /// The defaults of `task` in `preset` (`EnvConfig::new` is the paper preset).
    pub fn with_preset(task: Task, preset: EnvPreset) -> EnvConfig {
        EnvConfig {
            preset,
            ..EnvConfig::new(task)
        }
    }

    /// Checks the numbers make sense.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.horizon == 0 {
            return Err(ConfigError::Horizon);
        }
        if !(self.physics_dt > 0.0 && self.physics_dt <= 0.01) {
            return Err(ConfigError::PhysicsDt(self.physics_dt));
        }
        if self.substeps == 0 || self.solver_iterations == 0 {
            return Err(ConfigError::Substeps);
        }
        if self.dead_band.iter().any(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(ConfigError::DeadBand);
        }
        if !(self.init_qpos_noise.is_finite() && self.init_qpos_noise >= 0.0) {
            return Err(ConfigError::InitNoise);
        }
        Ok(())
    }
}
