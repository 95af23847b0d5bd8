//! Encoder inputs on the host: an episode's states as the `Detector` builds them
//! ([`episode_states`]), synthetic observations ([`random_inputs`]), and the small generator
//! behind every synthetic model and input.

extern crate std;

use std::vec::Vec;

use crate::blob::InputKind;
use crate::encoder::EncoderInput;
use crate::observation::Observation;

/// A tiny deterministic generator (SplitMix64) for synthetic models and inputs.
pub(super) struct SplitMix(pub(super) u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [−1, 1).
    pub(super) fn uniform(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// The encoder states of one episode's observations, flattened (`kind.state_len()` values per
/// step), exactly as [`crate::Detector`] builds them: step 0's difference is zero. For
/// calibration sets and host-side cross-checks of an [`InputKind::ObservationDelta`] model;
/// call it once per episode (the difference never spans two episodes).
pub fn episode_states(kind: InputKind, episode: &[Observation]) -> Vec<f32> {
    let mut out = Vec::with_capacity(episode.len() * kind.state_len());
    let (mut previous, mut before_previous) = (None, None);
    for o in episode {
        out.extend_from_slice(
            EncoderInput::from_history(kind, o, previous, before_previous).as_slice(),
        );
        before_previous = previous;
        previous = Some(o);
    }
    out
}

/// `count` synthetic observations of length `dim` (flattened), roughly unit scale.
pub fn random_inputs(dim: usize, count: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix(seed);
    (0..dim * count).map(|_| 1.5 * rng.uniform()).collect()
}
