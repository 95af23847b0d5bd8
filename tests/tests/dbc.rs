//! The Rust codec against `can/avril.dbc`, read by an independent DBC parser (`can-dbc`):
//! every DBC message has a codec frame of the same length, and decoding the codec's bytes by the
//! DBC's bit positions, signs and factors gives the values the codec itself reads.

use can_dbc::{ByteOrder, Dbc, MessageId, ValueType};

fn load_dbc() -> Dbc {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../can/avril.dbc");
    let text = std::fs::read_to_string(path).expect("can/avril.dbc is readable");
    Dbc::try_from(text.as_str()).expect("can/avril.dbc parses")
}

fn decode(signal: &can_dbc::Signal, data: &[u8]) -> f64 {
    assert_eq!(
        signal.byte_order,
        ByteOrder::LittleEndian,
        "{}: the link is little-endian",
        signal.name
    );
    let mut word = [0u8; 8];
    word[..data.len()].copy_from_slice(data);
    let word = u64::from_le_bytes(word);
    let (start, size) = (signal.start_bit as u32, signal.size as u32);
    let raw = (word >> start) & ((1u64 << size) - 1);
    let raw = match signal.value_type {
        ValueType::Signed => ((raw << (64 - size)) as i64 >> (64 - size)) as f64,
        ValueType::Unsigned => raw as f64,
    };
    raw * signal.factor + signal.offset
}

#[test]
fn every_vector_decodes_to_the_codec_values() {
    let dbc = load_dbc();
    let vectors = tests::can_vectors();
    assert!(vectors.len() > 60);
    for v in &vectors {
        let msg = dbc
            .messages
            .iter()
            .find(|m| m.id == MessageId::Standard(v.id))
            .unwrap_or_else(|| panic!("id {:#x} is not in the DBC", v.id));
        assert_eq!(msg.size as usize, v.data.len(), "{}: DLC", msg.name);
        assert_eq!(
            msg.signals.len(),
            v.signals.len(),
            "{}: signal count",
            msg.name
        );
        for s in &msg.signals {
            let want = v
                .signals
                .get(s.name.as_str())
                .unwrap_or_else(|| panic!("{}.{} missing", msg.name, s.name));
            let got = decode(s, &v.data);
            assert!(
                (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{}.{}: DBC {got} vs codec {want}",
                msg.name,
                s.name
            );
        }
    }
}

#[test]
fn dbc_covers_exactly_the_codec_ids() {
    let dbc = load_dbc();
    let mut dbc_ids: Vec<u16> = dbc
        .messages
        .iter()
        .map(|m| match m.id {
            MessageId::Standard(id) => id,
            MessageId::Extended(id) => panic!("extended id {id:#x} in the DBC"),
        })
        .collect();
    dbc_ids.sort_unstable();
    let mut codec_ids: Vec<u16> = tests::can_vectors().iter().map(|v| v.id).collect();
    codec_ids.sort_unstable();
    codec_ids.dedup();
    assert_eq!(dbc_ids, codec_ids);
}
