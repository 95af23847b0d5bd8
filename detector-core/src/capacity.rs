//! Compile-time capacities: every buffer in this crate is sized from these.
//!
//! A blob asking for more is refused at load time with
//! [`LoadError::CapacityExceeded`](crate::blob::LoadError::CapacityExceeded), never truncated.

use crate::observation::OBS_DIM;

/// Longest encoder input (the state of [`InputKind`](crate::blob::InputKind)): the
/// observation, its difference and its second difference, 3 × [`OBS_DIM`] = 57 values.
pub const MAX_INPUT_DIM: usize = 3 * OBS_DIM;
/// Widest layer (hidden or output).
pub const MAX_LAYER_WIDTH: usize = 128;
/// Most layers in one encoder.
pub const MAX_LAYERS: usize = 4;
/// Longest alarm window (the paper uses 3).
pub const MAX_WINDOW: usize = 8;
/// The encoder's output: the two parameters of the reward posterior.
pub const OUTPUT_DIM: usize = 2;

// The encoder quantizes its input into a layer-width activation buffer.
const _: () = assert!(MAX_INPUT_DIM <= MAX_LAYER_WIDTH);
