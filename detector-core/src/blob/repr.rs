//! [`ModelBlob`], the parsed blob: `parse` checks the header and CRC, decodes the postcard
//! records in place and checks the weights' alignment before [`ModelBlob::validate`]; `emit`
//! writes the same layout, weights padding included, without a heap.

use super::{
    crc32, BlobHeader, EmitError, InputKind, LayerRecord, LoadError, ModelMeta, FORMAT_VERSION,
    HEADER_LEN, MAGIC,
};
use crate::capacity::MAX_LAYERS;

/// A validated model: header checked, CRC matched, every length consistent with its dimensions.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelBlob<'a> {
    /// The model's scalar parameters and normalisation.
    pub meta: ModelMeta<'a>,
    /// The layers, input first.
    pub layers: heapless::Vec<LayerRecord<'a>, MAX_LAYERS>,
}

impl<'a> ModelBlob<'a> {
    /// Parses and validates a blob. Never panics, whatever the bytes.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, LoadError> {
        let header = BlobHeader::new_checked(bytes)?;
        if header.magic() != MAGIC {
            return Err(LoadError::BadMagic {
                found: header.magic(),
            });
        }
        if header.version() != FORMAT_VERSION {
            return Err(LoadError::UnsupportedVersion {
                found: header.version(),
                supported: FORMAT_VERSION,
            });
        }
        if header.reserved() != 0 {
            return Err(LoadError::InvalidParameter {
                what: "reserved header field is not 0",
            });
        }
        let payload_len = header.payload_len() as usize;
        let needed = HEADER_LEN.saturating_add(payload_len);
        let payload = bytes.get(HEADER_LEN..needed).ok_or(LoadError::Truncated {
            needed,
            available: bytes.len(),
        })?;
        let computed = crc32(payload);
        if computed != header.crc() {
            return Err(LoadError::CrcMismatch {
                expected: header.crc(),
                computed,
            });
        }
        // The input kind is the payload's first byte: name an unknown one before parsing on.
        if let Some(&code) = payload.first() {
            if InputKind::from_code(code).is_none() {
                return Err(LoadError::UnknownInputKind { code });
            }
        }
        let (meta, mut rest): (ModelMeta<'a>, &'a [u8]) = postcard::take_from_bytes(payload)
            .map_err(|_| LoadError::Malformed {
                what: "model header",
            })?;
        let count = usize::from(meta.layer_count);
        if count > MAX_LAYERS {
            return Err(LoadError::CapacityExceeded {
                what: "layer count",
                value: count,
                max: MAX_LAYERS,
            });
        }
        let mut layers = heapless::Vec::new();
        for _ in 0..count {
            let (layer, tail): (LayerRecord<'a>, &'a [u8]) = postcard::take_from_bytes(rest)
                .map_err(|_| LoadError::Malformed {
                    what: "layer record",
                })?;
            // Cannot fail: count ≤ MAX_LAYERS was checked above.
            layers
                .push(layer)
                .map_err(|_| LoadError::CapacityExceeded {
                    what: "layer count",
                    value: count,
                    max: MAX_LAYERS,
                })?;
            rest = tail;
        }
        if !rest.is_empty() {
            return Err(LoadError::TrailingBytes { count: rest.len() });
        }
        // The weights are sub-slices of `bytes`: their offset is their address difference.
        let base = bytes.as_ptr() as usize;
        if layers.iter().any(|l| {
            !(l.weights.as_ptr() as usize)
                .wrapping_sub(base)
                .is_multiple_of(4)
        }) {
            return Err(LoadError::InvalidParameter {
                what: "layer weights do not start on a 4-byte boundary of the blob",
            });
        }
        let blob = ModelBlob { meta, layers };
        blob.validate()?;
        Ok(blob)
    }

    /// Writes the blob into `buf`, returning its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        self.validate().map_err(EmitError::Invalid)?;
        self.emit_unvalidated(buf)
    }

    /// Writes the blob without validating it, weights padding included: what tests and the
    /// fuzz campaign use to craft invalid blobs that still have the format's layout.
    pub fn emit_unvalidated(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        if buf.len() < HEADER_LEN {
            return Err(EmitError::BufferTooSmall);
        }
        let (head, body) = buf.split_at_mut(HEADER_LEN);
        let mut used = postcard::to_slice(&self.meta, body)
            .map_err(|_| EmitError::BufferTooSmall)?
            .len();
        for layer in &self.layers {
            // Where the weights would start with no padding: after the header, the fields
            // before them, the padding's one-byte length and the weights' own length.
            let fields = (
                layer.in_dim,
                layer.out_dim,
                layer.activation,
                layer.input_zero_point,
                layer.output_zero_point,
            );
            let before = postcard::to_slice(&fields, &mut [0u8; 32])
                .map_err(|_| EmitError::BufferTooSmall)?
                .len();
            let start = HEADER_LEN + used + before + 1 + varint_len(layer.weights.len());
            let record = LayerRecord {
                weights_padding: &[0; 3][..(4 - start % 4) % 4],
                ..*layer
            };
            let tail = body.get_mut(used..).ok_or(EmitError::BufferTooSmall)?;
            used += postcard::to_slice(&record, tail)
                .map_err(|_| EmitError::BufferTooSmall)?
                .len();
        }
        let payload_len = u32::try_from(used).map_err(|_| EmitError::BufferTooSmall)?;
        let crc = crc32(&body[..used]);
        BlobHeader::new_unchecked(head).set_fields(FORMAT_VERSION, payload_len, crc);
        Ok(HEADER_LEN + used)
    }

    /// An upper bound of the emitted size, to size the buffer for [`ModelBlob::emit`].
    pub fn max_emitted_len(&self) -> usize {
        // Each byte field costs at most 5 varint bytes of length; scalars at most 10 bytes each.
        let meta = 64 + self.meta.norm_mean.len() + self.meta.norm_std.len();
        let layers: usize = self
            .layers
            .iter()
            .map(|l| {
                64 + 3
                    + l.weights.len()
                    + l.bias.len()
                    + l.multiplier.len()
                    + l.shift.len()
                    + l.lut.len()
            })
            .sum();
        HEADER_LEN + meta + layers
    }

    /// Multiply-accumulates of one inference.
    pub fn mac_count(&self) -> usize {
        self.layers
            .iter()
            .map(|l| usize::from(l.in_dim) * usize::from(l.out_dim))
            .sum()
    }
}

/// Bytes of postcard's varint encoding of a length.
fn varint_len(n: usize) -> usize {
    let mut len = 1;
    let mut rest = n >> 7;
    while rest > 0 {
        len += 1;
        rest >>= 7;
    }
    len
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::fixtures::*;
    use crate::blob::*;
    use proptest::prelude::*;

    #[test]
    fn round_trip_every_numeric() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            let m = model(numeric);
            let bytes = m.to_bytes().unwrap();
            let mut blob = ModelBlob::parse(&bytes).unwrap();
            // The view leaves the alignment padding to `emit`.
            for l in blob.layers.iter_mut() {
                l.weights_padding = &[];
            }
            assert_eq!(blob, m.view());
            assert_eq!(blob.meta.model_id, 0xA11CE);
            assert_eq!(blob.meta.window_len, 3);
            assert_eq!(blob.mac_count(), 19 * 64 + 64 * 64 + 64 * 2);
        }
    }

    #[test]
    fn int8_blob_fits_8_kib() {
        let bytes = model(Numeric::Int8).to_bytes().unwrap();
        std::println!("int8 19-64-64-2 blob: {} bytes", bytes.len());
        assert!(bytes.len() <= 8 * 1024, "{} bytes", bytes.len());
    }

    #[test]
    fn int16x8_blob_adds_only_its_tables() {
        let (q8, q16) = (
            model(Numeric::Int8).to_bytes().unwrap(),
            model(Numeric::Int16x8).to_bytes().unwrap(),
        );
        std::println!("int16x8 19-64-64-2 blob: {} bytes", q16.len());
        // Two ELU tables of 513 i16 instead of 256 i8, and a few varint bytes.
        let tables = 2 * (2 * LUT16_LEN - LUT_LEN);
        assert!(
            q16.len() <= q8.len() + tables + 16,
            "{} vs {}",
            q16.len(),
            q8.len()
        );
    }

    #[test]
    fn truncated() {
        let bytes = model(Numeric::Int8).to_bytes().unwrap();
        assert_eq!(
            ModelBlob::parse(&bytes[..10]),
            Err(LoadError::Truncated {
                needed: 16,
                available: 10
            })
        );
        let cut = bytes.len() - 1;
        assert_eq!(
            ModelBlob::parse(&bytes[..cut]),
            Err(LoadError::Truncated {
                needed: bytes.len(),
                available: cut
            })
        );
    }

    #[test]
    fn bad_magic_and_version() {
        let mut bytes = model(Numeric::F32).to_bytes().unwrap();
        bytes[0] = b'X';
        assert!(matches!(
            ModelBlob::parse(&bytes),
            Err(LoadError::BadMagic {
                found: [b'X', b'V', b'R', b'D']
            })
        ));
        bytes[0] = b'A';
        bytes[4] = 1;
        assert_eq!(
            ModelBlob::parse(&bytes),
            Err(LoadError::UnsupportedVersion {
                found: 1,
                supported: 4
            })
        );
    }

    #[test]
    fn format_3_blob_is_refused_by_version_naming_the_upgrade() {
        // The header of a format-3 blob (row-major int8 weights): magic, version 3, reserved,
        // an empty payload and its CRC (0). Refused by version before the payload is read.
        let v3 = [
            b'A', b'V', b'R', b'D', 0x03, 0x00, 0x00, 0x00, 0, 0, 0, 0, 0, 0, 0, 0,
        ];
        let err = ModelBlob::parse(&v3).unwrap_err();
        assert_eq!(
            err,
            LoadError::UnsupportedVersion {
                found: 3,
                supported: 4
            }
        );
        assert_eq!(
            std::format!("{err}"),
            "blob format version 3 is not supported (this build reads 4); format 3 stored int8 \
             weights row-major: `host-trainer upgrade-blob` re-lays it"
        );
    }

    #[test]
    fn every_layers_weights_start_on_a_word_of_the_blob() {
        for numeric in [Numeric::F32, Numeric::Int8, Numeric::Int16x8] {
            for m in [model(numeric), delta_model(numeric)] {
                let bytes = m.to_bytes().unwrap();
                let blob = ModelBlob::parse(&bytes).unwrap();
                for l in &blob.layers {
                    let at = l.weights.as_ptr() as usize - bytes.as_ptr() as usize;
                    assert_eq!(at % 4, 0, "{numeric:?}");
                    assert!(l.weights_padding.len() <= 3);
                }
            }
        }
        // A padding byte that is not zero, or four of them, is refused.
        let m = model(Numeric::Int8);
        let mut view = m.view();
        view.layers[0].weights_padding = &[0, 1];
        assert!(matches!(
            view.validate(),
            Err(LoadError::InvalidParameter { what }) if what.contains("padding")
        ));
        view.layers[0].weights_padding = &[0; 4];
        assert!(view.validate().is_err());
        // Weights off a word boundary (the padding dropped and the payload resealed), in the
        // first of these blobs with a padded layer.
        let all = [Numeric::Int8, Numeric::F32, Numeric::Int16x8]
            .into_iter()
            .flat_map(|n| [model(n), delta_model(n)])
            .map(|m| m.to_bytes().unwrap());
        let padded = |bytes: &Vec<u8>| {
            let blob = ModelBlob::parse(bytes).unwrap();
            blob.layers.iter().any(|l| !l.weights_padding.is_empty())
        };
        let bytes = all
            .into_iter()
            .find(padded)
            .expect("a blob with a padded layer");
        let blob = ModelBlob::parse(&bytes).unwrap();
        let l = blob
            .layers
            .iter()
            .find(|l| !l.weights_padding.is_empty())
            .unwrap();
        let k = l.weights_padding.len();
        let at = l.weights.as_ptr() as usize - bytes.as_ptr() as usize;
        // The padding is the k bytes before the weights' length varint, preceded by its own
        // length byte k.
        let pad_len_at = at - varint_len(l.weights.len()) - k - 1;
        assert_eq!(bytes[pad_len_at], k as u8);
        let mut shifted = bytes[HEADER_LEN..pad_len_at].to_vec();
        shifted.push(0);
        shifted.extend_from_slice(&bytes[pad_len_at + 1 + k..]);
        assert_eq!(
            ModelBlob::parse(&reseal(&shifted)),
            Err(LoadError::InvalidParameter {
                what: "layer weights do not start on a 4-byte boundary of the blob"
            })
        );
    }

    #[test]
    fn format_2_blob_is_refused_by_version() {
        // A format-2 blob: the same payload without the input kind byte, version 2.
        let v3 = model(Numeric::Int8).to_bytes().unwrap();
        let payload = &v3[HEADER_LEN + 1..];
        let mut v2 = std::vec![b'A', b'V', b'R', b'D', 0x02, 0x00, 0x00, 0x00];
        v2.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        v2.extend_from_slice(&crc32(payload).to_le_bytes());
        v2.extend_from_slice(payload);
        let err = ModelBlob::parse(&v2).unwrap_err();
        assert_eq!(
            err,
            LoadError::UnsupportedVersion {
                found: 2,
                supported: 4
            }
        );
        assert_eq!(
            std::format!("{err}"),
            "blob format version 2 is not supported (this build reads 4)"
        );
        // Even the smallest format-2 header is refused by version, before the payload.
        let header = [b'A', b'V', b'R', b'D', 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(matches!(
            ModelBlob::parse(&header),
            Err(LoadError::UnsupportedVersion { found: 2, .. })
        ));
    }

    #[test]
    fn unknown_input_kind_is_refused_naming_it() {
        let bytes = model(Numeric::F32).to_bytes().unwrap();
        for code in [3u8, 0x7F, 0x80, 0xFF] {
            let mut payload = bytes[HEADER_LEN..].to_vec();
            payload[0] = code;
            let err = ModelBlob::parse(&reseal(&payload)).unwrap_err();
            assert_eq!(err, LoadError::UnknownInputKind { code });
            assert!(
                std::format!("{err}").starts_with(&std::format!("blob input kind code {code} ")),
                "{err}"
            );
        }
        // The serde path refuses it too (for callers that deserialise the meta themselves).
        let mut payload = bytes[HEADER_LEN..].to_vec();
        payload[0] = 3;
        assert!(postcard::take_from_bytes::<ModelMeta<'_>>(&payload).is_err());
        for kind in [
            InputKind::Observation,
            InputKind::ObservationDelta,
            InputKind::ObservationDelta2,
        ] {
            assert_eq!(InputKind::from_code(kind.code()), Some(kind));
        }
        assert_eq!(InputKind::from_code(3), None);
    }

    #[test]
    fn delta_blob_sizes() {
        let (f, q8, q16) = (
            delta_model(Numeric::F32).to_bytes().unwrap(),
            delta_model(Numeric::Int8).to_bytes().unwrap(),
            delta_model(Numeric::Int16x8).to_bytes().unwrap(),
        );
        std::println!(
            "38-64-64-2 blobs: f32 {}, int8 {}, int16x8 {} bytes",
            f.len(),
            q8.len(),
            q16.len()
        );
        // 19 more inputs: 19 × 64 weights (4 bytes each in f32; in int8 20 × 64, the inputs
        // padded to whole quads) and 19 × 2 normalisers, up to 3 padding bytes per layer.
        let (q8_19, f_19) = (
            model(Numeric::Int8).to_bytes().unwrap().len(),
            model(Numeric::F32).to_bytes().unwrap().len(),
        );
        assert!(q8.len() <= q8_19 + 20 * 64 + 19 * 8 + 8 + 9, "{}", q8.len());
        assert!(
            f.len() <= f_19 + 19 * 64 * 4 + 19 * 8 + 8 + 9,
            "{}",
            f.len()
        );
        assert!(q8.len() <= 9 * 1024, "{}", q8.len());
    }

    #[test]
    fn crc_mismatch() {
        let mut bytes = model(Numeric::Int8).to_bytes().unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x40;
        assert!(matches!(
            ModelBlob::parse(&bytes),
            Err(LoadError::CrcMismatch { .. })
        ));
    }

    #[test]
    fn malformed_and_trailing() {
        assert_eq!(
            ModelBlob::parse(&reseal(&[0x00, 0xFF, 0xFF])),
            Err(LoadError::Malformed {
                what: "model header"
            })
        );
        assert_eq!(
            ModelBlob::parse(&reseal(&[])),
            Err(LoadError::Malformed {
                what: "model header"
            })
        );
        let bytes = model(Numeric::F32).to_bytes().unwrap();
        let mut payload = bytes[HEADER_LEN..].to_vec();
        payload.extend_from_slice(&[1, 2, 3]);
        assert_eq!(
            ModelBlob::parse(&reseal(&payload)),
            Err(LoadError::TrailingBytes { count: 3 })
        );
        // Cut inside the last layer: the layer record no longer parses.
        let short = &bytes[HEADER_LEN..bytes.len() - 10];
        assert_eq!(
            ModelBlob::parse(&reseal(short)),
            Err(LoadError::Malformed {
                what: "layer record"
            })
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(10_000))]

        /// Arbitrary bytes, behind a valid header or not, never panic the loader.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600), seal in any::<bool>()) {
            let input = if seal { reseal(&bytes) } else { bytes };
            let _ = ModelBlob::parse(&input);
        }

        /// Single-byte corruption of a real blob is always caught (CRC) or harmless.
        #[test]
        fn corrupting_a_real_blob_is_refused(pos in 0usize..6000, bit in 0u8..8) {
            let bytes = model(Numeric::Int8).to_bytes().unwrap();
            let mut bad = bytes.clone();
            let pos = pos % bad.len();
            bad[pos] ^= 1 << bit;
            prop_assert!(ModelBlob::parse(&bad).is_err());
        }

        /// A resealed payload with random edits never panics (it may parse, but then it validated).
        #[test]
        fn resealed_edits_never_panic(pos in 0usize..6000, val in any::<u8>()) {
            let bytes = model(Numeric::F32).to_bytes().unwrap();
            let mut payload = bytes[HEADER_LEN..].to_vec();
            let pos = pos % payload.len();
            payload[pos] = val;
            if let Ok(blob) = ModelBlob::parse(&reseal(&payload)) {
                prop_assert!(blob.validate().is_ok());
                let enc = crate::encoder::RewardEncoder::new(blob);
                let _ = enc.infer(&[0.5; 19]);
            }
        }
    }
}
