//! Embeds the detector blob and the candump logs the firmware replays.
//!
//! - `FW_BLOB`: the blob (default `../models/detector/door_int8.blob`);
//! - `FW_LOGS`: `name=path` pairs separated by commas (default: none; the firmware then only
//!   runs its calibration and inference measurements).
//!
//! Paths are relative to this crate's folder. The blob lands in `.rodata` (it is part of the
//! image); the logs in `.canlog` (see memory-*.x).
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn main() {
    let here = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    // The board's memory map: a Cortex-M0 build runs on QEMU's microbit, the M4F one on mps2-an386.
    let memory = match std::env::var("TARGET").unwrap_or_default().as_str() {
        t if t.starts_with("thumbv6m") => "memory-microbit.x",
        _ => "memory-mps2-an386.x",
    };
    println!("cargo:rerun-if-changed={memory}");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=FW_BLOB");
    println!("cargo:rerun-if-env-changed=FW_LOGS");
    std::fs::copy(here.join(memory), out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());

    let blob =
        std::env::var("FW_BLOB").unwrap_or_else(|_| "../models/detector/door_int8.blob".into());
    let blob_path = resolve(&here, &blob);
    let blob_name = blob_path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("blob")
        .to_string();
    let mut src = String::new();
    writeln!(
        src,
        "/// The blob's file name, without extension.\npub static BLOB_NAME: &str = {blob_name:?};"
    )
    .unwrap();
    writeln!(src, "/// The detector blob (in flash, read in place).\npub static BLOB: &Aligned<[u8]> = &Aligned(*include_bytes!({:?}));", embed(&blob_path, &out, "model.blob")).unwrap();
    let logs = std::env::var("FW_LOGS").unwrap_or_default();
    let mut entries = Vec::new();
    for (k, pair) in logs.split(',').filter(|p| !p.trim().is_empty()).enumerate() {
        let (name, path) = pair
            .split_once('=')
            .unwrap_or_else(|| panic!("FW_LOGS entry {pair:?} is not name=path"));
        let copy = embed(&resolve(&here, path.trim()), &out, &format!("log{k}.log"));
        writeln!(
            src,
            "#[link_section = \".canlog\"]\nstatic LOG_{k}: [u8; {}] = *include_bytes!({copy:?});",
            std::fs::metadata(&copy).expect("log").len()
        )
        .unwrap();
        entries.push(format!("({:?}, &LOG_{k})", name.trim()));
    }
    writeln!(src, "/// The candump logs to replay: (name, text).\npub static LOGS: [(&str, &[u8]); {}] = [{}];", entries.len(), entries.join(", ")).unwrap();
    std::fs::write(out.join("embedded.rs"), src).expect("write embedded.rs");
}

fn resolve(here: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        here.join(p)
    }
}

/// Copies `from` into OUT_DIR (so the include path is stable) and returns the copy's path.
fn embed(from: &Path, out: &Path, name: &str) -> PathBuf {
    println!("cargo:rerun-if-changed={}", from.display());
    let to = out.join(name);
    std::fs::copy(from, &to).unwrap_or_else(|e| panic!("cannot read {}: {e}", from.display()));
    to
}
