//! Fixtures shared by the firmware-sim integration tests: a synthetic detector and episode, and
//! the detector frames detector-core computes offline for it.
#![allow(dead_code)]

use detector_core::blob::{Activation, OutputHead};
use detector_core::can::{
    quantize_observation, step_messages, DetectorOutputRepr, Message, RawFrame,
};
use detector_core::owned::{random_inputs, FloatMlp, OwnedModel};
use detector_core::{Detector, Observation, RewardEncoder, OBS_DIM};

/// A 19→64→64→2 int8 blob with a threshold in the middle of its rewards.
pub fn int8_blob() -> Vec<u8> {
    let mlp = FloatMlp::random(OBS_DIM, &[64, 64], Activation::Elu, 21);
    OwnedModel::quantize_int8(
        &mlp,
        0xF1F0,
        OutputHead::Beta,
        &random_inputs(OBS_DIM, 256, 22),
    )
    .unwrap()
    .with_alarm(3, 0.5)
    .to_bytes()
    .expect("valid synthetic blob")
}

/// A smooth synthetic episode of `steps` observations.
pub fn episode(steps: usize, phase: f32) -> Vec<Observation> {
    (0..steps)
        .map(|t| {
            let mut o = [0.0f32; OBS_DIM];
            for (i, v) in o.iter_mut().enumerate() {
                *v = 0.6 * ((t as f32) * 0.15 + i as f32 * 0.7 + phase).sin();
            }
            o
        })
        .collect()
}

/// The frames a sensor sends for an episode (counters from `first_counter`).
pub fn episode_frames(obs: &[Observation], first_counter: u8) -> Vec<Vec<RawFrame>> {
    obs.iter()
        .enumerate()
        .map(|(t, o)| {
            let counter = first_counter.wrapping_add(t as u8);
            step_messages(counter, t == 0, o)
                .iter()
                .map(|m| m.to_raw())
                .collect()
        })
        .collect()
}

/// The detector frames detector-core computes offline for the episode.
pub fn offline_detector_frames(
    blob: &[u8],
    obs: &[Observation],
    first_counter: u8,
) -> Vec<RawFrame> {
    let mut det = Detector::new(RewardEncoder::from_bytes(blob).expect("valid blob"));
    obs.iter()
        .enumerate()
        .map(|(t, o)| {
            let r = det.step(Some(&quantize_observation(o)[..]));
            Message::DetectorOutput(DetectorOutputRepr {
                counter: first_counter.wrapping_add(t as u8),
                reward: r.reward,
                window_mean: r.window_mean,
                state: r.state,
                alarm_latched: r.alarm_latched,
                missing: 0,
            })
            .to_raw()
        })
        .collect()
}

/// SplitMix64, for seeded link faults.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn chance(&mut self, p: f64) -> bool {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 > 1.0 - p
    }
}

/// An f32 blob whose reward is exactly the first observation value (IMU node 4's x position,
/// as CAN quantizes it): a 19→2 identity layer with the Normal head; window 3, alarm below 0.5.
pub fn identity_blob() -> Vec<u8> {
    let mut mlp = FloatMlp::random(OBS_DIM, &[], Activation::Identity, 0);
    mlp.norm_mean = vec![0.0; OBS_DIM];
    mlp.norm_std = vec![1.0; OBS_DIM];
    let l = &mut mlp.layers[0];
    l.weights = vec![0.0; 2 * OBS_DIM];
    l.weights[0] = 1.0;
    l.bias = vec![0.0; 2];
    OwnedModel::from_f32(&mlp, 0x1D, OutputHead::Normal)
        .with_alarm(3, 0.5)
        .to_bytes()
        .expect("valid identity blob")
}

/// The six frames of one step whose identity-blob reward is `reward`.
pub fn reward_step(counter: u8, episode_start: bool, reward: f32) -> Vec<RawFrame> {
    let mut o = [0.0f32; OBS_DIM];
    o[0] = reward;
    step_messages(counter, episode_start, &o)
        .iter()
        .map(|m| m.to_raw())
        .collect()
}

/// Decodes a detector frame.
pub fn decode(frame: &RawFrame) -> DetectorOutputRepr {
    use embedded_can::Frame;
    match Message::parse(detector_core::can::ids::DETECTOR_OUTPUT, frame.data()) {
        Ok(Message::DetectorOutput(o)) => o,
        other => panic!("not a detector frame: {other:?}"),
    }
}
