//! libFuzzer entry for the `tokenizer` target: the stable runner's input format and oracle, with
//! coverage-guided mutation (seed it with `fuzz-campaign corpus --target tokenizer`).
#![no_main]

use std::sync::LazyLock;

use fuzz_campaign::targets::{tokenizer::TokenizerTarget, Target};
use libfuzzer_sys::fuzz_target;

static TARGET: LazyLock<TokenizerTarget> = LazyLock::new(TokenizerTarget::new);

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = TARGET.check(data) {
        panic!("oracle: {broken}");
    }
});
