//! One module per subcommand, each with its clap arguments and a `run` function, and the
//! helpers they share. Progress bars are the `progress` crate's, the workspace's one style.

use std::path::Path;

use anyhow::{bail, Result};

pub mod bench;
pub mod check;
pub mod render;
pub mod run;

/// Worker threads: the `--threads` value, or all cores.
pub fn threads(arg: Option<usize>) -> usize {
    arg.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
}

/// Refuses an output path whose folder does not exist (before any episode runs).
pub fn ensure_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() && !dir.exists() {
            bail!("output directory {} does not exist", dir.display());
        }
    }
    Ok(())
}
