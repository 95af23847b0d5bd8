//! `host-trainer export` and `quant-report` (being built: issue 6).
use clap::Args;

/// Arguments of `export`.
#[derive(Args)]
pub struct ExportArgs {}

/// Arguments of `quant-report`.
#[derive(Args)]
pub struct QuantReportArgs {}

/// Runs `export`.
pub fn run(_args: ExportArgs) -> anyhow::Result<()> {
    anyhow::bail!("export is not implemented yet (issue 6)")
}

/// Runs `quant-report`.
pub fn run_quant_report(_args: QuantReportArgs) -> anyhow::Result<()> {
    anyhow::bail!("quant-report is not implemented yet (issue 6)")
}
