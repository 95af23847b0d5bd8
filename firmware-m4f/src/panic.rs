//! The images' one panic handler (a module of each binary: `firmware-m4f`, `monitor`,
//! `kernel-check`).
//!
//! It prints `#panic at <file>:<line>` (or `#panic` without a location) through semihosting when
//! the binary's [`crate::PANIC_LOCATION`] is `true`, then ends the run with status 1 through
//! the binary's `exit` (common.rs). The monitor-only image sets it `false`: no `core::fmt` and
//! no location strings in its flash, as a deployed monitor would hold (the branch is a constant,
//! so the compiler drops it and its strings).

use core::fmt::Write as _;
use core::panic::PanicInfo;

use cortex_m_semihosting::hio;

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    if crate::PANIC_LOCATION {
        if let Ok(mut out) = hio::hstdout() {
            match info.location() {
                Some(l) => {
                    let _ = writeln!(out, "#panic at {}:{}", l.file(), l.line());
                }
                None => {
                    let _ = writeln!(out, "#panic");
                }
            }
        }
    }
    crate::exit(false)
}
