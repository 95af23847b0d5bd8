//! A pipeline killed mid-run resumes to the results an uninterrupted run gives: the real
//! binary is started, killed (SIGKILL) as soon as its first round is on disk, and continued
//! with `--resume`; AUC_a, the alarm studies and the selection equal the uninterrupted run's.
//! A run staged as `--select-only`, then `--resume`, equals it as well, and a slice of the
//! protocol reloads that selection.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;

const CONFIG: &str = include_str!("data/tiny-pipeline.toml");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pipeline(cfg: &Path, run: &Path, data: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_host-trainer"));
    c.args([
        "pipeline",
        "--profile",
        "quick",
        "--task",
        "door",
        "--config",
    ])
    .arg(cfg)
    .arg("--run-dir")
    .arg(run)
    .arg("--data")
    .arg(data)
    .env("RAYON_NUM_THREADS", "1");
    c
}

/// Runs `c` and fails the test with its stderr unless it succeeds.
fn succeed(c: &mut Command) {
    let st = c.output().unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
}

/// Starts the pipeline of `c` and SIGKILLs it as soon as `ready` finds something on disk
/// (what it found is returned); fails if `what` never appears or the run ends first.
fn kill_when<T>(c: &mut Command, what: &str, mut ready: impl FnMut() -> Option<T>) -> T {
    let mut child = c
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let found = loop {
        if let Some(x) = ready() {
            break x;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "{what} never appeared"
        );
        if let Ok(Some(s)) = child.try_wait() {
            panic!("the run ended ({s}) before it could be killed");
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    found
}

/// `host-trainer status --json` of a run folder, as a user watching a run reads it.
fn status(run: &Path) -> serde_json::Value {
    let args = ["status", "--json", "--run-dir"].map(std::ffi::OsStr::new);
    let text = common::host_trainer(&[&args[..], &[run.as_os_str()]].concat());
    serde_json::from_str(&text).unwrap()
}

fn results(run: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(run.join("results.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn a_killed_pipeline_resumes_to_identical_results() {
    let root = tmp("ht-resume");
    let cfg = root.join("tiny.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let data = root.join("data");
    let whole = root.join("whole");
    succeed(&mut pipeline(&cfg, &whole, &data));

    let cut = root.join("cut");
    let first = cut.join("rounds/round00.json");
    kill_when(&mut pipeline(&cfg, &cut, &data), "round 0", || {
        first.exists().then_some(())
    });
    assert!(
        !cut.join("results.json").exists(),
        "killed too late: the run had finished"
    );
    assert!(!cut.join("rounds/round02.json").exists());
    // `status` reads the killed run as it stands: the selection and round 0, not finished.
    let st = status(&cut);
    assert_eq!(st["rounds"][0], 0);
    assert_eq!(st["finished"], false);
    assert_eq!(st["selection"], results(&whole)["selection"]);

    let kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&first).unwrap()).unwrap();
    succeed(pipeline(&cfg, &cut, &data).arg("--resume"));
    // Round 0 was reloaded, not recomputed: its wall times are the killed run's.
    let resumed = results(&cut);
    let round0: Vec<&serde_json::Value> = resumed["timings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["round"] == 0)
        .collect();
    let kept0: Vec<&serde_json::Value> = kept["timings"].as_array().unwrap().iter().collect();
    assert_eq!(round0, kept0);
    let (a, b) = (results(&whole), results(&cut));
    // Over a finished run's rounds, `status` gives the run's own summary.
    let w = status(&whole);
    assert_eq!(w["rounds"], serde_json::json!([0, 1, 2]));
    assert_eq!(w["finished"], true);
    assert_eq!(w["summary"], a["summary"]);
    for key in [
        "auc",
        "alarm",
        "episode_alarm",
        "selection",
        "round_seeds",
        "blob_thresholds",
    ] {
        assert_eq!(a[key], b[key], "{key} differs after resuming");
    }
    assert_eq!(
        a["auc"].as_array().map(Vec::len),
        b["auc"].as_array().map(Vec::len)
    );
    // A different configuration never resumes from these rounds.
    let other = root.join("other.toml");
    std::fs::write(&other, CONFIG.replace("max_epochs = 4", "max_epochs = 5")).unwrap();
    let st = pipeline(&other, &cut, &data)
        .arg("--resume")
        .output()
        .unwrap();
    assert!(!st.status.success());
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(err.contains("another configuration"), "{err}");

    // A round cut part-way resumes from the jobs it finished (`rounds/jobs/`): the run is
    // killed as soon as one job of round 1 is on disk.
    let mid = root.join("mid");
    let job_dir = mid.join("rounds/jobs");
    let saved = kill_when(&mut pipeline(&cfg, &mid, &data), "a job of round 1", || {
        std::fs::read_dir(&job_dir).ok().and_then(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .find(|n| n.starts_with("round01_") && n.ends_with(".json"))
        })
    });
    assert!(
        !mid.join("rounds/round01.json").exists(),
        "killed too late: round 1 had finished"
    );
    let job: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(job_dir.join(&saved)).unwrap()).unwrap();
    succeed(pipeline(&cfg, &mid, &data).arg("--resume"));
    let m = results(&mid);
    for key in [
        "auc",
        "alarm",
        "episode_alarm",
        "selection",
        "blob_thresholds",
    ] {
        assert_eq!(a[key], m[key], "{key} differs after resuming a cut round");
    }
    // The saved job was reloaded, not refitted: its wall time is the killed run's.
    let method = saved
        .trim_start_matches("round01_door_")
        .trim_end_matches(".json");
    let timing = (m["timings"].as_array().unwrap().iter())
        .find(|t| t["round"] == 1 && t["method"] == method)
        .unwrap_or_else(|| panic!("no round-1 timing of {method}"));
    assert_eq!(timing["train_seconds"], job["train_seconds"]);
    assert!(
        !job_dir.exists(),
        "a finished run leaves no job files behind"
    );

    // Selecting first (`--select-only`: normal episodes only, no round, no fault scored) and
    // evaluating later with `--resume` gives the uninterrupted run's results too.
    let staged = root.join("staged");
    succeed(pipeline(&cfg, &staged, &data).arg("--select-only"));
    assert!(staged.join("selection.csv").exists());
    assert!(staged.join("rounds/selection.json").exists());
    assert!(!staged.join("rounds/round00.json").exists());
    assert!(!staged.join("results.json").exists());
    assert!(!staged.join("auc_a.csv").exists());
    let st = status(&staged);
    assert_eq!(st["rounds"], serde_json::json!([]));
    assert_eq!(st["selection"], a["selection"]);
    succeed(pipeline(&cfg, &staged, &data).arg("--resume"));
    let c = results(&staged);
    for key in ["auc", "episode_alarm", "selection", "blob_thresholds"] {
        assert_eq!(a[key], c[key], "{key} differs after select-only + resume");
    }

    // A slice of the protocol (round 1 alone) reloads that selection instead of selecting
    // again, and its round equals the whole run's round 1.
    let slice = root.join("slice");
    std::fs::create_dir_all(slice.join("rounds")).unwrap();
    std::fs::copy(
        staged.join("rounds/selection.json"),
        slice.join("rounds/selection.json"),
    )
    .unwrap();
    succeed(pipeline(&cfg, &slice, &data).args([
        "--first-round",
        "1",
        "--rounds",
        "1",
        "--resume",
    ]));
    assert!(
        !slice.join("rounds/selection").exists(),
        "the slice selected again"
    );
    let d = results(&slice);
    assert_eq!(a["selection"], d["selection"]);
    let round1: Vec<&serde_json::Value> = (a["auc"].as_array().unwrap().iter())
        .filter(|e| e["round"] == 1)
        .collect();
    let sliced: Vec<&serde_json::Value> = d["auc"].as_array().unwrap().iter().collect();
    assert!(!round1.is_empty());
    assert_eq!(round1, sliced);
    std::fs::remove_dir_all(&root).unwrap();
}
