//! Issue 11, item 4: every numeric flag of firmware-sim is checked by clap. NaN, infinities,
//! zero periods and counts, and values past a flag's bound are usage errors (exit code 2, the
//! flag named), never silently ignored (`--threshold NaN` was) or an abort (`--rates inf`
//! asked for an unbounded allocation).

mod common;

use std::process::Command;

fn firmware_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .expect("firmware-sim runs")
}

struct Files {
    blob: String,
    log: String,
}

impl Files {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir();
        let blob = dir.join(format!("fw-cli-{tag}-{}.blob", std::process::id()));
        let log = dir.join(format!("fw-cli-{tag}-{}.log", std::process::id()));
        std::fs::write(&blob, common::int8_blob()).unwrap();
        let mut text = String::new();
        for f in common::episode_frames(&common::episode(6, 0.0), 0).concat() {
            detector_core::can::candump::write_line(&mut text, 1_700_000_000_000_000, "vcan0", &f)
                .unwrap();
            text.push('\n');
        }
        std::fs::write(&log, text).unwrap();
        Self {
            blob: blob.display().to_string(),
            log: log.display().to_string(),
        }
    }
}

impl Drop for Files {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.blob);
        let _ = std::fs::remove_file(&self.log);
    }
}

fn assert_usage_error(args: &[&str], flag: &str) {
    let out = firmware_sim(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {out:?}");
    assert!(
        err.contains("invalid value") && err.contains(flag),
        "{args:?}: {err}"
    );
}

#[test]
fn threshold_must_be_finite() {
    let f = Files::new("threshold");
    let offline = |threshold| {
        [
            "offline",
            "--blob",
            f.blob.as_str(),
            "--log",
            f.log.as_str(),
            "--threshold",
            threshold,
        ]
    };
    for bad in ["NaN", "nan", "inf", "-inf", "infinity", "1e39", "x"] {
        assert_usage_error(&offline(bad), "--threshold");
        assert_usage_error(
            &["run", "--blob", &f.blob, "--threshold", bad],
            "--threshold",
        );
    }
    // A finite one is used.
    let out = firmware_sim(&offline("-0.25"));
    assert!(out.status.success(), "{out:?}");
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 6);
}

#[test]
fn run_periods_timeouts_and_counts_must_be_meaningful() {
    let f = Files::new("run");
    let cases: &[(&str, &[&str])] = &[
        ("--status-period-ms", &["0", "-1", "86400001", "1.5"]),
        ("--step-timeout-ms", &["0", "99999999999"]),
        ("--silence-timeout-ms", &["0"]),
        ("--max-steps", &["0"]),
        ("--idle-exit-ms", &["0"]),
        ("--max-clients", &["0", "5000"]),
        ("--handshake-timeout-ms", &["0"]),
        ("--write-timeout-ms", &["0"]),
        ("--idle-timeout-ms", &["-5", "86400001"]),
        ("--min-steps-between-resets", &["0", "70000"]),
        ("--resync-after-late", &["256", "-1"]),
        ("--alarm-reset", &["never"]),
    ];
    for (flag, values) in cases {
        for v in *values {
            assert_usage_error(&["run", "--blob", &f.blob, flag, v], flag);
        }
    }
    for (flag, values) in &cases[9..] {
        for v in *values {
            assert_usage_error(
                &["offline", "--blob", &f.blob, "--log", &f.log, flag, v],
                flag,
            );
        }
    }
}

#[test]
fn bench_rates_and_sizes_must_be_finite_and_bounded() {
    let f = Files::new("bench");
    for bad in [
        "inf", "NaN", "0", "-8000", "1e300", "8000,inf", "", "20000000",
    ] {
        assert_usage_error(&["bench", "--blob", &f.blob, "--rates", bad], "--rates");
    }
    for (flag, bad) in [
        ("--trial-ms", "0"),
        ("--trial-ms", "600001"),
        ("--latency-steps", "0"),
        ("--latency-steps", "1000001"),
        ("--pace-us", "10000001"),
    ] {
        assert_usage_error(&["bench", "--blob", &f.blob, flag, bad], flag);
    }
}

#[test]
fn bench_refuses_bad_inputs_as_a_library_too() {
    use firmware_sim::bench::{run_bench, BenchError};
    use std::time::Duration;
    let blob = common::int8_blob();
    let second = Duration::from_secs(1);
    for (rates, trial, steps) in [
        (vec![f64::INFINITY], second, 10),
        (vec![f64::NAN], second, 10),
        (vec![0.0], second, 10),
        (vec![8000.0], Duration::ZERO, 10),
        (vec![8000.0], second, 0),
        (vec![], second, 10),
        (vec![5e6], Duration::from_secs(60), 10), // 3e8 frames planned
    ] {
        match run_bench(&blob, &rates, trial, steps, Duration::ZERO) {
            Err(BenchError::Invalid(why)) => assert!(!why.is_empty()),
            other => panic!("{rates:?} {trial:?} {steps}: {other:?}"),
        }
    }
}
