//! AVRIL (Chan & van der Schaar, 2021) as the fault-detection paper uses it: a reward encoder
//! whose posterior mean R_AVRIL is the fault score, trained jointly with a Q encoder on normal
//! transitions only.
//!
//! - [`config`]: hyper-parameters and the paper's ambiguities ([`AvrilConfig`]);
//! - [`model`]: the encoders, normalisation and export to `detector_core` ([`AvrilModel`]);
//! - [`loss`]: the objective of Eqs. 2–5 ([`avril_loss`]);
//! - [`train`]: mini-batch Adam with early stopping ([`train_avril`]);
//! - [`fused`]: the dense layer's bias add and ELU as single ops (candle's bits, fewer nodes);
//! - [`optim`]: AdamW as candle's computes it, in one pass per variable ([`optim::FusedAdamW`]);
//! - [`average`]: a Polyak average of the weights ([`average::WeightAverage`]);
//! - [`local_scale`]: the locally scaled contrast's per-row factors ([`local_scale::LocalScale`]);
//! - [`checkpoint`]: save and load a model with its configuration (safetensors).

pub mod average;
pub mod checkpoint;
pub mod config;
pub mod fused;
pub mod local_scale;
pub mod loss;
pub mod model;
pub mod optim;
pub mod train;

pub use config::{AvrilConfig, Prior, RewardReading, TdMapping};
pub use loss::{avril_loss, Batch, LossTerms, LossValues};
pub use model::{AvrilModel, Mlp, Normaliser, PosteriorParams};
pub use train::{split_train_val, train_avril, LossHistory, TrainError, TrainOutcome};
