//! Embeds the detector blob and the candump logs the firmware replays.
//!
//! - `FW_BLOB`: the blob (default `../models/detector/door_int8.blob`);
//! - `FW_LOGS`: `name=path` pairs separated by commas (default: none; the firmware then only
//!   runs its calibration and inference measurements).
//!
//! Paths are relative to this crate's folder. The blob lands in `.rodata` (it is part of the
//! image); the logs in `.canlog` (see memory-*.x). The monitor-only image (`src/bin/monitor.rs`)
//! reads the same logs as binary frame records parsed here (`frames.rs`, also in `.canlog`).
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
    // cortex-m-rt's `device` feature links a device.x; the vectors are src/vectors.rs's and
    // their handler is cortex-m-rt's `DefaultHandler`, so there is nothing to provide.
    std::fs::write(out.join("device.x"), "/* see src/vectors.rs */\n").expect("write device.x");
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
    std::fs::write(out.join("frames.rs"), frames(&here, &logs)).expect("write frames.rs");
}

/// The monitor-only image's input (`src/bin/monitor.rs`): the logs' lines parsed here, on the
/// host, by detector-core's own candump parser, as `(ms since the first frame, timestamp
/// seconds and µs, id | EXTENDED, length, data)` records in `.canlog` (test input, like the
/// text logs), plus the count of lines the parser refused.
fn frames(here: &Path, logs: &str) -> String {
    use detector_core::can::candump::parse_line;
    use embedded_can::{Frame as _, Id};
    let mut src = String::from("/// The lines of each log (name, frames, lines refused).\n");
    let mut entries = Vec::new();
    for (k, pair) in logs.split(',').filter(|p| !p.trim().is_empty()).enumerate() {
        let (name, path) = pair.split_once('=').expect("FW_LOGS entry name=path");
        let text = std::fs::read_to_string(resolve(here, path.trim())).expect("log");
        let (mut recs, mut bad, mut first_us) = (Vec::new(), 0u32, None);
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            match parse_line(line) {
                Ok(l) => {
                    // The monitor's clock: ms since the log's first frame, as the harness image
                    // computes it; the timestamp itself only for the printed line.
                    let t0 = *first_us.get_or_insert(l.timestamp_us);
                    let now_ms = (l.timestamp_us.wrapping_sub(t0) / 1000) as u32;
                    let (secs, micros) = (l.timestamp_us / 1_000_000, l.timestamp_us % 1_000_000);
                    let id = match l.frame.id() {
                        Id::Standard(id) => u32::from(id.as_raw()),
                        Id::Extended(id) => id.as_raw() | 0x8000_0000,
                    };
                    let mut data = [0u8; 8];
                    data[..l.frame.data().len()].copy_from_slice(l.frame.data());
                    recs.push(format!(
                        "Rec {{ now_ms: {now_ms}, secs: {secs}, micros: {micros}, id: {id:#x}, len: {}, data: {data:?} }}",
                        l.frame.data().len()
                    ));
                }
                Err(_) => bad += 1,
            }
        }
        writeln!(
            src,
            "#[link_section = \".canlog\"]\nstatic FRAMES_{k}: [Rec; {}] = [{}];",
            recs.len(),
            recs.join(", ")
        )
        .unwrap();
        entries.push(format!("({:?}, &FRAMES_{k}, {bad})", name.trim()));
    }
    writeln!(
        src,
        "pub static FRAMES: [(&str, &[Rec], u32); {}] = [{}];",
        entries.len(),
        entries.join(", ")
    )
    .unwrap();
    src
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
