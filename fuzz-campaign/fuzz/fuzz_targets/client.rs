//! libFuzzer entry for the `client` target: the stable runner's input format and oracle, with
//! coverage-guided mutation (seed it with `fuzz-campaign corpus --target client`).
#![no_main]

use std::sync::LazyLock;

use fuzz_campaign::targets::{client::ClientTarget, Target};
use libfuzzer_sys::fuzz_target;

static TARGET: LazyLock<ClientTarget> = LazyLock::new(ClientTarget::new);

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = TARGET.check(data) {
        panic!("oracle: {broken}");
    }
});
