//! Runs N inferences of a 19→64→64→2 encoder, for counting instructions under callgrind
//! (`scripts/count-instructions.sh` runs it with N and with 0 and takes the difference).
//!
//! Usage: `infer_count <f32|int8|int16x8> <N>` (a synthetic model) or `infer_count --blob PATH <N>`
use detector_core::blob::{Activation, OutputHead};
use detector_core::owned::{random_inputs, FloatMlp, OwnedModel};
use detector_core::RewardEncoder;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n_arg = if args.get(1).map(String::as_str) == Some("--blob") {
        3
    } else {
        2
    };
    if args.len() != n_arg + 1 || args.iter().any(|a| a == "--help") {
        eprintln!("usage: infer_count <f32|int8|int16x8> <N> | infer_count --blob PATH <N>");
        std::process::exit(2);
    }
    let n: usize = match args[n_arg].parse() {
        Ok(n) => n,
        Err(_) => {
            eprintln!("N must be a number, got {:?}", args[n_arg]);
            std::process::exit(2);
        }
    };
    let bytes = if args[1] == "--blob" {
        match std::fs::read(&args[2]) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("cannot read {}: {e}", args[2]);
                std::process::exit(2);
            }
        }
    } else {
        let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 11);
        let model = match args[1].as_str() {
            "f32" => OwnedModel::from_f32(&mlp, 1, OutputHead::Beta),
            "int8" => {
                OwnedModel::quantize_int8(&mlp, 1, OutputHead::Beta, &random_inputs(19, 256, 12))
                    .unwrap()
            }
            "int16x8" => OwnedModel::quantize_int16x8(
                &mlp,
                1,
                OutputHead::Beta,
                &random_inputs(19, 256, 12),
                detector_core::owned::WeightScales::PerChannel,
                1.0,
            )
            .unwrap(),
            other => {
                eprintln!("numeric must be f32, int8 or int16x8, got {other:?}");
                std::process::exit(2);
            }
        };
        model.to_bytes().expect("a valid synthetic model")
    };
    let encoder = match RewardEncoder::from_bytes(&bytes) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("not a usable blob: {e}");
            std::process::exit(2);
        }
    };
    // States of the blob's input length (19, or 38 for an observation+delta blob).
    let dim = encoder.input_dim();
    let inputs = random_inputs(dim, 64, 13);
    let mut acc = 0.0f32;
    for i in 0..n {
        let obs = &inputs[(i % 64) * dim..(i % 64) * dim + dim];
        acc += encoder
            .infer(std::hint::black_box(obs))
            .map(|p| p.reward)
            .unwrap_or(0.0);
    }
    println!("{acc}");
}
