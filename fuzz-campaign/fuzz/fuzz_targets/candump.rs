//! libFuzzer entry for the `candump` target: the stable runner's input format and oracle, with
//! coverage-guided mutation (seed it with `fuzz-campaign corpus --target candump`).
#![no_main]

use std::sync::LazyLock;

use fuzz_campaign::targets::{candump::CandumpTarget, Target};
use libfuzzer_sys::fuzz_target;

static TARGET: LazyLock<CandumpTarget> = LazyLock::new(CandumpTarget::new);

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = TARGET.check(data) {
        panic!("oracle: {broken}");
    }
});
