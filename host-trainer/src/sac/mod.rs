//! Soft Actor-Critic (Haarnoja et al., 2018; automatic temperature as in the 2019 version) on
//! candle, the normal-operation controller of the paper.
//!
//! - [`config`]: [`SacConfig`], TOML, CleanRL/SB3 defaults (256×256 ReLU MLPs, batch 256,
//!   γ 0.99, τ 0.005, Adam 3·10⁻⁴ everywhere, α auto-tuned towards −dim A, buffer 10⁶,
//!   5000 random steps, 1 update per step);
//! - [`nets`]: the tanh-squashed Gaussian actor (log σ squashed into [−5, 2]), the twin
//!   critics evaluated as one batched ensemble (`[2, B, ·]` matmuls), a checkpointable Adam;
//! - [`buffer`]: the ring replay buffer;
//! - [`agent`]: [`Sac`] — soft Bellman targets from the min of the Polyak-averaged target
//!   critics, critic/actor/temperature updates, optional behaviour-cloning term, the policy
//!   file format (`sac-policy` safetensors with the config in its metadata);
//! - [`env`]: the [`SacEnv`] trait, the pendulum and sim-host Door/Lift adapters, scripted
//!   demonstrations;
//! - [`train`]: the loop (progress bar, deterministic evaluation, best-policy tracking,
//!   learning curve SVG, checkpoint/resume of weights, optimiser moments, replay buffer and RNG
//!   positions every `checkpoint_every` steps, written atomically); the checkpoint file itself
//!   is in `checkpoint`, the learning curve ([`train::plot_curve`]) in `curve`;
//! - [`controller`]: [`SacController`], a loaded policy as a [`crate::controller::Controller`].
//!
//! Determinism: every random number (init, exploration, replay sampling, policy noise) comes from
//! ChaCha8 streams derived from `SacConfig::seed`; a checkpoint stores the stream positions.
//! Episode seeds: training `(seed << 32) + episode`, scripted demonstrations `1e9 + i`,
//! in-training evaluation `2e9 + i` (the same episodes each time), `sac eval` `3e9 + i` (fresh).
//! Time-limit ends are not terminal (targets bootstrap through them), as none of the tasks has
//! a true terminal state.
//!
//! Speed-ups for Door and Lift (issue 4, all optional keys of the config, off by default):
//! scripted-controller demonstrations in a second buffer sampled at `demo_ratio` of each batch
//! (RLPD's symmetric sampling), behaviour-cloning pre-training and a BC term in the actor loss
//! (`bc_weight`, with TD3+BC's |Q| normalisation), smaller networks, the sim-host horizon.
//! The measured figures are in `models/README.md`.

pub mod agent;
pub mod buffer;
mod checkpoint;
pub mod config;
pub mod controller;
mod curve;
pub mod env;
pub mod io;
pub mod nets;
pub mod train;

pub use agent::{Sac, UpdateStats};
pub use buffer::ReplayBuffer;
pub use config::SacConfig;
pub use controller::SacController;
pub use env::{PendulumEnv, SacEnv, SimEnv};
pub use train::{evaluate, train, EvalReport, TrainOptions, TrainReport};

/// `format` metadata of a policy file.
pub const POLICY_FORMAT: &str = "sac-policy";
/// `version` metadata of a policy file.
pub const POLICY_VERSION: &str = "1";
