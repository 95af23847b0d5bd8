//! ns per inference of the paper-sized encoder (19→64→64→2, ELU), f32 against int8 and int16x8, plus one
//! complete step through the CAN assembler and the detector.
use criterion::{criterion_group, criterion_main, Criterion};
use detector_core::blob::{Activation, OutputHead};
use detector_core::can::{ImuRepr, Message, StepAssembler, StepMarkerRepr, TargetRepr};
use detector_core::owned::{random_inputs, FloatMlp, OwnedModel, WeightScales};
use detector_core::{Detector, RewardEncoder};
use std::hint::black_box;

fn models() -> (Vec<u8>, Vec<u8>) {
    let (f, q, _) = all_models();
    (f, q)
}

/// The same synthetic encoder as f32, int8 and int16x8 blobs.
fn all_models() -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 11);
    let f = OwnedModel::from_f32(&mlp, 1, OutputHead::Beta)
        .to_bytes()
        .expect("valid");
    let q = OwnedModel::quantize_int8(&mlp, 1, OutputHead::Beta, &random_inputs(19, 256, 12))
        .unwrap()
        .to_bytes()
        .expect("valid");
    let w = OwnedModel::quantize_int16x8(
        &mlp,
        1,
        OutputHead::Beta,
        &random_inputs(19, 256, 12),
        WeightScales::PerChannel,
        1.0,
    )
    .unwrap()
    .to_bytes()
    .expect("valid");
    (f, q, w)
}

fn inference(c: &mut Criterion) {
    let (f, q, w) = all_models();
    let inputs = random_inputs(19, 64, 13);
    let mut g = c.benchmark_group("inference_19_64_64_2");
    for (name, bytes) in [("f32", &f), ("int8", &q), ("int16x8", &w)] {
        let enc = RewardEncoder::from_bytes(bytes).expect("valid blob");
        let mut i = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % 64;
                black_box(enc.infer(black_box(&inputs[i * 19..i * 19 + 19])))
            })
        });
    }
    g.finish();
}

fn full_step(c: &mut Criterion) {
    let (_, q) = models();
    let mut det = Detector::new(RewardEncoder::from_bytes(&q).expect("valid blob"));
    let mut asm = StepAssembler::new();
    let mut counter = 0u8;
    c.bench_function("step_assemble_and_detect_int8", |b| {
        b.iter(|| {
            counter = counter.wrapping_add(1);
            let mut out = asm.push_message(Message::StepMarker(StepMarkerRepr {
                counter,
                episode_start: false,
            }));
            for node in 0..4 {
                let repr = ImuRepr {
                    counter,
                    position: [0.1, 0.2, 1.0],
                    angular_velocity: 0.3,
                };
                out = out.or(asm.push_message(Message::Imu { node, repr }));
            }
            let t = TargetRepr {
                counter,
                relative_position: [0.1, 0.0, -0.1],
                tracked: true,
            };
            out = out.or(asm.push_message(Message::Target(t)));
            let step = out.expect("complete step");
            black_box(det.step(step.observation.as_ref().map(|o| &o[..])))
        })
    });
}

criterion_group!(benches, inference, full_step);
criterion_main!(benches);
