//! Bakes a real 38→64→64→2 int8 blob that reads [o_t, o_t − o_{t−1}] into the binary, so the
//! proof links the whole load, motion-state and inference path, not a stub.
use detector_core::blob::{Activation, InputKind, OutputHead};
use detector_core::owned::{random_inputs, FloatMlp, OwnedModel};

fn main() {
    let mlp = FloatMlp::random(38, &[64, 64], Activation::Elu, 7);
    let model = OwnedModel::quantize_int8(&mlp, 7, OutputHead::Beta, &random_inputs(38, 128, 8)).unwrap()
        .with_input_kind(InputKind::ObservationDelta);
    let bytes = match model.with_alarm(3, 0.3).to_bytes() {
        Ok(b) => b,
        Err(e) => panic!("cannot build the proof's blob: {e}"),
    };
    let out = std::env::var("OUT_DIR").unwrap_or_else(|_| ".".into());
    if let Err(e) = std::fs::write(std::path::Path::new(&out).join("model.blob"), bytes) {
        panic!("cannot write the proof's blob: {e}");
    }
}
