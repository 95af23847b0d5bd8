//! A detector that reads the motion state [o_t, o_t − o_{t−1}] (`InputKind::ObservationDelta`)
//! through the firmware: each episode's first step, and the first complete step after a
//! degraded one, has a zero difference; every other step's difference is taken on the
//! observations as decoded from CAN, exactly as the trainer's `episode_states` builds them.

mod common;

use std::process::Command;
use std::time::Instant;

use common::{episode, episode_frames};
use detector_core::blob::{Activation, InputKind, OutputHead};
use detector_core::can::detector_output::quantize_reward;
use detector_core::can::{ids, quantize_observation, Message, RawFrame};
use detector_core::owned::{episode_states, FloatMlp, OwnedModel};
use detector_core::{DetectorState, Observation, RewardEncoder, OBS_DIM};
use embedded_can::Frame;
use firmware_sim::firmware::{Firmware, FirmwareConfig};

const STATE: usize = 2 * OBS_DIM;

/// A 38→64→64→2 int8 blob calibrated on the states of a few synthetic episodes.
fn delta_blob() -> Vec<u8> {
    let mlp = FloatMlp::random(STATE, &[64, 64], Activation::Elu, 31);
    let calib: Vec<f32> = (0..4)
        .flat_map(|k| episode_states(InputKind::ObservationDelta, &episode(30, k as f32)))
        .collect();
    OwnedModel::quantize_int8(&mlp, 0xD17A, OutputHead::Beta, &calib)
        .unwrap()
        .with_input_kind(InputKind::ObservationDelta)
        .with_alarm(3, 0.5)
        .to_bytes()
        .expect("valid synthetic blob")
}

/// The decoded detector frames (counter, state, reward) the firmware sends for `frames`.
fn run(blob: &[u8], frames: &[RawFrame]) -> Vec<(u8, DetectorState, Option<f32>)> {
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(blob).unwrap(),
        FirmwareConfig::default(),
    );
    let now = Instant::now();
    let mut out: Vec<RawFrame> = frames.iter().filter_map(|f| fw.on_frame(f, now)).collect();
    out.extend(fw.flush_step());
    out.iter()
        .map(|f| match Message::parse(ids::DETECTOR_OUTPUT, f.data()) {
            Ok(Message::DetectorOutput(o)) => (o.counter, o.state, o.reward),
            other => panic!("not a detector frame: {other:?}"),
        })
        .collect()
}

/// The host's rewards for one episode, as CAN carries them.
fn host_rewards(enc: &RewardEncoder<'_>, obs: &[Observation]) -> Vec<f32> {
    let decoded: Vec<Observation> = obs.iter().map(quantize_observation).collect();
    episode_states(InputKind::ObservationDelta, &decoded)
        .chunks_exact(STATE)
        .map(|s| quantize_reward(enc.infer(s).unwrap().reward))
        .collect()
}

#[test]
fn each_episode_starts_with_a_zero_difference() {
    let blob = delta_blob();
    let enc = RewardEncoder::from_bytes(&blob).unwrap();
    let (a, b) = (episode(12, 0.0), episode(12, 2.0));
    // Two episodes back to back; the second's step marker says episode start.
    let frames: Vec<RawFrame> = episode_frames(&a, 0)
        .into_iter()
        .chain(episode_frames(&b, 12))
        .flatten()
        .collect();
    let got: Vec<f32> = run(&blob, &frames)
        .iter()
        .map(|(_, _, r)| r.unwrap())
        .collect();
    let want: Vec<f32> = host_rewards(&enc, &a)
        .into_iter()
        .chain(host_rewards(&enc, &b))
        .collect();
    assert_eq!(got, want);
    // The test can tell: a difference across the episode boundary scores otherwise.
    let across = enc
        .infer_observation(
            &quantize_observation(&b[0]),
            Some(&quantize_observation(&a[11])),
        )
        .unwrap()
        .reward;
    assert_ne!(quantize_reward(across), got[12]);
}

#[test]
fn a_lost_step_makes_the_next_one_a_warm_up_step() {
    let blob = delta_blob();
    let enc = RewardEncoder::from_bytes(&blob).unwrap();
    let obs = episode(10, 1.0);
    let mut steps = episode_frames(&obs, 0);
    steps[4].remove(2); // step 4 loses an IMU frame
    let frames: Vec<RawFrame> = steps.into_iter().flatten().collect();
    let got = run(&blob, &frames);
    assert_eq!(got[4].1, DetectorState::Degraded);
    let host = host_rewards(&enc, &obs);
    // Before the gap: the host's rewards.
    for t in 0..4 {
        assert_eq!(got[t].2, Some(host[t]), "step {t}");
    }
    // After it, the state restarts at step 5: zero difference there, o_6 − o_5 next.
    let restarted = host_rewards(&enc, &obs[5..]);
    for t in 5..10 {
        assert_eq!(got[t].2, Some(restarted[t - 5]), "step {t}");
    }
    assert_ne!(restarted[0], host[5]);
}

#[test]
fn inspect_prints_the_input_kind() {
    let blob = std::env::temp_dir().join(format!("fw-delta-{}.blob", std::process::id()));
    std::fs::write(&blob, delta_blob()).unwrap();
    let out = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .arg("inspect")
            .arg(&blob)
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{o:?}");
        String::from_utf8(o.stdout).unwrap()
    };
    let json: serde_json::Value = serde_json::from_str(&out(&["--json"])).unwrap();
    assert_eq!(json["input_kind"], "observation+delta");
    assert_eq!(json["dims"], serde_json::json!([38, 64, 64, 2]));
    assert!(out(&[]).contains("input observation+delta (38 values), int8 MLP [38, 64, 64, 2]"));

    // A format-2 blob (the same payload without the input kind byte) is refused by version.
    let v4 = delta_blob();
    let payload = &v4[17..];
    let mut v2 = b"AVRD\x02\x00\x00\x00".to_vec();
    v2.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    v2.extend_from_slice(&detector_core::blob::crc32(payload).to_le_bytes());
    v2.extend_from_slice(payload);
    std::fs::write(&blob, v2).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .arg("inspect")
        .arg(&blob)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&blob);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("blob format version 2 is not supported (this build reads 4)"),
        "{err}"
    );
}
