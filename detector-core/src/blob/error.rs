//! Why a blob was refused ([`LoadError`]) or could not be written ([`EmitError`]), each naming
//! the field, layer and element, as an operator reads them.

use core::fmt;

/// Why a blob was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadError {
    /// The bytes end before the header or the declared payload does.
    Truncated { needed: usize, available: usize },
    /// The blob does not start with [`MAGIC`](super::MAGIC).
    BadMagic { found: [u8; 4] },
    /// A format version this build does not read.
    UnsupportedVersion { found: u16, supported: u16 },
    /// An [`InputKind`](super::InputKind) code this build does not know.
    UnknownInputKind { code: u8 },
    /// The payload's CRC-32 differs from the header's.
    CrcMismatch { expected: u32, computed: u32 },
    /// The payload is not a valid postcard encoding of the model (CRC matched: a writer bug).
    Malformed { what: &'static str },
    /// Bytes left over after the last layer.
    TrailingBytes { count: usize },
    /// A dimension beyond what this build reserves memory for.
    CapacityExceeded {
        what: &'static str,
        value: usize,
        max: usize,
    },
    /// A length that does not agree with the dimensions.
    DimensionMismatch {
        what: &'static str,
        layer: Option<u8>,
        expected: usize,
        found: usize,
    },
    /// A structural rule broken (no layers, a window of 0, an asymmetric int16 zero point, …).
    InvalidParameter { what: &'static str },
    /// A NaN or infinite f32 (weight, bias, normaliser, threshold or scale): the model would
    /// compute NaN, and a NaN reward compares as "not below the threshold".
    NonFinite {
        /// The field, e.g. "weight", "normalisation std", "output scale".
        field: &'static str,
        /// The layer, for a layer's field.
        layer: Option<u8>,
        /// The element within the field (None for a scalar).
        index: Option<usize>,
    },
    /// A finite number outside the domain the kernels rely on: a normalisation std below
    /// [`NORM_STD_FLOOR`](super::NORM_STD_FLOOR), a scale that is not a positive normal f32,
    /// a requantization multiplier that is not positive, a shift out of range.
    OutOfDomain {
        /// The field, e.g. "requantization multiplier".
        field: &'static str,
        /// The layer, for a layer's field.
        layer: Option<u8>,
        /// The element within the field (None for a scalar).
        index: Option<usize>,
        /// What the value must be, e.g. "> 0".
        domain: &'static str,
    },
    /// Integer zero points that do not chain: `layer`'s input zero point (`found`) differs from
    /// the code the stage before it produces for real 0 (`expected`): the input quantization's
    /// zero point for layer 0, else the previous layer's output zero point, passed through its
    /// activation table when it has one (ELU and tanh map 0 to 0).
    ZeroPointMismatch {
        layer: u8,
        expected: i32,
        found: i32,
    },
}

/// Writes "layer L: " for a layer's field.
fn layer_prefix(f: &mut fmt::Formatter<'_>, layer: Option<u8>) -> fmt::Result {
    match layer {
        Some(l) => write!(f, "layer {l}: "),
        None => Ok(()),
    }
}

/// Writes the field's name and, for an element of an array, its index.
fn field_name(f: &mut fmt::Formatter<'_>, field: &str, index: Option<usize>) -> fmt::Result {
    match index {
        Some(i) => write!(f, "{field} [{i}]"),
        None => write!(f, "{field}"),
    }
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LoadError::Truncated { needed, available } => {
                write!(f, "blob truncated: needs {needed} bytes, has {available}")
            }
            LoadError::BadMagic { found } => {
                write!(
                    f,
                    "not a detector blob: magic {found:02x?}, expected \"AVRD\""
                )
            }
            LoadError::UnsupportedVersion { found, supported } => {
                write!(
                    f,
                    "blob format version {found} is not supported (this build reads {supported})"
                )?;
                if found == 3 {
                    f.write_str(
                        "; format 3 stored int8 weights row-major: `host-trainer upgrade-blob` re-lays it",
                    )?;
                }
                Ok(())
            }
            LoadError::CrcMismatch { expected, computed } => {
                write!(
                    f,
                    "blob corrupt: CRC-32 {computed:#010x} does not match header {expected:#010x}"
                )
            }
            LoadError::UnknownInputKind { code } => write!(
                f,
                "blob input kind code {code} is unknown (this build reads 0 = observation, \
                 1 = observation+delta, 2 = observation+delta2)"
            ),
            LoadError::Malformed { what } => write!(f, "blob payload malformed: {what}"),
            LoadError::TrailingBytes { count } => {
                write!(f, "blob payload has {count} unexpected trailing bytes")
            }
            LoadError::CapacityExceeded { what, value, max } => {
                write!(f, "{what} is {value}, this build supports at most {max}")
            }
            LoadError::DimensionMismatch {
                what,
                layer: Some(l),
                expected,
                found,
            } => {
                write!(f, "layer {l}: {what} is {found}, expected {expected}")
            }
            LoadError::DimensionMismatch {
                what,
                layer: None,
                expected,
                found,
            } => {
                write!(f, "{what} is {found}, expected {expected}")
            }
            LoadError::InvalidParameter { what } => write!(f, "invalid parameter: {what}"),
            LoadError::NonFinite {
                field,
                layer,
                index,
            } => {
                layer_prefix(f, layer)?;
                field_name(f, field, index)?;
                write!(f, " is not finite")
            }
            LoadError::OutOfDomain {
                field,
                layer,
                index,
                domain,
            } => {
                layer_prefix(f, layer)?;
                field_name(f, field, index)?;
                write!(f, " must be {domain}")
            }
            LoadError::ZeroPointMismatch {
                layer,
                expected,
                found,
            } => write!(
                f,
                "layer {layer}: input zero point is {found}, the stage before it produces {expected} for 0"
            ),
        }
    }
}

/// Why a blob could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmitError {
    /// The output buffer is too small.
    BufferTooSmall,
    /// The model itself is inconsistent (the same checks as loading).
    Invalid(LoadError),
}

impl fmt::Display for EmitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EmitError::BufferTooSmall => write!(f, "output buffer too small for the blob"),
            EmitError::Invalid(e) => write!(f, "model is not a valid blob: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::blob::*;

    #[test]
    fn errors_display_their_cause() {
        let e = LoadError::DimensionMismatch {
            what: "weight bytes",
            layer: Some(1),
            expected: 4096,
            found: 4095,
        };
        assert_eq!(
            std::format!("{e}"),
            "layer 1: weight bytes is 4095, expected 4096"
        );
        let e = LoadError::CrcMismatch {
            expected: 1,
            computed: 2,
        };
        assert!(std::format!("{e}").contains("corrupt"));
        let e = LoadError::NonFinite {
            field: "weight",
            layer: Some(1),
            index: Some(17),
        };
        assert_eq!(std::format!("{e}"), "layer 1: weight [17] is not finite");
        let e = LoadError::NonFinite {
            field: "alarm threshold",
            layer: None,
            index: None,
        };
        assert_eq!(std::format!("{e}"), "alarm threshold is not finite");
        let e = LoadError::OutOfDomain {
            field: "normalisation std",
            layer: None,
            index: Some(3),
            domain: "≥ 1e-6",
        };
        assert_eq!(std::format!("{e}"), "normalisation std [3] must be ≥ 1e-6");
        let e = LoadError::ZeroPointMismatch {
            layer: 2,
            expected: -94,
            found: -93,
        };
        assert_eq!(
            std::format!("{e}"),
            "layer 2: input zero point is -93, the stage before it produces -94 for 0"
        );
    }
}
