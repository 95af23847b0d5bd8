//! Rapier simulation of a Franka Panda arm for the zero-shot fault-detection project:
//! Door and Lift scenes, robosuite-like OSC_POSE control, torque fault injection and the
//! external (exogenous) sensor. See the crate README for defaults and figures.

pub mod atomic_file;
pub mod bench;
pub mod can_log;
pub mod check;
pub mod cli;
pub mod dataset;
pub mod env;
pub mod error;
pub mod fault;
pub mod osc;
pub mod panda;
pub mod plot;
pub mod policy;
pub mod reflex;
pub mod robot;
pub mod scene;
pub mod scripted;
pub mod sensor;
pub mod tasks;
pub mod tensor_file;

pub use env::{Env, EnvConfig, Privileged, Step, StepInfo, ACTION_DIM};
pub use error::{
    CheckError, ConfigError, CountError, PlotError, PolicyError, PolicyProblem, PoolError,
    RangeError, UnknownName,
};
pub use fault::{FaultError, FaultKind, FaultParams, FaultSpec, ParamRanges};
pub use reflex::{EnvPreset, EpisodeEvent, ProtectiveStop};
pub use sensor::EXO_DIM;
pub use tasks::Task;
