//! Typed errors of host-trainer's configurations, data collection, figures and command-line
//! values (the experiment and method modules keep theirs beside them).

use std::path::PathBuf;

use sim_host::{ConfigError as EnvConfigError, FaultError, FaultKind, PoolError};

use crate::dataset::DatasetError;

/// Why a controller could not be built for a task (cloneable: each worker builds its own).
#[derive(Clone, Debug, thiserror::Error)]
pub enum ControllerError {
    /// The SAC policy file cannot be loaded (the loader's message chain).
    #[error("SAC policy {}: {message}", path.display())]
    SacLoad {
        /// The policy file.
        path: PathBuf,
        /// Why not, with its causes.
        message: String,
    },
    /// The policy records another task.
    #[error("{} is a policy for {found}, not {}", path.display(), want.name())]
    WrongTask {
        /// The policy file.
        path: PathBuf,
        /// The task in its metadata.
        found: String,
        /// The task it was loaded for.
        want: sim_host::Task,
    },
    /// The policy reads another observation length than the task's environment gives.
    #[error("{}: the policy reads {policy} observation values, the {} environment gives {env}", path.display(), task.name())]
    ObsDim {
        /// The policy file.
        path: PathBuf,
        /// Observation length of the policy.
        policy: usize,
        /// The task.
        task: sim_host::Task,
        /// Observation length of its environment.
        env: usize,
    },
    /// The environment config is invalid.
    #[error(transparent)]
    Env(#[from] EnvConfigError),
}

/// Why collecting or writing a task's episode sets failed.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// `episodes` is 0.
    #[error("episodes must be at least 1")]
    NoEpisodes,
    /// Too few normal episodes succeeded.
    #[error("only {kept} of {wanted} normal episodes succeeded in {attempts} attempts")]
    TooFewSuccesses {
        /// Successes kept.
        kept: usize,
        /// Successes wanted.
        wanted: usize,
        /// Episodes simulated.
        attempts: usize,
    },
    /// The injection-step range does not fit the horizon.
    #[error("injection steps {lo}..={hi} do not fit a horizon of {horizon}")]
    Injection {
        /// First injection step.
        lo: usize,
        /// Last injection step.
        hi: usize,
        /// Episode length.
        horizon: usize,
    },
    /// A fault kind's parameter ranges are invalid.
    #[error("{} parameters: {error}", kind.name())]
    Params {
        /// The kind.
        kind: FaultKind,
        /// Why.
        error: FaultError,
    },
    /// An episode's fault was refused.
    #[error(transparent)]
    Fault(#[from] FaultError),
    /// The environment config is invalid.
    #[error(transparent)]
    Env(#[from] EnvConfigError),
    /// The controller cannot be built.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The worker pool could not start.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// A set could not be written.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// Why a figure was not written (the drawing or the file).
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// No font for the labels.
    #[error(transparent)]
    Font(#[from] plotting::FontError),
    /// plotters failed on the SVG document.
    #[error("plot: {0:?}")]
    Svg(#[from] plotting::SvgAreaError),
    /// plotters failed on the PNG file.
    #[error("plot: {0:?}")]
    Png(#[from] plotting::PngAreaError),
    /// The file could not be written or moved into place.
    #[error("{}: {error}", path.display())]
    Write {
        /// The figure file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
}

impl FigureError {
    /// A [`FigureError::Write`] of `path`.
    pub fn write(path: &std::path::Path, error: std::io::Error) -> Self {
        FigureError::Write {
            path: path.to_path_buf(),
            error,
        }
    }
}

/// A command-line number outside what the option accepts.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ArgError {
    /// Not a rate in (0, 1).
    #[error("{0} is not a rate in (0, 1)")]
    Rate(String),
    /// An alarm window the device cannot hold.
    #[error("{window} steps: the device holds windows of 1 to {max}")]
    Window {
        /// Steps asked for.
        window: usize,
        /// The device's limit.
        max: usize,
    },
    /// Not a finite number > 0.
    #[error("{0} is not a finite number > 0")]
    NotPositive(String),
    /// Not a finite number.
    #[error("{0} is not a finite number")]
    NotFinite(String),
    /// Not an integer.
    #[error(transparent)]
    Int(#[from] std::num::ParseIntError),
    /// Not a number.
    #[error(transparent)]
    Float(#[from] std::num::ParseFloatError),
}

/// Why a configuration (AVRIL, SAC, pipeline, sweep, ablation variants) was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {}: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The text is not TOML of the configuration's shape; `what` names the configuration.
    #[error("{what}: {error}")]
    Parse {
        /// `AVRIL config`, `config`, `sweep config`, …
        what: String,
        /// toml's message (line, column, key); boxed, it is large.
        error: Box<toml::de::Error>,
    },
    /// The configuration could not be written as TOML (to merge keys over it).
    #[error(transparent)]
    Serialise(#[from] toml::ser::Error),
    /// A value outside its domain: the message names the key and the rule.
    #[error("{0}")]
    Domain(String),
    /// An AVRIL reading no device blob computes (a blob's head gives the posterior mean).
    #[error(
        "AVRIL reading '{}' has no device form (a blob scores the posterior mean): no blob is \
         exported for it",
        .0.name()
    )]
    NoDeviceForm(crate::avril::RewardReading),
    /// A configuration file was refused; the file is named first.
    #[error("{}: {error}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// Why.
        error: Box<ConfigError>,
    },
}

impl ConfigError {
    /// A [`ConfigError::Domain`] with `message`.
    pub fn domain(message: impl Into<String>) -> Self {
        ConfigError::Domain(message.into())
    }

    /// A [`ConfigError::Parse`] of the configuration `what`.
    pub fn parse(what: impl Into<String>, error: toml::de::Error) -> Self {
        ConfigError::Parse {
            what: what.into(),
            error: Box::new(error),
        }
    }

    /// This error, of the file `path`.
    pub fn in_file(self, path: &std::path::Path) -> Self {
        ConfigError::InFile {
            path: path.to_path_buf(),
            error: Box::new(self),
        }
    }
}
