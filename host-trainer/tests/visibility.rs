//! `host-trainer visibility` end to end: a small SAC collection of the paper's protocol, every
//! faulty episode replayed bit for bit, and the files and JSON a user reads; a missing
//! collection is a clear error.

use std::path::Path;
use std::process::{Command, Output};

fn host_trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap()
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn replays_a_collection_and_writes_its_folder() {
    let dir = std::env::temp_dir().join(format!("ht-visibility-{}", std::process::id()));
    let data = dir.join("data");
    let out = dir.join("vis");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    ok(&host_trainer(&[
        "collect",
        "--task",
        "door",
        "--episodes",
        "2",
        "--controller",
        "sac",
        "--out",
        &s(&data),
    ]));
    let run = host_trainer(&[
        "visibility",
        "--data",
        &s(&data),
        "--task",
        "door",
        "--out",
        &s(&out),
        "--json",
    ]);
    ok(&run);
    let report: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&run.stdout).trim()).unwrap();
    let summaries = report["summaries"].as_array().unwrap();
    let kinds: Vec<&str> = summaries
        .iter()
        .map(|k| k["fault"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["stuck_at_zero", "stuck_at_constant"]);
    for k in summaries {
        assert_eq!(k["n"], 2);
        assert_eq!(k["reproduced"], 2, "{k}");
    }
    assert!(report["detection"].as_array().unwrap().is_empty());
    let csv = std::fs::read_to_string(out.join("visibility.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4);
    assert!(csv.starts_with("task,fault,seed,joints,injection_step,reproduced,"));
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(saved, report);
    assert!(std::fs::read_to_string(out.join("summary.txt"))
        .unwrap()
        .contains("stuck_at_constant"));

    // A folder without the normal set names the file it looked for.
    let missing = host_trainer(&[
        "visibility",
        "--data",
        &s(&dir.join("nowhere")),
        "--out",
        &s(&out),
    ]);
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("door_normal.safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
