//! libFuzzer entry for the `assembler` target: the stable runner's input format and oracle, with
//! coverage-guided mutation (seed it with `fuzz-campaign corpus --target assembler`).
#![no_main]

use std::sync::LazyLock;

use fuzz_campaign::targets::{assembler::AssemblerTarget, Target};
use libfuzzer_sys::fuzz_target;

static TARGET: LazyLock<AssemblerTarget> = LazyLock::new(AssemblerTarget::new);

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = TARGET.check(data) {
        panic!("oracle: {broken}");
    }
});
