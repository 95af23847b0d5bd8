//! What the integration tests that run the real binary share.

use std::ffi::OsStr;
use std::process::Command;

/// Runs `host-trainer` with `args` (candle on one thread), fails the test with its stderr
/// unless it succeeds, and returns its stdout.
pub fn host_trainer(args: &[&OsStr]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}
