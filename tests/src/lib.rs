//! Shared fixtures for the workspace-level tests.
//!
//! [`can_vectors`] is the set of frames the Rust codec emits, with the physical value of every
//! DBC signal as the Rust codec reads them back. Two independent decoders check them against
//! `can/avril.dbc`: the Rust test `tests/dbc.rs` (through `can-dbc`) and the Python test
//! `tools/tests/test_dbc.py` (through cantools), which gets them from the `can-vectors` binary.

use std::collections::BTreeMap;

use detector_core::can::{
    DetectorOutputRepr, ImuRepr, Message, StatusRepr, StepMarkerRepr, TargetRepr,
};
use detector_core::DetectorState;

/// One emitted frame and the physical value of each of its DBC signals.
#[derive(Debug, Clone)]
pub struct CanVector {
    /// Standard CAN id.
    pub id: u16,
    /// The data bytes the codec emitted.
    pub data: Vec<u8>,
    /// DBC signal name → physical value, as the Rust codec parses `data`.
    pub signals: BTreeMap<&'static str, f64>,
}

impl CanVector {
    /// One JSON object per line, for the Python side.
    pub fn to_json(&self) -> serde_json::Value {
        let hex: String = self.data.iter().map(|b| format!("{b:02X}")).collect();
        serde_json::json!({ "id": self.id, "data": hex, "signals": self.signals })
    }
}

fn vector(message: Message) -> CanVector {
    let mut data = [0u8; 8];
    let (id, len) = message.emit(&mut data);
    let data = data[..len].to_vec();
    let parsed = Message::parse(id, &data).expect("the codec parses what it emits");
    let b = |v: bool| if v { 1.0 } else { 0.0 };
    let mut s = BTreeMap::new();
    match parsed {
        Message::StepMarker(m) => {
            s.insert("Counter", f64::from(m.counter));
            s.insert("EpisodeStart", b(m.episode_start));
        }
        Message::Imu { repr, .. } => {
            s.insert("Counter", f64::from(repr.counter));
            for (name, v) in ["PositionX", "PositionY", "PositionZ"]
                .iter()
                .zip(repr.position)
            {
                s.insert(name, f64::from(v));
            }
            s.insert("AngularVelocity", f64::from(repr.angular_velocity));
        }
        Message::Target(t) => {
            s.insert("Counter", f64::from(t.counter));
            for (name, v) in ["RelativeX", "RelativeY", "RelativeZ"]
                .iter()
                .zip(t.relative_position)
            {
                s.insert(name, f64::from(v));
            }
            s.insert("Tracked", b(t.tracked));
        }
        Message::DetectorOutput(o) => {
            s.insert("Counter", f64::from(o.counter));
            s.insert("Reward", f64::from(o.reward.unwrap_or(0.0)));
            s.insert("WindowMean", f64::from(o.window_mean.unwrap_or(0.0)));
            s.insert("State", f64::from(o.state as u8));
            s.insert("AlarmLatched", b(o.alarm_latched));
            s.insert("RewardValid", b(o.reward.is_some()));
            s.insert("WindowValid", b(o.window_mean.is_some()));
            s.insert("MissingFrames", f64::from(o.missing));
        }
        Message::Status(st) => {
            s.insert("ModelId", f64::from(st.model_id));
            s.insert("BadFrames", f64::from(st.bad));
            s.insert("MissingFrames", f64::from(st.missing));
            s.insert("LateFrames", f64::from(st.late));
        }
    }
    CanVector {
        id,
        data,
        signals: s,
    }
}

/// A deterministic sequence in [−1, 1) (no RNG crate needed for fixtures).
fn unit(i: u32) -> f32 {
    let x = i.wrapping_mul(2_654_435_761).rotate_left(13) ^ 0x9E37_79B9;
    (x % 20_001) as f32 / 10_000.0 - 1.0
}

/// Every frame kind, edge values (saturation, sign, wrap) and pseudo-random values.
pub fn can_vectors() -> Vec<CanVector> {
    let mut v = Vec::new();
    for (counter, start) in [(0u8, true), (1, false), (255, false), (128, true)] {
        v.push(vector(Message::StepMarker(StepMarkerRepr {
            counter,
            episode_start: start,
        })));
    }
    for i in 0..40u32 {
        let node = (i % 4) as u8;
        let scale = if i % 10 == 9 { 3.0 } else { 1.5 }; // every tenth saturates
        let repr = ImuRepr {
            counter: (i * 37) as u8,
            position: [scale * unit(i), scale * unit(i + 100), 0.8 + unit(i + 200)],
            angular_velocity: if i % 10 == 9 {
                -40.0
            } else {
                3.0 * unit(i + 300)
            },
        };
        v.push(vector(Message::Imu { node, repr }));
    }
    for i in 0..12u32 {
        let t = TargetRepr {
            counter: (i * 11) as u8,
            relative_position: [unit(i + 400), 0.5 * unit(i + 500), 0.3 * unit(i + 600)],
            tracked: i % 5 != 4,
        };
        v.push(vector(Message::Target(t)));
    }
    let states = [
        DetectorState::WarmingUp,
        DetectorState::Normal,
        DetectorState::Alarm,
        DetectorState::Degraded,
    ];
    for (i, state) in states.iter().cycle().take(12).enumerate() {
        let i = i as u32;
        let degraded = *state == DetectorState::Degraded;
        let out = DetectorOutputRepr {
            counter: (i * 23) as u8,
            reward: (!degraded).then(|| 0.5 + 0.5 * unit(i + 700)),
            window_mean: (*state == DetectorState::Normal || *state == DetectorState::Alarm)
                .then(|| 0.5 + 0.5 * unit(i + 800)),
            state: *state,
            alarm_latched: i.is_multiple_of(3),
            missing: if degraded { (i * 7) as u8 & 0x3F } else { 0 },
        };
        v.push(vector(Message::DetectorOutput(out)));
    }
    v.push(vector(Message::DetectorOutput(DetectorOutputRepr {
        counter: 1,
        reward: Some(-9.0),
        window_mean: Some(9.0),
        state: DetectorState::Alarm,
        alarm_latched: true,
        missing: 0,
    })));
    for (id, bad, missing, late) in [
        (0u32, 0u32, 0u32, 0u32),
        (0xDEAD_BEEF, 3, 70_000, 12),
        (42, 65_535, 1, 65_536),
    ] {
        v.push(vector(Message::Status(StatusRepr::saturating(
            id, bad, missing, late,
        ))));
    }
    v
}
