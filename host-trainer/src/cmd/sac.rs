//! `host-trainer sac …` (being built: issue 4).
use clap::Subcommand;

/// `sac` subcommands.
#[derive(Subcommand)]
pub enum SacCommand {
    /// Train a policy.
    Train,
}

/// Runs a `sac` subcommand.
pub fn run(_cmd: SacCommand) -> anyhow::Result<()> {
    anyhow::bail!("sac is not implemented yet (issue 4)")
}
