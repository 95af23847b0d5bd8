//! Writes the inputs of the python-can end-to-end test (`tools/tests/test_e2e_socketcand.py`):
//! a synthetic int8 detector blob, an episode as a candump log (20 Hz), and the detector frames
//! detector-core computes offline for that episode, one hex string per line.
//!
//! Usage: `e2e_fixture OUT_DIR [STEPS]`
#[path = "../tests/common/mod.rs"]
mod common;

use std::fmt::Write as _;
use std::path::PathBuf;

use detector_core::can::candump::write_line;
use embedded_can::Frame;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 2 || args.iter().any(|a| a == "--help") {
        eprintln!("usage: e2e_fixture OUT_DIR [STEPS]");
        std::process::exit(2);
    }
    let out = PathBuf::from(&args[1]);
    let steps: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(60);
    std::fs::create_dir_all(&out)?;
    let blob = common::int8_blob();
    std::fs::write(out.join("model.blob"), &blob)?;
    let obs = common::episode(steps, 0.3);
    let mut log = String::new();
    for (t, frames) in common::episode_frames(&obs, 0).iter().enumerate() {
        for (k, f) in frames.iter().enumerate() {
            // 20 Hz steps; the frames of a step 100 µs apart, as a real bus spaces them.
            let ts = 1_700_000_000_000_000 + t as u64 * 50_000 + k as u64 * 100;
            write_line(&mut log, ts, "vcan0", f).map_err(|_| "format")?;
            log.push('\n');
        }
    }
    std::fs::write(out.join("episode.log"), log)?;
    let mut expected = String::new();
    for f in common::offline_detector_frames(&blob, &obs, 0) {
        for b in f.data() {
            write!(expected, "{b:02X}")?;
        }
        expected.push('\n');
    }
    std::fs::write(out.join("expected.txt"), expected)?;
    Ok(())
}
