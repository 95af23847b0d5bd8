//! libFuzzer entry for the `blob` target: the stable runner's input format and oracle, with
//! coverage-guided mutation (seed it with `fuzz-campaign corpus --target blob`).
//!
//! A custom mutator reseals the blob after libFuzzer's own mutation (payload length and
//! CRC-32 rewritten, nine times in ten), so mutations get past the CRC into postcard decoding,
//! validation and inference; without it nearly every mutant stops at `CrcMismatch`.
#![no_main]

use std::sync::LazyLock;

use detector_core::blob::{crc32, HEADER_LEN};
use fuzz_campaign::targets::{blob::BlobTarget, Target};
use libfuzzer_sys::{fuzz_mutator, fuzz_target, fuzzer_mutate};

static TARGET: LazyLock<BlobTarget> = LazyLock::new(BlobTarget::new);

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = TARGET.check(data) {
        panic!("oracle: {broken}");
    }
});

fuzz_mutator!(|data: &mut [u8], size: usize, max_size: usize, seed: u32| {
    let size = fuzzer_mutate(data, size, max_size);
    if seed % 10 == 0 || size < 4 + HEADER_LEN {
        return size;
    }
    // [u32 blob length][blob][script]: reseal the blob region in place.
    let declared = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize;
    let end = 4 + declared.min(size - 4);
    if end < 4 + HEADER_LEN {
        return size;
    }
    let blob = &mut data[4..end];
    let payload_len = (blob.len() - HEADER_LEN) as u32;
    let crc = crc32(&blob[HEADER_LEN..]);
    blob[8..12].copy_from_slice(&payload_len.to_le_bytes());
    blob[12..16].copy_from_slice(&crc.to_le_bytes());
    size
});
