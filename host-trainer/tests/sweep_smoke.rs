//! `host-trainer sweep` end to end on a tiny pipeline run (scripted controller, Door, one
//! round, a handful of episodes): sweep.csv, sweep.json and one figure per swept kind land in
//! the run folder, every AUC_a and detection share is in [0, 1], and the point at the swept
//! kind's default value — the run's own faulty set — gives the run's AUC_a for every method,
//! which holds only if the sweep refits exactly the pipeline's methods.

use std::path::{Path, PathBuf};

mod common;
use common::host_trainer as run;

/// The resume test's tiny run, one round, on partial torque loss alone.
fn run_config() -> String {
    include_str!("data/tiny-pipeline.toml")
        .replace("rounds = 3", "rounds = 1")
        .replace(
            "controller = \"scripted\"",
            "controller = \"scripted\"\nfaults = [\"partial_torque_loss\"]\ndevelopment_faults = []",
        )
}

// The default gain (0.5) with the run's episode count is the run's set; the other axes get
// two episodes at one value each.
const SWEEP_CONFIG: &str = r#"
[[axis]]
kind = "partial_torque_loss"
param = "gain"
values = [0.5]
"#;

const SWEEP_OTHERS: &str = r#"
episodes = 2
[[axis]]
kind = "torque_offset"
param = "offset_nm"
values = [10]
[[axis]]
kind = "actuation_delay"
param = "delay_physics_steps"
values = [50]
[[axis]]
kind = "joint_friction"
param = "viscous"
values = [25]
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sweep(root: &Path, run_dir: &Path, text: &str, name: &str) -> serde_json::Value {
    let cfg = root.join(name);
    std::fs::write(&cfg, text).unwrap();
    let out = run(&[
        "sweep".as_ref(),
        "--config".as_ref(),
        cfg.as_os_str(),
        "--run-dir".as_ref(),
        run_dir.as_os_str(),
        "--json".as_ref(),
    ]);
    // --json prints the rows last, after the report.
    let at = out.find("\n[").expect("JSON rows on stdout");
    serde_json::from_str(&out[at..]).unwrap()
}

fn in_unit(v: &serde_json::Value) -> bool {
    v.as_f64().is_some_and(|x| (0.0..=1.0).contains(&x))
}

#[test]
fn a_sweep_over_a_tiny_run_writes_its_table_and_figures() {
    let root = tmp("ht-sweep");
    let cfg = root.join("run.toml");
    std::fs::write(&cfg, run_config()).unwrap();
    let run_dir = root.join("run");
    run(&[
        "pipeline".as_ref(),
        "--profile".as_ref(),
        "quick".as_ref(),
        "--task".as_ref(),
        "door".as_ref(),
        "--config".as_ref(),
        cfg.as_os_str(),
        "--run-dir".as_ref(),
        run_dir.as_os_str(),
    ]);
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("results.json")).unwrap())
            .unwrap();

    let rows = sweep(&root, &run_dir, SWEEP_CONFIG, "default.toml");
    let rows = rows.as_array().unwrap();
    let methods = results["config"]["protocol"]["methods"].as_array().unwrap();
    assert_eq!(rows.len(), methods.len(), "one row per method");
    for r in rows {
        let run_auc = results["auc"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["method"] == r["method"] && e["joints"] == "all")
            .map(|e| e["auc_a"].as_f64().unwrap());
        let swept = r["auc_a"]["mean"].as_f64();
        assert_eq!(
            swept, run_auc,
            "{}: the run's set, the run's AUC_a",
            r["method"]
        );
        // The same set's operating points, over all faulty episodes and over those that
        // failed the task (null where none failed), are the run's too.
        for (key, run_key) in [
            ("detected_at_episode_far", "detected_within_horizon"),
            (
                "failed_detected_at_episode_far",
                "failed_detected_within_horizon",
            ),
        ] {
            let points = r[key].as_array().unwrap();
            assert_eq!(points.len(), 2, "{key}: 1 % and 5 %");
            for d in points {
                let run_e = results["episode_alarm"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|e| {
                        e["method"] == r["method"]
                            && e["target_episode_far"] == d[0]
                            && e["shape"] == "constant"
                    })
                    .expect("the run's operating point");
                assert_eq!(d[1], run_e[run_key], "{} {key}", r["method"]);
            }
        }
    }

    let rows = sweep(&root, &run_dir, SWEEP_OTHERS, "others.toml");
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 3 * methods.len());
    for r in rows {
        assert_eq!(r["episodes"], 2);
        if !r["auc_a"].is_null() {
            assert!(in_unit(&r["auc_a"]["mean"]), "{r}");
        }
        assert!(
            in_unit(&r["detected_per_step"]) && in_unit(&r["task_success"]),
            "{r}"
        );
        for d in r["detected_at_episode_far"].as_array().unwrap() {
            assert!(in_unit(&d[1]), "{r}");
        }
    }
    assert!(rows.iter().any(|r| !r["auc_a"].is_null()));

    let csv = std::fs::read_to_string(run_dir.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..7],
        ["kind", "param", "value", "task", "method", "rounds", "auc_a"]
    );
    let body: Vec<&str> = lines.collect();
    assert_eq!(body.len(), rows.len());
    for line in &body {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len(), "{line}");
        for v in f[6..].iter().filter(|v| !v.is_empty()) {
            let x: f64 = v.parse().unwrap();
            assert!(x.is_finite() && x >= 0.0, "{line}");
        }
    }
    for kind in ["torque_offset", "actuation_delay", "joint_friction"] {
        let svg = std::fs::read_to_string(run_dir.join(format!("sweep_{kind}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("AUC_a"), "{kind}");
        assert!(run_dir.join(format!("sweep_{kind}.png")).exists(), "{kind}");
    }
    assert!(run_dir.join("sweep.json").exists() && run_dir.join("sweep.txt").exists());
    // Each set's episodes are on disk, one file per task × point.
    let files = std::fs::read_dir(run_dir.join("sweep_data"))
        .unwrap()
        .count();
    assert_eq!(files, 4);
    std::fs::remove_dir_all(&root).unwrap();
}
