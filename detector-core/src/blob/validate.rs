//! [`ModelBlob::validate`]: every dimension and byte length against the model's own counts and
//! the compile-time capacities, and every value the kernels rely on (finite f32s, positive normal
//! scales, positive multipliers, shifts in range, chained zero points).

use super::{
    Activation, InputKind, LayerRecord, LoadError, ModelBlob, Numeric, LUT16_LEN, LUT_LEN,
    NORM_STD_FLOOR,
};
use crate::capacity::{MAX_INPUT_DIM, MAX_LAYER_WIDTH, MAX_WINDOW, OUTPUT_DIM};

impl ModelBlob<'_> {
    /// Checks every dimension, byte length and parameter domain.
    ///
    /// Beyond the shapes, every f32 the model computes with must be finite (weights, biases,
    /// normalisers, threshold, scales), a normalisation std at least [`NORM_STD_FLOOR`], and in
    /// an integer blob every scale a positive normal f32, every requantization multiplier
    /// positive with its shift in `[-31, 30]`, and the zero points chained from the input
    /// through every layer ([`LoadError::ZeroPointMismatch`]). `input_dim` must be the state
    /// length of the blob's [`InputKind`]. A blob that breaks one would
    /// not crash the kernels, it would score wrongly: NaN rewards, flipped signs, shifted
    /// activations.
    pub fn validate(&self) -> Result<(), LoadError> {
        let m = &self.meta;
        let input_dim = usize::from(m.input_dim);
        if input_dim == 0 {
            return Err(LoadError::InvalidParameter {
                what: "input dimension is 0",
            });
        }
        if input_dim > MAX_INPUT_DIM {
            return Err(LoadError::CapacityExceeded {
                what: "input dimension",
                value: input_dim,
                max: MAX_INPUT_DIM,
            });
        }
        check_len(
            match m.input_kind {
                InputKind::Observation => "input dimension (input kind observation)",
                InputKind::ObservationDelta => "input dimension (input kind observation+delta)",
                InputKind::ObservationDelta2 => "input dimension (input kind observation+delta2)",
            },
            None,
            m.input_kind.state_len(),
            input_dim,
        )?;
        if usize::from(m.window_len) > MAX_WINDOW {
            return Err(LoadError::CapacityExceeded {
                what: "window length",
                value: usize::from(m.window_len),
                max: MAX_WINDOW,
            });
        }
        if m.window_len == 0 {
            return Err(LoadError::InvalidParameter {
                what: "window length is 0",
            });
        }
        check_finite_scalar("alarm threshold", m.alarm_threshold)?;
        if m.layer_count == 0 || self.layers.is_empty() {
            return Err(LoadError::InvalidParameter {
                what: "model has no layers",
            });
        }
        if usize::from(m.layer_count) != self.layers.len() {
            return Err(LoadError::DimensionMismatch {
                what: "layer count",
                layer: None,
                expected: usize::from(m.layer_count),
                found: self.layers.len(),
            });
        }
        check_len(
            "normalisation mean bytes",
            None,
            4 * input_dim,
            m.norm_mean.len(),
        )?;
        check_len(
            "normalisation std bytes",
            None,
            4 * input_dim,
            m.norm_std.len(),
        )?;
        check_finite("normalisation mean", None, m.norm_mean)?;
        check_finite("normalisation std", None, m.norm_std)?;
        if let Some(i) = f32s(m.norm_std).position(|s| s < NORM_STD_FLOOR) {
            return Err(LoadError::OutOfDomain {
                field: "normalisation std",
                layer: None,
                index: Some(i),
                domain: "≥ 1e-6",
            });
        }
        // f32 blobs do not use the scales (written as ones), but a NaN is never a valid value.
        check_finite_scalar("input scale", m.input_quant.scale)?;
        if let Some(i) = m.output_scale.iter().position(|s| !s.is_finite()) {
            return Err(LoadError::NonFinite {
                field: "output scale",
                layer: None,
                index: Some(i),
            });
        }
        if m.numeric != Numeric::F32 {
            let q = m.input_quant;
            check_scale("input scale", None, q.scale)?;
            for (i, s) in m.output_scale.iter().enumerate() {
                check_scale("output scale", Some(i), *s)?;
            }
            if !(-128..=127).contains(&q.zero_point) {
                return Err(LoadError::InvalidParameter {
                    what: "zero point outside int8",
                });
            }
            if m.numeric == Numeric::Int16x8 && q.zero_point != 0 {
                return Err(LoadError::InvalidParameter {
                    what: "int16 activations are symmetric: zero points must be 0",
                });
            }
        }
        let last = self.layers.len().saturating_sub(1);
        let mut expected_in = input_dim;
        // The integer code that stands for real 0 at the current layer's input.
        let mut zero_code = m.input_quant.zero_point;
        for (i, l) in self.layers.iter().enumerate() {
            let li = Some(i as u8);
            let (din, dout) = (usize::from(l.in_dim), usize::from(l.out_dim));
            if dout > MAX_LAYER_WIDTH {
                return Err(LoadError::CapacityExceeded {
                    what: "layer width",
                    value: dout,
                    max: MAX_LAYER_WIDTH,
                });
            }
            if dout == 0 {
                return Err(LoadError::InvalidParameter {
                    what: "layer with no outputs",
                });
            }
            check_len("input dimension", li, expected_in, din)?;
            expected_in = dout;
            if l.weights_padding.len() > 3 || l.weights_padding.iter().any(|b| *b != 0) {
                return Err(LoadError::InvalidParameter {
                    what: "weights padding is not 0 to 3 zero bytes",
                });
            }
            // The last integer layer keeps its accumulators: nothing to requantize.
            let requantized = if i == last { 0 } else { dout };
            let linear = l.activation == Activation::Identity && l.output_zero_point == 0;
            if m.numeric != Numeric::F32 && i == last && !linear {
                return Err(LoadError::InvalidParameter {
                    what: "the last integer layer must be linear with output zero point 0",
                });
            }
            match m.numeric {
                Numeric::F32 => {
                    check_len("weight bytes", li, 4 * din * dout, l.weights.len())?;
                    check_len("bias bytes", li, 4 * dout, l.bias.len())?;
                    check_len("multiplier bytes", li, 0, l.multiplier.len())?;
                    check_len("shift bytes", li, 0, l.shift.len())?;
                    check_len("lookup table bytes", li, 0, l.lut.len())?;
                    check_finite("weight", li, l.weights)?;
                    check_finite("bias", li, l.bias)?;
                    continue;
                }
                Numeric::Int16x8 => {
                    check_len("weight bytes", li, din * dout, l.weights.len())?;
                    check_len("bias bytes", li, 4 * dout, l.bias.len())?;
                    check_len("multiplier bytes", li, 4 * requantized, l.multiplier.len())?;
                    check_len("shift bytes", li, requantized, l.shift.len())?;
                    let lut = if l.activation.needs_lut() {
                        2 * LUT16_LEN
                    } else {
                        0
                    };
                    check_len("lookup table bytes", li, lut, l.lut.len())?;
                    if l.input_zero_point != 0 || l.output_zero_point != 0 {
                        return Err(LoadError::InvalidParameter {
                            what: "int16 activations are symmetric: zero points must be 0",
                        });
                    }
                }
                Numeric::Int8 => {
                    check_len(
                        "weight bytes",
                        li,
                        crate::int8_weights::packed_len(din, dout),
                        l.weights.len(),
                    )?;
                    check_len("bias bytes", li, 4 * dout, l.bias.len())?;
                    check_len("multiplier bytes", li, 4 * requantized, l.multiplier.len())?;
                    check_len("shift bytes", li, requantized, l.shift.len())?;
                    let lut = if l.activation.needs_lut() { LUT_LEN } else { 0 };
                    check_len("lookup table bytes", li, lut, l.lut.len())?;
                    for zp in [l.input_zero_point, l.output_zero_point] {
                        if !(-128..=127).contains(&zp) {
                            return Err(LoadError::InvalidParameter {
                                what: "zero point outside int8",
                            });
                        }
                    }
                }
            }
            check_requantization(li, l)?;
            if l.input_zero_point != zero_code {
                return Err(LoadError::ZeroPointMismatch {
                    layer: i as u8,
                    expected: zero_code,
                    found: l.input_zero_point,
                });
            }
            zero_code = output_zero_code(m.numeric, l);
        }
        check_len("output dimension", None, OUTPUT_DIM, expected_in)?;
        Ok(())
    }
}

fn check_len(
    what: &'static str,
    layer: Option<u8>,
    expected: usize,
    found: usize,
) -> Result<(), LoadError> {
    if expected == found {
        Ok(())
    } else {
        Err(LoadError::DimensionMismatch {
            what,
            layer,
            expected,
            found,
        })
    }
}

/// The little-endian f32 values of a byte field (lengths are checked before).
fn f32s(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .as_chunks::<4>()
        .0
        .iter()
        .map(|c| f32::from_le_bytes(*c))
}

/// Refuses a NaN or infinite element of an f32 byte field.
fn check_finite(field: &'static str, layer: Option<u8>, bytes: &[u8]) -> Result<(), LoadError> {
    match f32s(bytes).position(|v| !v.is_finite()) {
        Some(i) => Err(LoadError::NonFinite {
            field,
            layer,
            index: Some(i),
        }),
        None => Ok(()),
    }
}

/// Refuses a NaN or infinite scalar.
fn check_finite_scalar(field: &'static str, value: f32) -> Result<(), LoadError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LoadError::NonFinite {
            field,
            layer: None,
            index: None,
        })
    }
}

/// Refuses an integer blob's scale unless it is a positive normal f32 (a subnormal scale is
/// a writer bug: no calibrated range is 1e-38 wide).
fn check_scale(field: &'static str, index: Option<usize>, value: f32) -> Result<(), LoadError> {
    if !value.is_finite() {
        return Err(LoadError::NonFinite {
            field,
            layer: None,
            index,
        });
    }
    if !(value.is_normal() && value > 0.0) {
        return Err(LoadError::OutOfDomain {
            field,
            layer: None,
            index,
            domain: "a normal f32 > 0",
        });
    }
    Ok(())
}

/// Refuses a requantization multiplier ≤ 0 (a negative one flips the sign of every output of
/// its channel, 0 silences it; calibration yields Q31 mantissas in [2³⁰, 2³¹)) and a shift
/// outside [-31, 30] (the range [`crate::quant::multiply_by_quantized_multiplier`] takes).
fn check_requantization(layer: Option<u8>, l: &LayerRecord<'_>) -> Result<(), LoadError> {
    let (multipliers, _) = l.multiplier.as_chunks::<4>();
    if let Some(i) = multipliers.iter().position(|b| i32::from_le_bytes(*b) <= 0) {
        return Err(LoadError::OutOfDomain {
            field: "requantization multiplier",
            layer,
            index: Some(i),
            domain: "> 0",
        });
    }
    if let Some(i) = l
        .shift
        .iter()
        .position(|s| !(-31..=30).contains(&(*s as i8)))
    {
        return Err(LoadError::OutOfDomain {
            field: "requantization shift",
            layer,
            index: Some(i),
            domain: "in [-31, 30]",
        });
    }
    Ok(())
}

/// The code a hidden integer layer hands the next one for real 0: its output zero point,
/// through its activation table when it has one (the kernels' own lookup). ELU and tanh map
/// 0 to 0, so a correct table maps the output zero point to the next input zero point.
fn output_zero_code(numeric: Numeric, l: &LayerRecord<'_>) -> i32 {
    match numeric {
        Numeric::Int8 if l.lut.len() == LUT_LEN => {
            usize::try_from(l.output_zero_point.saturating_add(128))
                .ok()
                .and_then(|i| l.lut.get(i))
                .map_or(l.output_zero_point, |q| i32::from(*q as i8))
        }
        Numeric::Int16x8 if l.lut.len() == 2 * LUT16_LEN => {
            i32::from(crate::quant::lut16_lookup(l.lut, 0))
        }
        _ => l.output_zero_point,
    }
}

#[cfg(test)]
mod tests {
    use crate::blob::fixtures::*;
    use crate::blob::*;
    use crate::capacity::{MAX_INPUT_DIM, MAX_LAYERS, MAX_LAYER_WIDTH, MAX_WINDOW};
    use crate::owned::{FloatMlp, OwnedModel};

    /// What parsing `blob`, re-sealed after an edit, refuses it with.
    fn refused(blob: &ModelBlob<'_>) -> LoadError {
        ModelBlob::parse(&seal(blob)).unwrap_err()
    }

    /// A NaN or infinity.
    fn non_finite(field: &'static str, layer: Option<u8>, index: Option<usize>) -> LoadError {
        LoadError::NonFinite {
            field,
            layer,
            index,
        }
    }

    /// A value outside its domain.
    fn domain(
        field: &'static str,
        layer: Option<u8>,
        index: Option<usize>,
        domain: &'static str,
    ) -> LoadError {
        LoadError::OutOfDomain {
            field,
            layer,
            index,
            domain,
        }
    }

    #[test]
    fn int16x8_rules() {
        let good = model(Numeric::Int16x8);
        let refuse = |m: &OwnedModel, what: &str| {
            let err = ModelBlob::parse(&craft(m)).unwrap_err();
            assert!(std::format!("{err}").contains(what), "{err}");
        };
        let mut m = good.clone();
        m.layers[0].input_zero_point = 3;
        refuse(&m, "symmetric");
        let mut m = good.clone();
        m.input_quant.zero_point = -1;
        refuse(&m, "symmetric");
        let mut m = good.clone();
        m.layers[1].lut.truncate(LUT_LEN);
        refuse(&m, "lookup table");
        let mut m = good;
        m.layers[1].shift[0] = 40;
        refuse(&m, "shift");
    }

    #[test]
    fn last_integer_layer_keeps_its_accumulators() {
        for numeric in [Numeric::Int8, Numeric::Int16x8] {
            let good = model(numeric);
            let last = good.layers.len() - 1;
            assert!(good.layers[last].multiplier.is_empty() && good.layers[last].shift.is_empty());
            let mut m = good.clone();
            m.layers[last].multiplier = std::vec![0; 8];
            assert!(matches!(
                ModelBlob::parse(&craft(&m)),
                Err(LoadError::DimensionMismatch {
                    what: "multiplier bytes",
                    ..
                })
            ));
            let mut m = good.clone();
            m.layers[last].activation = Activation::Relu;
            assert!(matches!(
                ModelBlob::parse(&craft(&m)),
                Err(LoadError::InvalidParameter { .. })
            ));
            let mut m = good;
            m.output_scale[1] = 0.0;
            assert!(matches!(
                ModelBlob::parse(&craft(&m)),
                Err(LoadError::OutOfDomain {
                    field: "output scale",
                    index: Some(1),
                    ..
                })
            ));
        }
    }

    #[test]
    fn input_dim_must_be_the_kinds_state_length() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            let delta = delta_model(numeric);
            let bytes = delta.to_bytes().unwrap();
            let blob = ModelBlob::parse(&bytes).unwrap();
            assert_eq!(
                (blob.meta.input_kind, blob.meta.input_dim),
                (InputKind::ObservationDelta, 38)
            );
            assert_eq!(blob.mac_count(), 38 * 64 + 64 * 64 + 64 * 2);
            // A 38-input model that says it reads the observation alone, and 19-input ones that
            // say they read the second difference or the difference too.
            let cases = [
                (
                    &delta,
                    InputKind::Observation,
                    "input dimension (input kind observation)",
                    19,
                    38,
                ),
                (
                    &model(numeric),
                    InputKind::ObservationDelta2,
                    "input dimension (input kind observation+delta2)",
                    57,
                    19,
                ),
                (
                    &model(numeric),
                    InputKind::ObservationDelta,
                    "input dimension (input kind observation+delta)",
                    38,
                    19,
                ),
            ];
            for (base, kind, what, expected, found) in cases {
                let wrong = base.clone().with_input_kind(kind);
                let err = ModelBlob::parse(&craft(&wrong)).unwrap_err();
                assert_eq!(
                    err,
                    LoadError::DimensionMismatch {
                        what,
                        layer: None,
                        expected,
                        found
                    }
                );
                assert!(matches!(wrong.to_bytes(), Err(EmitError::Invalid(e)) if e == err));
            }
        }
    }

    #[test]
    fn capacity_exceeded() {
        let mut m = model(Numeric::F32);
        m.layers.push(m.layers[2].clone());
        m.layers.push(m.layers[2].clone());
        let view_count = m.layers.len();
        let mut bytes = craft(&m);
        // `view` stops at MAX_LAYERS; declare all five in the header to hit the count check.
        assert_eq!(view_count, 5);
        let count_pos = {
            let (meta, _): (ModelMeta<'_>, _) =
                postcard::take_from_bytes(&bytes[HEADER_LEN..]).unwrap();
            let mut tmp = [0u8; 512];
            postcard::to_slice(&meta, &mut tmp).unwrap().len() + HEADER_LEN - 1
        };
        bytes[count_pos] = 5;
        let bytes = reseal(&bytes[HEADER_LEN..]);
        assert_eq!(
            ModelBlob::parse(&bytes),
            Err(LoadError::CapacityExceeded {
                what: "layer count",
                value: 5,
                max: MAX_LAYERS
            })
        );

        let wide = OwnedModel::from_f32(
            &FloatMlp::random(19, &[129], Activation::Relu, 1),
            1,
            OutputHead::Beta,
        );
        assert_eq!(
            ModelBlob::parse(&craft(&wide)),
            Err(LoadError::CapacityExceeded {
                what: "layer width",
                value: 129,
                max: MAX_LAYER_WIDTH
            })
        );
        let big_in = OwnedModel::from_f32(
            &FloatMlp::random(MAX_INPUT_DIM + 1, &[8], Activation::Relu, 1),
            1,
            OutputHead::Beta,
        )
        .with_input_kind(InputKind::ObservationDelta);
        assert_eq!(
            ModelBlob::parse(&craft(&big_in)),
            Err(LoadError::CapacityExceeded {
                what: "input dimension",
                value: MAX_INPUT_DIM + 1,
                max: MAX_INPUT_DIM
            })
        );
        let long_window = model(Numeric::F32).with_alarm(9, 0.5);
        assert_eq!(
            ModelBlob::parse(&craft(&long_window)),
            Err(LoadError::CapacityExceeded {
                what: "window length",
                value: 9,
                max: MAX_WINDOW
            })
        );
    }

    #[test]
    fn dimension_mismatch() {
        let mut m = model(Numeric::Int8);
        m.layers[1].weights.pop();
        assert_eq!(
            ModelBlob::parse(&craft(&m)),
            Err(LoadError::DimensionMismatch {
                what: "weight bytes",
                layer: Some(1),
                expected: 4096,
                found: 4095
            })
        );
        let mut m = model(Numeric::F32);
        m.layers[1].in_dim = 63;
        assert!(matches!(
            ModelBlob::parse(&craft(&m)),
            Err(LoadError::DimensionMismatch {
                what: "input dimension",
                layer: Some(1),
                expected: 64,
                found: 63
            })
        ));
        let three = OwnedModel::from_f32(
            &FloatMlp::random(19, &[8], Activation::Relu, 1),
            1,
            OutputHead::Beta,
        );
        let mut three = three;
        three.layers.pop();
        assert_eq!(
            ModelBlob::parse(&craft(&three)),
            Err(LoadError::DimensionMismatch {
                what: "output dimension",
                layer: None,
                expected: 2,
                found: 8
            })
        );
        let mut m = model(Numeric::Int8);
        m.layers[0].lut.clear();
        assert!(matches!(
            ModelBlob::parse(&craft(&m)),
            Err(LoadError::DimensionMismatch {
                what: "lookup table bytes",
                ..
            })
        ));
    }

    #[test]
    fn invalid_parameters() {
        let mut m = model(Numeric::F32);
        m.norm_std[3] = 0.0;
        let fixed = OwnedModel::from_f32(
            &FloatMlp {
                norm_std: m.norm_std.clone(),
                ..FloatMlp::random(19, &[64, 64], Activation::Elu, 42)
            },
            1,
            OutputHead::Beta,
        );
        assert!(matches!(
            ModelBlob::parse(&craft(&fixed)),
            Err(LoadError::OutOfDomain {
                field: "normalisation std",
                index: Some(3),
                ..
            })
        ));
        let nan = model(Numeric::F32).with_alarm(3, f32::NAN);
        assert_eq!(
            ModelBlob::parse(&craft(&nan)),
            Err(LoadError::NonFinite {
                field: "alarm threshold",
                layer: None,
                index: None
            })
        );
        let zero = model(Numeric::F32).with_alarm(0, 0.5);
        assert_eq!(
            ModelBlob::parse(&craft(&zero)),
            Err(LoadError::InvalidParameter {
                what: "window length is 0"
            })
        );
        let mut q = model(Numeric::Int8);
        q.input_quant.scale = -1.0;
        assert!(matches!(
            ModelBlob::parse(&craft(&q)),
            Err(LoadError::OutOfDomain {
                field: "input scale",
                ..
            })
        ));
        let mut q = model(Numeric::Int8);
        q.layers[0].shift[0] = 40;
        assert!(matches!(
            ModelBlob::parse(&craft(&q)),
            Err(LoadError::OutOfDomain {
                field: "requantization shift",
                layer: Some(0),
                index: Some(0),
                ..
            })
        ));
        // And emit refuses what parse would refuse.
        assert!(matches!(nan.to_bytes(), Err(EmitError::Invalid(_))));
    }

    #[test]
    fn shipped_blobs_pass_validation() {
        let dir = std::format!("{}/../models/detector", env!("CARGO_MANIFEST_DIR"));
        let mut names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.ends_with(".blob"))
            .collect();
        names.sort();
        assert!(names.len() >= 6, "{names:?}");
        for name in &names {
            let bytes = shipped(name);
            let parsed = ModelBlob::parse(&bytes).map(|_| ());
            assert_eq!(parsed, Ok(()), "{name}");
        }
    }

    #[test]
    fn f32_blob_refuses_non_finite_values_naming_the_field() {
        for bytes in sources(Numeric::F32) {
            let good = ModelBlob::parse(&bytes).unwrap();
            let nan = f32::NAN.to_le_bytes();

            let w = with_word(good.layers[1].weights, 17, nan);
            let mut b = good.clone();
            b.layers[1].weights = &w;
            assert_eq!(refused(&b), non_finite("weight", Some(1), Some(17)));

            let bias = with_word(good.layers[2].bias, 1, f32::INFINITY.to_le_bytes());
            let mut b = good.clone();
            b.layers[2].bias = &bias;
            assert_eq!(refused(&b), non_finite("bias", Some(2), Some(1)));

            let mean = with_word(good.meta.norm_mean, 4, f32::NEG_INFINITY.to_le_bytes());
            let mut b = good.clone();
            b.meta.norm_mean = &mean;
            assert_eq!(refused(&b), non_finite("normalisation mean", None, Some(4)));

            let std_nan = with_word(good.meta.norm_std, 3, nan);
            let mut b = good.clone();
            b.meta.norm_std = &std_nan;
            assert_eq!(refused(&b), non_finite("normalisation std", None, Some(3)));

            let mut b = good.clone();
            b.meta.alarm_threshold = f32::INFINITY;
            assert_eq!(refused(&b), non_finite("alarm threshold", None, None));

            let mut b = good.clone();
            b.meta.output_scale[0] = f32::NAN;
            assert_eq!(refused(&b), non_finite("output scale", None, Some(0)));

            let mut b = good.clone();
            b.meta.input_quant.scale = f32::NAN;
            assert_eq!(refused(&b), non_finite("input scale", None, None));
        }
    }

    #[test]
    fn norm_std_below_the_floor_is_refused_in_every_scheme() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            for bytes in sources(numeric) {
                let good = ModelBlob::parse(&bytes).unwrap();
                // A subnormal passes `> 0`; 5e-7 is normal but below the floor.
                for tiny in [1e-40f32, 5e-7, 0.0, -1.0] {
                    let std_tiny = with_word(good.meta.norm_std, 11, tiny.to_le_bytes());
                    let mut b = good.clone();
                    b.meta.norm_std = &std_tiny;
                    assert_eq!(
                        ModelBlob::parse(&seal(&b)),
                        Err(LoadError::OutOfDomain {
                            field: "normalisation std",
                            layer: None,
                            index: Some(11),
                            domain: "≥ 1e-6"
                        }),
                        "{numeric:?} std {tiny}"
                    );
                }
                let at_floor = with_word(good.meta.norm_std, 11, NORM_STD_FLOOR.to_le_bytes());
                let mut b = good.clone();
                b.meta.norm_std = &at_floor;
                assert!(ModelBlob::parse(&seal(&b)).is_ok());
            }
        }
    }

    #[test]
    fn int8_blob_refuses_bad_scales_multipliers_and_unchained_zero_points() {
        for bytes in sources(Numeric::Int8) {
            let good = ModelBlob::parse(&bytes).unwrap();
            let scale = "a normal f32 > 0";

            let mut b = good.clone();
            b.meta.input_quant.scale = f32::INFINITY;
            assert_eq!(refused(&b), non_finite("input scale", None, None));
            let mut b = good.clone();
            b.meta.input_quant.scale = 1e-40; // subnormal
            assert_eq!(refused(&b), domain("input scale", None, None, scale));
            let mut b = good.clone();
            b.meta.output_scale[1] = f32::NAN;
            assert_eq!(refused(&b), non_finite("output scale", None, Some(1)));
            let mut b = good.clone();
            b.meta.output_scale[0] = -1e-4;
            assert_eq!(refused(&b), domain("output scale", None, Some(0), scale));

            // Multipliers: negative (sign flip) and zero (dead channel).
            let m0 = i32_at(good.layers[0].multiplier, 5);
            let neg = with_word(good.layers[0].multiplier, 5, (-m0).to_le_bytes());
            let mut b = good.clone();
            b.layers[0].multiplier = &neg;
            let multiplier = "requantization multiplier";
            assert_eq!(refused(&b), domain(multiplier, Some(0), Some(5), "> 0"));
            let zero = with_word(good.layers[1].multiplier, 0, [0; 4]);
            let mut b = good.clone();
            b.layers[1].multiplier = &zero;
            assert_eq!(refused(&b), domain(multiplier, Some(1), Some(0), "> 0"));
            let mut shift = good.layers[1].shift.to_vec();
            shift[2] = 31;
            let mut b = good.clone();
            b.layers[1].shift = &shift;
            let shift_rule = domain("requantization shift", Some(1), Some(2), "in [-31, 30]");
            assert_eq!(refused(&b), shift_rule);

            // Zero points: each layer's input must be what the stage before produces for 0.
            let zp = |i: usize| good.layers[i].input_zero_point;
            let mut b = good.clone();
            b.layers[0].input_zero_point = good.meta.input_quant.zero_point + 1;
            assert_eq!(
                refused(&b),
                LoadError::ZeroPointMismatch {
                    layer: 0,
                    expected: good.meta.input_quant.zero_point,
                    found: good.meta.input_quant.zero_point + 1
                }
            );
            for layer in [1u8, 2] {
                let mut b = good.clone();
                let wrong = zp(layer.into()).wrapping_add(1);
                b.layers[usize::from(layer)].input_zero_point = wrong;
                assert_eq!(
                    refused(&b),
                    LoadError::ZeroPointMismatch {
                        layer,
                        expected: zp(layer.into()),
                        found: wrong
                    }
                );
            }
            // Through the table: layer 0's ELU table no longer maps its zero to layer 1's.
            let at = (good.layers[0].output_zero_point + 128) as usize;
            let mut lut = good.layers[0].lut.to_vec();
            lut[at] = (lut[at] as i8).wrapping_add(1) as u8;
            let mut b = good.clone();
            b.layers[0].lut = &lut;
            assert_eq!(
                refused(&b),
                LoadError::ZeroPointMismatch {
                    layer: 1,
                    expected: zp(1).wrapping_add(1),
                    found: zp(1)
                }
            );
        }
    }

    #[test]
    fn int16x8_blob_refuses_bad_scales_multipliers_and_tables() {
        for bytes in sources(Numeric::Int16x8) {
            let good = ModelBlob::parse(&bytes).unwrap();

            let mut b = good.clone();
            b.meta.input_quant.scale = f32::NEG_INFINITY;
            assert_eq!(refused(&b), non_finite("input scale", None, None));
            let mut b = good.clone();
            b.meta.output_scale[1] = 1e-39; // subnormal
            assert_eq!(
                refused(&b),
                domain("output scale", None, Some(1), "a normal f32 > 0")
            );

            let m = i32_at(good.layers[1].multiplier, 3);
            let neg = with_word(good.layers[1].multiplier, 3, (-m).to_le_bytes());
            let mut b = good.clone();
            b.layers[1].multiplier = &neg;
            let multiplier = "requantization multiplier";
            assert_eq!(refused(&b), domain(multiplier, Some(1), Some(3), "> 0"));

            // Symmetric activations: real 0 is code 0 everywhere, so each table maps 0 to 0.
            let mut lut = good.layers[0].lut.to_vec();
            lut[2 * 256..2 * 256 + 2].copy_from_slice(&7i16.to_le_bytes());
            let mut b = good.clone();
            b.layers[0].lut = &lut;
            assert_eq!(
                refused(&b),
                LoadError::ZeroPointMismatch {
                    layer: 1,
                    expected: 7,
                    found: 0
                }
            );
        }
    }
}
