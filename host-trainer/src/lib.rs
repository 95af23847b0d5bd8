//! `host-trainer`: everything that learns or evaluates the AVRIL fault detector on the host.
//!
//! - [`dataset`]: episodes (exogenous observations, discretized actions, fault labels), their
//!   transitions, and the conversion from sim-host's episode files (the one format);
//! - [`maths`]: digamma, ln Γ, Beta and Normal KL divergences and log-densities (f64 references
//!   and differentiable candle versions);
//! - [`avril`]: the AVRIL model, loss (Eqs. 2–5), configuration, training loop and the export of
//!   the reward encoder to `detector_core`;
//! - [`export`]: the trained encoder as f32 / int8 detector blobs, and a reference integer
//!   forward pass the device kernels are checked against;
//! - [`metrics`]: the Mann–Whitney AUC, the 3-step window score r_a (Eq. 6) and AUC_a (Eq. 7);
//! - [`alarm`]: the alarm threshold calibrated on normal windows at a false-alarm rate, and the
//!   detection delay at that threshold;
//! - [`method`]: every detection method behind one interface (fit on normal episodes, score
//!   each step): AVRIL, OC-SVM (polynomial, both readings of Eq. 8; RBF), k-NN distance,
//!   Mahalanobis (Ledoit–Wolf), LSTM-AE; the detector's input state;
//! - [`lstm_ae`]: the LSTM autoencoder baseline on candle (Eq. 9);
//! - [`ocsvm`]: the One-class SVM solver (libsvm-style SMO, polynomial or RBF kernel, Eq. 8);
//! - figures and loss curves draw with the `plotting` crate (font, SVG line charts) and plotters;
//! - progress bars draw with the `progress` crate, the one style of the workspace;
//! - [`controller`]: the controller that drives episodes (SAC or scripted);
//! - [`csv_text`]: the CSV files' text, serde rows through the `csv` crate;
//! - [`collect`]: the paper's data collection (normal episodes until N succeed, N faulty
//!   episodes per fault kind), in parallel, written in sim-host's episode format;
//! - [`error`]: the typed errors of collection and of the command-line values;
//! - [`experiment`]: the evaluation protocol (rounds, AUC_a per task × fault × faulty joints,
//!   the per-step alarm study), its tables and figures, and the `pipeline` run folder;
//! - [`sac`]: Soft Actor-Critic on candle (config, networks, replay, training, checkpoints,
//!   the trained policy as a controller);
//! - [`stats`]: mean, population and sample variance and standard deviation (named by divisor),
//!   and the per-column moments the standardisers fit;
//! - [`pendulum`]: Gymnasium Pendulum-v1 dynamics, the known problem SAC is checked on;
//! - [`synthetic`]: simulator-free episodes (a phase-driven maneuver with drifting faults) for
//!   tests and smoke runs;
//! - [`visibility`]: how much a fault changes the detector's view within the horizon, against
//!   the same episode replayed without it (an analysis of the benchmark, never a choice).

pub mod alarm;
pub mod avril;
pub mod collect;
pub mod controller;
pub mod csv_text;
pub mod dataset;
pub mod error;
pub mod experiment;
pub mod export;
pub mod lstm_ae;
pub mod maths;
pub mod method;
pub mod metrics;
pub mod ocsvm;
pub mod pendulum;
pub mod sac;
pub mod stats;
pub mod synthetic;
pub mod visibility;
