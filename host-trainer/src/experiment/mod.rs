//! The paper's experiment (Section IV) and what goes beyond it, as a library:
//!
//! - [`config`]: the pipeline configuration ([`PipelineConfig`], TOML) with the `quick` and
//!   `paper` profiles;
//! - [`evaluate`]: one evaluation round (split, train AVRIL-Beta, AVRIL-N(0,1), OC-SVM and
//!   LSTM-AE on normal data only, score held-out normal and all faulty episodes), AUC_a per task
//!   × fault kind × number of faulty joints, and the alarm study (per-step thresholds
//!   calibrated on normal validation windows, detection within 3 steps, delays);
//! - [`tables`]: JSON and CSV tables, the per-window score files and the summary table;
//! - [`figures`]: Fig. 5-style box plots, the Fig. 6 prior ablation and the Fig. 3 reward trace
//!   (plotters, SVG and PNG);
//! - [`run`]: the whole pipeline into a run folder (its layout is documented there);
//! - [`sweep`]: severity sweeps over a finished run (AUC_a against a fault parameter).

pub mod ablation;
pub mod config;
pub mod error;
pub mod evaluate;
pub mod figures;
pub mod run;
pub mod selection;
pub mod sweep;
pub mod tables;

pub use config::{PipelineConfig, Profile};
pub use error::ExperimentError;
pub use evaluate::{Method, RoundResult, TaskData};
