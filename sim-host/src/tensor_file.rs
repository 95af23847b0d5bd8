//! safetensors files that come out byte for byte the same from the same tensors and metadata.
//!
//! `safetensors::serialize` orders the tensors (by dtype, then name) but writes the
//! `__metadata__` map in `HashMap` order, which changes from one map to the next: two runs with
//! the same seed wrote episode files, checkpoints and policies with equal contents and
//! different bytes. [`serialize`] rewrites that map with its keys sorted. Sorting changes no
//! length, so the header's size and every tensor offset stay as the crate wrote them.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Display;

use safetensors::tensor::View;
use safetensors::SafeTensorError;

/// How the crate starts every header that has metadata.
const METADATA_PREFIX: &[u8] = b"{\"__metadata__\":";

/// `safetensors::serialize(data, Some(metadata))` with the metadata's keys in sorted order.
pub fn serialize<S, V, I>(
    data: I,
    metadata: HashMap<String, String>,
) -> Result<Vec<u8>, SafeTensorError>
where
    S: AsRef<str> + Ord + Display,
    V: View,
    I: IntoIterator<Item = (S, V)>,
{
    let sorted: BTreeMap<&String, &String> = metadata.iter().collect();
    let sorted = serde_json::to_string(&sorted)?;
    let mut bytes = safetensors::serialize(data, Some(metadata.clone()))?;
    let start = 8 + METADATA_PREFIX.len();
    let end = start + sorted.len();
    let header_len = bytes
        .first_chunk::<8>()
        .map_or(0, |n| u64::from_le_bytes(*n) as usize);
    // The crate's own layout, checked rather than assumed: where it differs (another crate
    // version), the file is left as written, valid but in map order.
    let in_place = bytes.get(8..start) == Some(METADATA_PREFIX)
        && end <= 8 + header_len
        && bytes
            .get(start..end)
            .and_then(|map| serde_json::from_slice::<HashMap<String, String>>(map).ok())
            .is_some_and(|map| map == metadata);
    if in_place {
        bytes[start..end].copy_from_slice(sorted.as_bytes());
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::tensor::TensorView;
    use safetensors::{Dtype, SafeTensors};

    fn metadata() -> HashMap<String, String> {
        // A fresh map per call: each has its own hasher seed, so its own order.
        (0..24)
            .map(|i| (format!("key{i:02}"), format!("\"value\" {i}\n")))
            .collect()
    }

    fn file(meta: HashMap<String, String>) -> Vec<u8> {
        let a = [1.0f32, -2.5].map(f32::to_le_bytes).concat();
        let b = [7u8, 8, 9];
        let views = vec![
            ("weights", TensorView::new(Dtype::F32, vec![2], &a).unwrap()),
            ("bytes", TensorView::new(Dtype::U8, vec![3], &b).unwrap()),
        ];
        serialize(views, meta).unwrap()
    }

    #[test]
    fn the_same_contents_give_the_same_bytes_and_read_back_unchanged() {
        let first = file(metadata());
        for _ in 0..8 {
            assert_eq!(file(metadata()), first);
        }
        let header = String::from_utf8_lossy(&first[8..]);
        let (k0, k1, k23) = (
            header.find("key00").unwrap(),
            header.find("key01").unwrap(),
            header.find("key23").unwrap(),
        );
        assert!(k0 < k1 && k1 < k23, "sorted keys");
        let read = SafeTensors::deserialize(&first).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&first).unwrap();
        assert_eq!(meta.metadata().as_ref(), Some(&metadata()));
        assert_eq!(
            read.tensor("weights").unwrap().data(),
            &[1.0f32, -2.5].map(f32::to_le_bytes).concat()[..]
        );
        assert_eq!(read.tensor("bytes").unwrap().data(), &[7, 8, 9]);
    }

    #[test]
    fn empty_metadata_is_written_as_the_crate_writes_it() {
        let a = [0u8; 4];
        let views = || vec![("t", TensorView::new(Dtype::U8, vec![4], &a).unwrap())];
        assert_eq!(
            serialize(views(), HashMap::new()).unwrap(),
            safetensors::serialize(views(), Some(HashMap::new())).unwrap()
        );
    }
}
