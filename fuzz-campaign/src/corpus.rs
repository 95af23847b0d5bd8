//! The real seeds: the shipped detector blobs (every scheme), synthetic blobs of the shapes
//! and options the shipped ones do not cover, realistic observations, socketcand lines and a
//! candump log, all built with detector-core's and can-link's own emitters.

use std::sync::OnceLock;

use detector_core::blob::{Activation, InputKind, ModelBlob, OutputHead};
use detector_core::can::{
    candump, step_messages, DetectorOutputRepr, Message, RawFrame, StatusRepr,
};
use detector_core::owned::{episode_states, random_inputs, FloatMlp, OwnedModel, WeightScales};
use detector_core::{DetectorState, Observation, OBS_DIM};
use embedded_can::{ExtendedId, Frame};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The blobs in `models/detector/`, embedded at build time.
pub const SHIPPED_BLOBS: [(&str, &[u8]); 8] = [
    (
        "door_f32",
        include_bytes!("../../models/detector/door_f32.blob"),
    ),
    (
        "door_int8",
        include_bytes!("../../models/detector/door_int8.blob"),
    ),
    (
        "door_int8_per_tensor",
        include_bytes!("../../models/detector/door_int8_per_tensor.blob"),
    ),
    (
        "door_int16x8",
        include_bytes!("../../models/detector/door_int16x8.blob"),
    ),
    (
        "lift_f32",
        include_bytes!("../../models/detector/lift_f32.blob"),
    ),
    (
        "lift_int8",
        include_bytes!("../../models/detector/lift_int8.blob"),
    ),
    (
        "lift_int8_per_tensor",
        include_bytes!("../../models/detector/lift_int8_per_tensor.blob"),
    ),
    (
        "lift_int16x8",
        include_bytes!("../../models/detector/lift_int16x8.blob"),
    ),
];

/// One seed blob: its bytes and its contents in editable form.
#[derive(Debug, Clone)]
pub struct SeedBlob {
    /// Where it comes from.
    pub name: String,
    /// The sealed blob.
    pub bytes: Vec<u8>,
    /// The same model, owned (for field-aware edits).
    pub model: OwnedModel,
}

/// The model of a parsed blob, owned.
pub fn owned_from_blob(blob: &ModelBlob<'_>) -> OwnedModel {
    let m = &blob.meta;
    let floats = |b: &[u8]| crate::targets::f32s(b).collect::<Vec<f32>>();
    OwnedModel {
        input_kind: m.input_kind,
        model_id: m.model_id,
        numeric: m.numeric,
        head: m.head,
        window_len: m.window_len,
        alarm_threshold: m.alarm_threshold,
        norm_mean: floats(m.norm_mean),
        norm_std: floats(m.norm_std),
        input_quant: m.input_quant,
        output_scale: m.output_scale,
        layers: blob
            .layers
            .iter()
            .map(|l| detector_core::owned::OwnedLayer {
                in_dim: l.in_dim,
                out_dim: l.out_dim,
                activation: l.activation,
                input_zero_point: l.input_zero_point,
                output_zero_point: l.output_zero_point,
                weights: l.weights.to_vec(),
                bias: l.bias.to_vec(),
                multiplier: l.multiplier.to_vec(),
                shift: l.shift.to_vec(),
                lut: l.lut.to_vec(),
            })
            .collect(),
    }
}

/// Synthetic models: every numeric scheme with both input kinds, both heads, every
/// activation, 1 to 4 layers and widths up to the 128 the device reserves.
fn synthetic_models() -> Vec<(String, OwnedModel)> {
    let shapes: [&[usize]; 5] = [&[], &[8], &[64, 64], &[128], &[16, 128, 32]];
    let activations = [
        Activation::Elu,
        Activation::Tanh,
        Activation::Relu,
        Activation::Identity,
    ];
    let mut out = Vec::new();
    let mut seed = 7u64;
    for (si, hidden) in shapes.iter().enumerate() {
        for (ai, act) in activations.iter().enumerate() {
            for kind in [
                InputKind::Observation,
                InputKind::ObservationDelta,
                InputKind::ObservationDelta2,
            ] {
                seed += 1;
                let head = if (si + ai) % 2 == 0 {
                    OutputHead::Beta
                } else {
                    OutputHead::Normal
                };
                let dim = kind.state_len();
                let mlp = FloatMlp::random(dim, hidden, *act, seed);
                let calib = random_inputs(dim, 48, seed);
                let tag = format!("{kind}-{act:?}-{hidden:?}-{head:?}");
                let window = 1 + (seed % 8) as u8;
                let threshold = if head == OutputHead::Beta { 0.5 } else { 0.0 };
                let models = [
                    ("f32", Ok(OwnedModel::from_f32(&mlp, seed as u32, head))),
                    (
                        "int8",
                        OwnedModel::quantize_int8(&mlp, seed as u32, head, &calib),
                    ),
                    (
                        "int8pt",
                        OwnedModel::quantize_int8_with(
                            &mlp,
                            seed as u32,
                            head,
                            &calib,
                            WeightScales::PerTensor,
                        ),
                    ),
                    (
                        "int16x8",
                        OwnedModel::quantize_int16x8(
                            &mlp,
                            seed as u32,
                            head,
                            &calib,
                            WeightScales::PerChannel,
                            if seed.is_multiple_of(2) { 1.0 } else { 4.0 },
                        ),
                    ),
                ];
                for (scheme, m) in models {
                    // Only one shape in three for the per-tensor variant: enough coverage.
                    if scheme == "int8pt" && !seed.is_multiple_of(3) {
                        continue;
                    }
                    // A random MLP is well formed; one that is not is simply no seed.
                    let Ok(m) = m else {
                        continue;
                    };
                    out.push((
                        format!("synthetic-{scheme}-{tag}"),
                        m.with_input_kind(kind).with_alarm(window, threshold),
                    ));
                }
            }
        }
    }
    // A model fed episode states (how the trainer calibrates a delta model).
    let kind = InputKind::ObservationDelta;
    let mlp = FloatMlp::random(kind.state_len(), &[64, 64], Activation::Elu, 99);
    let episode: Vec<Observation> = (0..64)
        .map(|t| std::array::from_fn(|i| 0.01 * (t * (i + 1)) as f32 - 0.3))
        .collect();
    let calib = episode_states(kind, &episode);
    if let Ok(m) = OwnedModel::quantize_int8(&mlp, 99, OutputHead::Beta, &calib) {
        out.push((
            "synthetic-int8-delta-episode".into(),
            m.with_input_kind(kind).with_alarm(3, 0.5),
        ));
    }
    out
}

/// Every seed blob: the shipped ones first, then the synthetic ones (all of them validate).
pub fn seed_blobs() -> &'static [SeedBlob] {
    static SEEDS: OnceLock<Vec<SeedBlob>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut seeds = Vec::new();
        for (name, bytes) in SHIPPED_BLOBS {
            // A shipped blob that no longer parses is itself worth knowing: it is skipped
            // here and `fuzz-campaign seeds` reports it.
            if let Ok(blob) = ModelBlob::parse(bytes) {
                seeds.push(SeedBlob {
                    name: name.into(),
                    bytes: bytes.to_vec(),
                    model: owned_from_blob(&blob),
                });
            }
        }
        for (name, model) in synthetic_models() {
            if let Ok(bytes) = model.to_bytes() {
                seeds.push(SeedBlob { name, bytes, model });
            }
        }
        seeds
    })
}

/// A plausible observation: joint positions within the arm's reach, joint rates of a few
/// rad/s, the target within half a metre (the ranges the frames carry without saturating).
pub fn realistic_observation(rng: &mut ChaCha8Rng) -> Observation {
    let mut o = [0.0f32; OBS_DIM];
    for (i, v) in o.iter_mut().enumerate() {
        *v = match i {
            0..12 => rng.random_range(-1.2..1.2),
            12..16 => rng.random_range(-3.0..3.0),
            _ => rng.random_range(-0.5..0.5),
        };
    }
    o
}

/// A small episode: successive observations that move smoothly.
pub fn episode(rng: &mut ChaCha8Rng, steps: usize) -> Vec<Observation> {
    let mut o = realistic_observation(rng);
    let mut out = Vec::with_capacity(steps);
    for _ in 0..steps {
        for v in o.iter_mut() {
            *v += rng.random_range(-0.02..0.02);
        }
        out.push(o);
    }
    out
}

/// A frame of the monitor's own output (detector or status), as a bus recording has them.
pub fn monitor_frame(rng: &mut ChaCha8Rng, counter: u8) -> RawFrame {
    if rng.random_bool(0.7) {
        Message::DetectorOutput(DetectorOutputRepr {
            counter,
            reward: Some(rng.random_range(0.0..1.0)),
            window_mean: Some(rng.random_range(0.0..1.0)),
            state: DetectorState::Normal,
            alarm_latched: rng.random_bool(0.1),
            missing: 0,
        })
        .to_raw()
    } else {
        Message::Status(StatusRepr::saturating(
            rng.random(),
            rng.random_range(0..4),
            rng.random_range(0..4),
            rng.random_range(0..4),
        ))
        .to_raw()
    }
}

/// A candump log of `steps` control steps as `sim-host run --candump` writes it: six sensor
/// frames per step, the monitor's output frame, now and then a status frame.
pub fn candump_log(rng: &mut ChaCha8Rng, steps: usize) -> String {
    let mut out = String::new();
    let mut ts: u64 = 1_700_000_000_000_000 + rng.random_range(0..1_000_000_000);
    let start: u8 = rng.random();
    for (t, o) in episode(rng, steps).iter().enumerate() {
        let counter = start.wrapping_add(t as u8);
        let mut frames: Vec<RawFrame> = step_messages(counter, t == 0, o)
            .iter()
            .map(|m| m.to_raw())
            .collect();
        frames.push(monitor_frame(rng, counter));
        for f in frames {
            ts += rng.random_range(50..400);
            let _ = candump::write_line(&mut out, ts, "vcan0", &f);
            out.push('\n');
        }
        ts += 50_000;
    }
    out
}

/// Handwritten candump lines of the forms a log may hold, valid and not: extended ids, remote
/// and CAN FD frames, python-can's direction suffix, fewer timestamp digits.
pub const CANDUMP_EXTRA: [&str; 10] = [
    "(1700000000.000000) vcan0 181#2AD007060FFA18FC",
    "(1700000000.123456) can1 1ABCDEF0#0102",
    "(0.5) vcan0 080#0101",
    "(1700000000.000001) vcan0 090# R",
    "(1700000000.000002) vcan0 123#R",
    "(1700000000.000003) vcan0 123##1112233",
    "(1700000000.000004) vcan0 7A0#EFBE000001000200 T",
    "  (1.000000)\tvcan0   185#11D20478EC010001  ",
    "(18446744073709.551615) vcan0 000#",
    "(1700000000.0000001) vcan0 1FFFFFFF#0011223344556677",
];

/// Real socketcand client lines: python-can's, with its lowercase unpadded bytes, and the
/// project's own `format_send`.
pub fn client_lines(rng: &mut ChaCha8Rng) -> Vec<String> {
    let mut lines: Vec<String> = [
        "< open vcan0 >",
        "< rawmode >",
        "< echo >",
        "< bcmmode >",
        "< controlmode >",
        "< send 181 8 2a d0 7 6 f fa 18 fc >",
        "< send 1ABCDEF0 0 >",
        "< send 080 2 1 1 >",
        "< send 7a0 8 ef be 0 0 1 0 2 0 >",
        "< open can0 >",
        "< add 1 0 123 8 11 22 33 44 55 66 77 88 >",
        "< filter 0 0 1 123 >",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for m in step_messages(
        rng.random(),
        rng.random_bool(0.5),
        &realistic_observation(rng),
    ) {
        let mut s = String::new();
        can_link::socketcand::protocol::format_send(&m.to_raw(), &mut s);
        lines.push(s);
    }
    if let Some(f) = ExtendedId::new(rng.random_range(0..0x2000_0000))
        .and_then(|id| RawFrame::new(id, &[1, 2, 3]))
    {
        let mut s = String::new();
        can_link::socketcand::protocol::format_send(&f, &mut s);
        lines.push(s);
    }
    lines
}

/// Real socketcand server lines: greeting, acknowledgements, errors and `format_frame`s.
pub fn server_lines(rng: &mut ChaCha8Rng) -> Vec<String> {
    let mut lines: Vec<String> = [
        "< hi >",
        "< ok >",
        "< echo >",
        "< error could not open bus >",
        "< frame 181 1700000000.000123 2AD007060FFA18FC >",
        "< frame 090 1.500000 0102 >",
        "< frame 1ABCDEF0 12.5 >",
        "< frame 123 1.000000 >",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let ts = rng.random_range(0..2_000_000_000_000_000u64);
    let mut frames: Vec<RawFrame> = step_messages(
        rng.random(),
        rng.random_bool(0.5),
        &realistic_observation(rng),
    )
    .iter()
    .map(|m| m.to_raw())
    .collect();
    let c: u8 = rng.random();
    frames.push(monitor_frame(rng, c));
    for (i, f) in frames.iter().enumerate() {
        let mut s = String::new();
        can_link::socketcand::protocol::format_frame(f, ts + i as u64 * 137, &mut s);
        lines.push(s);
    }
    lines
}
