//! Memory figures of the deployed detector: blob bytes (flash) for the paper's 19→64→64→2
//! encoder and for the 38→64→64→2 one that reads [o_t, o_t − o_{t−1}], and detector state (RAM).
//! Run with `--nocapture` to see them; the budgets are asserted.

use detector_core::blob::{Activation, InputKind, OutputHead};
use detector_core::can::StepAssembler;
use detector_core::capacity::{MAX_INPUT_DIM, MAX_LAYER_WIDTH};
use detector_core::owned::{random_inputs, FloatMlp, OwnedModel, WeightScales};
use detector_core::window::RewardWindow;
use detector_core::{Detector, EncoderInput, RewardEncoder};

/// Stack used by one step for activations: two f32 (or i8/i16) layer buffers, the built state
/// ([`EncoderInput`], delta models), the normalised input and the int8 path's offset input.
const INFERENCE_SCRATCH: usize = 2 * MAX_LAYER_WIDTH * 4
    + std::mem::size_of::<EncoderInput>()
    + MAX_INPUT_DIM * 4
    + MAX_LAYER_WIDTH * 2;

/// f32, int8 and int16x8 blobs of an `input`→64→64→2 ELU encoder.
fn blobs(input: usize, kind: InputKind) -> [Vec<u8>; 3] {
    let mlp = FloatMlp::random(input, &[64, 64], Activation::Elu, 1);
    let calib = random_inputs(input, 256, 2);
    let bytes = |m: OwnedModel| m.with_input_kind(kind).to_bytes().unwrap();
    [
        bytes(OwnedModel::from_f32(&mlp, 1, OutputHead::Beta)),
        bytes(OwnedModel::quantize_int8(&mlp, 1, OutputHead::Beta, &calib).unwrap()),
        bytes(
            OwnedModel::quantize_int16x8(
                &mlp,
                1,
                OutputHead::Beta,
                &calib,
                WeightScales::PerChannel,
                1.0,
            )
            .unwrap(),
        ),
    ]
}

#[test]
fn memory_budget() {
    let [f32b, int8, int16] = blobs(19, InputKind::Observation);
    let [f32d, int8d, int16d] = blobs(38, InputKind::ObservationDelta);
    let detector = std::mem::size_of::<Detector<'static>>();
    let assembler = std::mem::size_of::<StepAssembler>();
    let ram = detector + assembler + INFERENCE_SCRATCH;
    println!(
        "{{\"int8_blob_bytes\": {}, \"f32_blob_bytes\": {}, \"int16x8_blob_bytes\": {}, \
         \"delta38_int8_blob_bytes\": {}, \"delta38_f32_blob_bytes\": {}, \"delta38_int16x8_blob_bytes\": {}, \
         \"size_of_detector\": {detector}, \"size_of_reward_encoder\": {}, \"size_of_reward_window\": {}, \
         \"size_of_step_assembler\": {assembler}, \"size_of_encoder_input\": {}, \
         \"inference_stack_scratch\": {INFERENCE_SCRATCH}, \"detector_state_total\": {ram}, \"pointer_bits\": {}}}",
        int8.len(),
        f32b.len(),
        int16.len(),
        int8d.len(),
        f32d.len(),
        int16d.len(),
        std::mem::size_of::<RewardEncoder<'static>>(),
        std::mem::size_of::<RewardWindow>(),
        std::mem::size_of::<EncoderInput>(),
        usize::BITS,
    );
    assert!(
        int8.len() <= 8 * 1024,
        "int8 blob {} bytes > 8 KiB",
        int8.len()
    );
    // 19 more inputs cost 19 × 64 int8 weights and 38 f32 normalisers: past 8 KiB.
    assert!(
        int8d.len() <= 9 * 1024,
        "38-input int8 blob {} bytes > 9 KiB",
        int8d.len()
    );
    assert!(ram <= 4 * 1024, "detector state {ram} bytes > 4 KiB");
}
