//! One module per subcommand; each has its clap arguments and a `run` function.
pub mod ablation;
pub mod collect;
pub mod export;
pub mod pipeline;
pub mod sac;
