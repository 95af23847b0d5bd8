//! `host-trainer upgrade-blob`: re-lays format-3 detector blobs as format 4, in place.
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use detector_core::blob::{BlobHeader, FORMAT_VERSION};
use detector_core::owned::upgrade_format_3;
use detector_core::ModelBlob;

/// Arguments of `upgrade-blob`.
#[derive(Args)]
pub struct UpgradeArgs {
    /// Blob files to rewrite in place (format 3 → 4: int8 weights in paired-row lanes, the
    /// input zero point folded into the bias, weights word-aligned; f32 and int16x8 blobs only
    /// change version and alignment). Blobs already in format 4 are left untouched, so the
    /// command can be re-run on a whole folder, e.g. `models/detector/*.blob`.
    #[arg(required = true)]
    pub blobs: Vec<PathBuf>,
}

pub fn run(a: UpgradeArgs) -> Result<()> {
    for path in &a.blobs {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let version = BlobHeader::new_checked(bytes.as_slice())
            .map(|h| h.version())
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        if version == FORMAT_VERSION {
            ModelBlob::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            println!(
                "{}: already format {FORMAT_VERSION}, unchanged",
                path.display()
            );
            continue;
        }
        let upgraded =
            upgrade_format_3(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        // The result must load as this build's format before it replaces the file.
        ModelBlob::parse(&upgraded).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        std::fs::write(path, &upgraded).with_context(|| format!("writing {}", path.display()))?;
        println!(
            "{}: format {version} → {FORMAT_VERSION}, {} → {} bytes",
            path.display(),
            bytes.len(),
            upgraded.len()
        );
    }
    Ok(())
}
