//! Why an experiment (a pipeline run, its selection, a merge, a sweep, an ablation) stopped.
//! Every message names the file, the task and method, or the setting it is about.

use std::path::PathBuf;

use sim_host::{FaultError, FaultKind, PoolError, Task};

use crate::dataset::DatasetError;
use crate::error::{CollectError, ConfigError};
use crate::method::{Method, MethodError};
use crate::metrics::MetricError;

/// An experiment stopped.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The configuration is refused.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A file or folder could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A record file is not the JSON it should be.
    #[error("{}: {error}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// serde_json's message.
        error: serde_json::Error,
    },
    /// A record could not be written as JSON.
    #[error(transparent)]
    Serialise(#[from] serde_json::Error),
    /// Collecting episodes failed.
    #[error(transparent)]
    Collect(#[from] CollectError),
    /// The worker pool could not start.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// An episode file could not be read or written.
    #[error("{}: {error}", path.display())]
    Episodes {
        /// The file.
        path: PathBuf,
        /// Why.
        error: DatasetError,
    },
    /// An episode file holds other episodes than the configuration collects.
    #[error("{}: {why}", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What differs.
        why: String,
    },
    /// A finished run's data folder lacks the task's episodes.
    #[error(
        "{}: no {} episode files matching the run's configuration (controller, seed, episode \
         count, environment)",
        dir.display(),
        task.name()
    )]
    NoEpisodes {
        /// The data folder.
        dir: PathBuf,
        /// The task.
        task: Task,
    },
    /// Collecting would overwrite episodes of another configuration.
    #[error(
        "refusing to overwrite episodes collected for another configuration, {conflict}; give \
         another --data folder, move the files away, or set collect.reuse = false to recollect \
         in place"
    )]
    Overwrite {
        /// The first conflicting file and why.
        conflict: String,
    },
    /// Fewer normal episodes than the protocol splits.
    #[error("{normal} normal episodes, the protocol needs {train} + {eval}")]
    TooFewNormal {
        /// Normal episodes there are.
        normal: usize,
        /// Training episodes the protocol takes.
        train: usize,
        /// Held-out episodes it takes.
        eval: usize,
    },
    /// The selection's hold-out leaves too few episodes to fit on.
    #[error("selection needs more than {holdout} + 2 training episodes, the split has {train}")]
    SelectionTooFew {
        /// `selection.holdout_episodes`.
        holdout: usize,
        /// Training episodes of the split.
        train: usize,
    },
    /// A selection candidate was left out of the work list (a bug in the schedule).
    #[error("a selection candidate was not assessed")]
    NotAssessed,
    /// A method could not be fitted or could not score, on a task.
    #[error("{} {}: {error}", task.name(), method.key())]
    Method {
        /// The task.
        task: Task,
        /// The method.
        method: Method,
        /// Why.
        error: MethodError,
    },
    /// A method's scoring failed (the task and method are in the message's context).
    #[error(transparent)]
    Scoring(#[from] MethodError),
    /// Round 0's AVRIL-Beta detector could not be built or written into blobs.
    #[error("{} {}: {error}", task.name(), method.key())]
    Artifacts {
        /// The task.
        task: Task,
        /// The method.
        method: Method,
        /// Why (boxed: the variant would make every result large).
        error: Box<ArtifactError>,
    },
    /// A threshold or an AUC could not be computed.
    #[error(transparent)]
    Metric(#[from] MetricError),
    /// A record of an earlier run cannot be read back.
    #[error("{}: unreadable, cannot resume from it ({error})", path.display())]
    ResumeUnreadable {
        /// The record file.
        path: PathBuf,
        /// serde_json's message.
        error: serde_json::Error,
    },
    /// A record of an earlier run was written for another configuration.
    #[error(
        "{}: written by a run of another configuration; resume with the same config, or start a \
         new run folder",
        path.display()
    )]
    ResumeOtherConfig {
        /// The record file.
        path: PathBuf,
    },
    /// `merge` was given no run folder.
    #[error("merge needs at least one run folder")]
    MergeNothing,
    /// A merged run folder was run with another configuration.
    #[error(
        "{} was run with another configuration than {} (only rounds, first_round and threads \
         may differ)",
        run.display(),
        first.display()
    )]
    MergeOtherConfig {
        /// The run folder.
        run: PathBuf,
        /// The folder it was compared with.
        first: PathBuf,
    },
    /// Two merged run folders hold the same round.
    #[error("round {round} appears twice ({})", run.display())]
    MergeRoundTwice {
        /// The round.
        round: usize,
        /// The second folder holding it.
        run: PathBuf,
    },
    /// A sweep's run folder has no finished run.
    #[error("{}: {error} (sweep needs a finished pipeline run)", path.display())]
    NotARun {
        /// Its `results.json`.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A task name in a run's record is not a task.
    #[error("{0}")]
    UnknownTask(String),
    /// A sweep asks for more rounds than its run has.
    #[error("the sweep asks for {asked} rounds, the run has {has}")]
    SweepRounds {
        /// Rounds asked for.
        asked: usize,
        /// Rounds of the run.
        has: usize,
    },
    /// A swept key is not one the fault kind reads.
    #[error("{} does not read {param}", kind.name())]
    SweepUnread {
        /// The kind.
        kind: FaultKind,
        /// The key.
        param: String,
    },
    /// A swept value is not a valid parameter of the kind.
    #[error("{} {param} = {value}: {error}", kind.name())]
    SweepValue {
        /// The kind.
        kind: FaultKind,
        /// The key.
        param: String,
        /// The value.
        value: f64,
        /// Why (the parameter text refused, or the fault it makes).
        error: SweepValueError,
    },
    /// An ablation variant's overrides do not fit the configuration's shape.
    #[error("variant {name:?}: {error}")]
    VariantShape {
        /// The variant's name.
        name: String,
        /// toml's message (boxed, it is large).
        error: Box<toml::de::Error>,
    },
    /// An ablation variant does not make a valid configuration.
    #[error("variant {name:?}: {error}")]
    Variant {
        /// The variant's name.
        name: String,
        /// Why.
        error: ConfigError,
    },
}

/// Why a swept value was refused.
#[derive(Debug, thiserror::Error)]
pub enum SweepValueError {
    /// The parameter table does not take the value.
    #[error(transparent)]
    Parse(#[from] Box<toml::de::Error>),
    /// sim-host refuses the fault it makes.
    #[error(transparent)]
    Fault(#[from] FaultError),
}

/// Why round 0's AVRIL-Beta detector could not be built (checkpoint, blobs, Fig. 3 trace).
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    /// The configured reading has no device form.
    #[error(transparent)]
    Reading(#[from] ConfigError),
    /// A tensor computation failed (the f32 export, the reward trace).
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A blob could not be written (detector-core's emit check).
    #[error("{0:?}")]
    Emit(detector_core::blob::EmitError),
    /// The device rewards or a quantized model could not be computed.
    #[error("{0}")]
    Export(anyhow::Error),
    /// The threshold could not be calibrated.
    #[error(transparent)]
    Threshold(#[from] MetricError),
    /// The checkpoint could not be written.
    #[error(transparent)]
    Checkpoint(#[from] crate::avril::checkpoint::CheckpointError),
    /// The Fig. 3 pair's faulty episode has no fault.
    #[error("trace pair without a fault")]
    TraceWithoutFault,
}

impl ExperimentError {
    /// An [`ExperimentError::Io`] of `path`.
    pub fn io(path: &std::path::Path, error: std::io::Error) -> Self {
        ExperimentError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}
