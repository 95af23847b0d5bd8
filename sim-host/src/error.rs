//! The typed errors of sim-host's library: an environment config that makes no sense, a SAC
//! policy file that cannot be used, a check that could not run, a comparison plot that could
//! not be drawn, a count argument below 1.

use std::path::PathBuf;

use safetensors::{Dtype, SafeTensorError};

use crate::dataset::DatasetError;
use crate::env::ACTION_DIM;
use crate::fault::{FaultError, FaultKind};
use crate::policy::{POLICY_FORMAT, POLICY_VERSION};
use crate::tasks::Task;

/// A name on the command line or in a config that names no task, fault kind or preset.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} '{name}' (expected {expected})")]
pub struct UnknownName {
    /// `task`, `fault kind`, `environment preset`.
    pub what: &'static str,
    /// The name given.
    pub name: String,
    /// The names there are.
    pub expected: String,
}

/// A fault-parameter range (`0.5`, `0.3..0.7`, `{ lo, hi }`) that does not parse or is empty.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RangeError {
    /// A bound is not a number of the parameter's type.
    #[error("'{text}': {message}")]
    Value {
        /// The bound's text.
        text: String,
        /// The number parser's message.
        message: String,
    },
    /// The text's bounds are reversed (or NaN).
    #[error("empty range '{0}' (want LO..HI with LO ≤ HI)")]
    Empty(String),
    /// The written-out bounds are reversed (or NaN).
    #[error("empty range (want lo ≤ hi)")]
    EmptyBounds,
}

/// An [`EnvConfig`](crate::EnvConfig) whose numbers make no sense.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// `horizon` is 0.
    #[error("horizon must be at least 1")]
    Horizon,
    /// `physics_dt` (s) outside (0, 0.01].
    #[error("physics_dt {0} outside (0, 0.01] s")]
    PhysicsDt(f32),
    /// `substeps` or `solver_iterations` is 0.
    #[error("substeps and solver_iterations must be at least 1")]
    Substeps,
    /// A `dead_band` entry is negative or not finite.
    #[error("dead_band must be finite and non-negative")]
    DeadBand,
    /// `init_qpos_noise` is negative or not finite.
    #[error("init_qpos_noise must be non-negative")]
    InitNoise,
}

/// Why a SAC policy file cannot be used (each names the file).
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The file cannot be read.
    #[error("cannot read {}: {error}", path.display())]
    Read {
        /// The policy file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file's content is not a usable policy.
    #[error("policy file {file}: {problem}")]
    File {
        /// Where the bytes came from.
        file: String,
        /// What is wrong with them.
        problem: PolicyProblem,
    },
    /// The file records another task.
    #[error("{file} is a policy for {}, not {}", found.name(), want.name())]
    WrongTask {
        /// The policy file.
        file: String,
        /// The task in its metadata.
        found: Task,
        /// The task it was loaded for.
        want: Task,
    },
    /// The policy reads another observation length than the task's environment gives.
    #[error("{file}: the policy reads {policy} observation values, the {} environment gives {env}", task.name())]
    TaskObsDim {
        /// The policy file.
        file: String,
        /// Observation length of the policy.
        policy: usize,
        /// The task it was loaded for.
        task: Task,
        /// Observation length of the task's environment.
        env: usize,
    },
    /// An observation of the wrong length was given to the policy.
    #[error("{file}: observation has {got} values, the policy expects {want}")]
    ObsLen {
        /// The policy file.
        file: String,
        /// Values given.
        got: usize,
        /// Values the policy reads.
        want: usize,
    },
}

/// What is wrong inside a policy file (see [`PolicyError::File`]).
#[derive(Debug, thiserror::Error)]
pub enum PolicyProblem {
    /// Not a safetensors file.
    #[error("not a valid safetensors file ({0})")]
    NotSafetensors(SafeTensorError),
    /// Metadata `format` is not [`POLICY_FORMAT`].
    #[error("metadata 'format' is {0:?}, expected {POLICY_FORMAT:?}")]
    Format(Option<String>),
    /// Metadata `version` is not [`POLICY_VERSION`].
    #[error("unsupported version {0:?} (expected {POLICY_VERSION:?})")]
    Version(Option<String>),
    /// A metadata key is missing.
    #[error("metadata '{0}' is missing")]
    MissingKey(String),
    /// A metadata value is not an integer.
    #[error("metadata '{key}' is {value:?}, not an integer")]
    NotInteger {
        /// The key.
        key: String,
        /// Its value.
        value: String,
    },
    /// The action dimension is not sim-host's.
    #[error("the policy has {0} action dimensions, sim-host needs {ACTION_DIM}")]
    ActDim(usize),
    /// Metadata `task` names no task.
    #[error("metadata 'task': {0}")]
    Task(UnknownName),
    /// No actor tensors, or an odd number of them.
    #[error("expected actor.0 … actor.{{2L−1}} (weights and biases of L ≥ 1 layers), found {0} actor tensors")]
    ActorCount(usize),
    /// A tensor is not F32.
    #[error("tensor '{name}' is {dtype:?}, expected F32")]
    Dtype {
        /// Tensor name.
        name: String,
        /// Its type.
        dtype: Dtype,
    },
    /// A tensor is missing or unreadable.
    #[error("tensor '{name}': {error}")]
    Tensor {
        /// Tensor name.
        name: String,
        /// safetensors' error.
        error: SafeTensorError,
    },
    /// A tensor's values cannot be read.
    #[error("tensor '{name}': {error}")]
    TensorData {
        /// Tensor name.
        name: String,
        /// The reader's error.
        error: DatasetError,
    },
    /// A weight tensor of the wrong shape (`out` is the expected width, `H` for any).
    #[error("tensor '{name}' has shape {shape:?}, expected [1, {n_in}, {out}]")]
    WeightShape {
        /// Tensor name.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// Expected input width.
        n_in: usize,
        /// Expected output width.
        out: String,
    },
    /// A bias tensor of the wrong shape.
    #[error("tensor '{name}' has shape {shape:?}, expected [1, 1, {n_out}]")]
    BiasShape {
        /// Tensor name.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// Expected width.
        n_out: usize,
    },
    /// A tensor holds NaN or ±∞.
    #[error("tensor '{0}' holds a non-finite value")]
    NonFinite(String),
}

/// Why a check (or a batch of episodes) could not run.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The worker pool could not start.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// A task's environment config is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A SAC policy failed (file or observation).
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// A fault of the check's list is invalid.
    #[error("{kind}: {error}")]
    Fault {
        /// The fault's kind.
        kind: FaultKind,
        /// Why it is refused.
        error: FaultError,
    },
    /// An episode's fault was refused.
    #[error(transparent)]
    Episode(#[from] FaultError),
}

/// A local rayon pool of worker threads could not start.
#[derive(Debug, thiserror::Error)]
#[error("cannot start {threads} worker threads: {error}")]
pub struct PoolError {
    /// Threads asked for.
    pub threads: usize,
    /// rayon's error.
    pub error: rayon::ThreadPoolBuildError,
}

/// Why a comparison plot was not drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The output file's extension is neither `.svg` nor `.png`.
    #[error("unsupported output extension '{0}' (use .svg or .png)")]
    Extension(String),
    /// plotters failed.
    #[error(transparent)]
    Draw(#[from] plotting::DrawError),
}

/// A count argument (episodes, steps, threads) that is not an integer ≥ 1.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CountError {
    /// It is 0.
    #[error("must be at least 1")]
    Zero,
    /// Not a non-negative integer.
    #[error(transparent)]
    Parse(#[from] std::num::ParseIntError),
}
