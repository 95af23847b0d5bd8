//! Memory figures of the deployed detector for the paper's 19→64→64→2 encoder: blob bytes (flash)
//! and detector state (RAM). Run with `--nocapture` to see them; the budgets are asserted.

use detector_core::blob::{Activation, OutputHead};
use detector_core::can::StepAssembler;
use detector_core::capacity::{MAX_INPUT_DIM, MAX_LAYER_WIDTH};
use detector_core::owned::{random_inputs, FloatMlp, OwnedModel};
use detector_core::window::RewardWindow;
use detector_core::{Detector, RewardEncoder};

/// Stack used by one inference for activations: two f32 (or i8) layer buffers, the normalised
/// input and the int8 path's offset input.
const INFERENCE_SCRATCH: usize = 2 * MAX_LAYER_WIDTH * 4 + MAX_INPUT_DIM * 4 + MAX_LAYER_WIDTH * 2;

#[test]
fn memory_budget() {
    let mlp = FloatMlp::random(19, &[64, 64], Activation::Elu, 1);
    let int8 = OwnedModel::quantize_int8(&mlp, 1, OutputHead::Beta, &random_inputs(19, 256, 2))
        .to_bytes()
        .unwrap();
    let f32b = OwnedModel::from_f32(&mlp, 1, OutputHead::Beta)
        .to_bytes()
        .unwrap();
    let detector = std::mem::size_of::<Detector<'static>>();
    let assembler = std::mem::size_of::<StepAssembler>();
    let ram = detector + assembler + INFERENCE_SCRATCH;
    println!(
        "{{\"int8_blob_bytes\": {}, \"f32_blob_bytes\": {}, \"size_of_detector\": {detector}, \
         \"size_of_reward_encoder\": {}, \"size_of_reward_window\": {}, \"size_of_step_assembler\": {assembler}, \
         \"inference_stack_scratch\": {INFERENCE_SCRATCH}, \"detector_state_total\": {ram}, \"pointer_bits\": {}}}",
        int8.len(),
        f32b.len(),
        std::mem::size_of::<RewardEncoder<'static>>(),
        std::mem::size_of::<RewardWindow>(),
        usize::BITS,
    );
    assert!(
        int8.len() <= 8 * 1024,
        "int8 blob {} bytes > 8 KiB",
        int8.len()
    );
    assert!(ram <= 4 * 1024, "detector state {ram} bytes > 4 KiB");
}
