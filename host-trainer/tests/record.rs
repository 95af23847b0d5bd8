//! `host-trainer record` drives the shipped SAC policy and writes what an end-to-end test
//! replays: a candump log of the sensor frames (6 per control step) and the episode file.

use std::process::Command;

fn record(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .arg("record")
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap()
}

/// The episode both recordings of the determinism check make: seed 7, joint 2 stuck at zero
/// from step 3.
const FAULTY_DOOR: &[&str] = &[
    "--task",
    "door",
    "--seed",
    "7",
    "--fault",
    "stuck-at-zero",
    "--joints",
    "2",
    "--start-step",
    "3",
];

#[test]
fn records_a_faulty_sac_episode_as_candump_and_episode_file() {
    let dir = std::env::temp_dir().join(format!("ht-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("door.log");
    let eps = dir.join("door.safetensors");
    let out = record(
        &[
            FAULTY_DOOR,
            &[
                "--candump",
                log.to_str().unwrap(),
                "--out",
                eps.to_str().unwrap(),
                "--json",
            ],
        ]
        .concat(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(line["seed"], 7);
    assert_eq!(line["fault"], "stuck_at_zero");
    let steps = line["steps"].as_u64().unwrap() as usize;
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(
        text.lines().count(),
        6 * steps,
        "one marker and five IMU frames per step"
    );
    let set = host_trainer::dataset::read_episodes(&eps).unwrap();
    let recorded = set.episodes();
    assert_eq!(recorded.len(), 1);
    assert!(!recorded[0].is_normal());
    // The same seed records the same frames (timestamps aside).
    let again = dir.join("again.log");
    let out = record(&[FAULTY_DOOR, &["--candump", again.to_str().unwrap()]].concat());
    assert!(out.status.success());
    let frames = |t: &str| -> Vec<String> {
        t.lines()
            .map(|l| l.split_once(' ').map_or("", |(_, f)| f).to_string())
            .collect()
    };
    assert_eq!(
        frames(&text),
        frames(&std::fs::read_to_string(&again).unwrap())
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_arguments_are_refused_with_the_reason() {
    let out = record(&[
        "--task",
        "door",
        "--fault",
        "stuck-at-zero",
        "--joints",
        "9",
        "--candump",
        "x.log",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("joint 9"));
    let out = record(&[
        "--task",
        "door",
        "--fault",
        "stuck-at-zero",
        "--candump",
        "x.log",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--joints"));
    let out = record(&["--task", "door"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to write"));
    let out = record(&[
        "--task",
        "door",
        "--fault",
        "bogus",
        "--joints",
        "1",
        "--candump",
        "x.log",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown fault kind"));
}

#[test]
fn realistic_sensor_adds_noise_to_what_the_sensor_sends_not_to_the_motion() {
    let dir = std::env::temp_dir().join(format!("ht-record-sensor-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let episode = |sensor: &str| {
        let path = dir.join(format!("{sensor}.safetensors"));
        let args = ["--task", "lift", "--seed", "11", "--horizon", "20"];
        let out = record(
            &[
                &args[..],
                &["--sensor", sensor, "--out", path.to_str().unwrap()],
            ]
            .concat(),
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let set = host_trainer::dataset::read_episodes(&path).unwrap();
        set.episodes()[0].clone()
    };
    let clean = episode("clean");
    let noisy = episode("realistic");
    // The controller does not read the external sensor: the same seed moves the same way.
    assert_eq!(clean.actions, noisy.actions);
    assert_eq!(clean.exo.len(), noisy.exo.len());
    let diffs: Vec<f32> = clean
        .exo
        .iter()
        .zip(&noisy.exo)
        .flat_map(|(c, n)| c.iter().zip(n).map(|(c, n)| (c - n).abs()))
        .collect();
    let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
    // White noise of 2 mm / 0.01 rad/s plus a per-episode bias of σ 0.002: millimetres, not
    // zero and not metres.
    assert!(mean > 1e-4 && mean < 2e-2, "mean |noise| {mean}");
    std::fs::remove_dir_all(&dir).unwrap();
}
