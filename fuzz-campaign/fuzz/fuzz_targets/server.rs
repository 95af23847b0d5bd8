//! libFuzzer entry for the `server` target: the stable runner's input format and oracle, with
//! coverage-guided mutation (seed it with `fuzz-campaign corpus --target server`).
#![no_main]

use std::sync::LazyLock;

use fuzz_campaign::targets::{server::ServerTarget, Target};
use libfuzzer_sys::fuzz_target;

static TARGET: LazyLock<ServerTarget> = LazyLock::new(ServerTarget::new);

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = TARGET.check(data) {
        panic!("oracle: {broken}");
    }
});
