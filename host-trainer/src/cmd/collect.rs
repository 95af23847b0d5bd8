//! `host-trainer collect` (being built: issue 4, item 5).
use clap::Args;

/// Arguments of `collect`.
#[derive(Args)]
pub struct CollectArgs {}

/// Runs `collect`.
pub fn run(_args: CollectArgs) -> anyhow::Result<()> {
    anyhow::bail!("collect is not implemented yet (issue 4)")
}
