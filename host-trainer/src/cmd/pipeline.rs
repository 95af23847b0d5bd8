//! `host-trainer pipeline` (being built: issue 5, item 6).
use clap::Args;

/// Arguments of `pipeline`.
#[derive(Args)]
pub struct PipelineArgs {}

/// Runs `pipeline`.
pub fn run(_args: PipelineArgs) -> anyhow::Result<()> {
    anyhow::bail!("pipeline is not implemented yet (issue 5)")
}
