//! [`InputKind`]: what the encoder reads, stored as the payload's first byte.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::observation::OBS_DIM;

/// What the reward encoder reads: the state built from the step's observation.
///
/// One observation is not a Markov state: it says where the arm is, not where it is going.
/// [`InputKind::ObservationDelta`] adds the motion since the previous control step, and
/// [`InputKind::ObservationDelta2`] the change of that motion too (a torque acts on
/// accelerations first). Stored as one byte, the payload's first (codes below);
/// [`crate::encoder::EncoderInput`] builds the state, and [`crate::Detector`] keeps the
/// previous observations for it.
///
/// | kind               | code | state                                   | values |
/// |--------------------|------|-----------------------------------------|--------|
/// | `Observation`      | 0    | o_t                                     | 19     |
/// | `ObservationDelta` | 1    | [o_t, o_t − o_{t−1}] (element-wise, f32) | 38     |
/// | `ObservationDelta2` | 2   | [o_t, Δo_t, Δo_t − Δo_{t−1}], Δo_t = o_t − o_{t−1} | 57 |
///
/// The difference is taken on the raw (un-normalised) observation as the device receives it;
/// the blob's normalisation then covers the whole state. With no previous observation (the
/// first step of an episode, or the first complete step after a degraded one) the difference
/// is zero: o_{t−1} := o_t. The second difference is zero unless o_{t−1} and o_{t−2} are both
/// known (steps 0 and 1 of an episode, and the two complete steps after a degraded one). Code 2
/// is new in format 4's readers; an older reader refuses it by its code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum InputKind {
    /// The observation o_t alone (every blob before format 3).
    Observation = 0,
    /// The observation and its difference to the previous step's, [o_t, o_t − o_{t−1}].
    ObservationDelta = 1,
    /// The observation, its difference and its second difference,
    /// [o_t, o_t − o_{t−1}, (o_t − o_{t−1}) − (o_{t−1} − o_{t−2})].
    ObservationDelta2 = 2,
}

impl InputKind {
    /// The kind's code in the blob.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The kind of a code; `None` for a code this build does not know.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Observation),
            1 => Some(Self::ObservationDelta),
            2 => Some(Self::ObservationDelta2),
            _ => None,
        }
    }

    /// Length of the state the encoder reads (the blob's `input_dim`).
    pub const fn state_len(self) -> usize {
        match self {
            Self::Observation => OBS_DIM,
            Self::ObservationDelta => 2 * OBS_DIM,
            Self::ObservationDelta2 => 3 * OBS_DIM,
        }
    }

    /// Whether the state needs the previous observation.
    pub const fn uses_previous(self) -> bool {
        matches!(self, Self::ObservationDelta | Self::ObservationDelta2)
    }

    /// Whether the state needs the observation before the previous one too.
    pub const fn uses_two_previous(self) -> bool {
        matches!(self, Self::ObservationDelta2)
    }

    /// A short name: `observation`, `observation+delta`, `observation+delta2`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Observation => "observation",
            Self::ObservationDelta => "observation+delta",
            Self::ObservationDelta2 => "observation+delta2",
        }
    }
}

impl fmt::Display for InputKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

// One raw byte on the wire (postcard's u8), so `ModelBlob::parse` can read the code before the
// rest and name an unknown one.
impl Serialize for InputKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_u8(self.code())
    }
}

impl<'de> Deserialize<'de> for InputKind {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let code = u8::deserialize(deserializer)?;
        Self::from_code(code).ok_or_else(|| {
            serde::de::Error::invalid_value(
                serde::de::Unexpected::Unsigned(u64::from(code)),
                &"an input kind code (0, 1 or 2)",
            )
        })
    }
}
