// The stack paint and scan, shared by the images that measure their stack peak (`include!`d).

/// The stack paint.
const PAINT: u32 = 0x5AC3_5AC3;

extern "C" {
    static mut __sheap: u32;
    static _stack_start: u32;
}

/// Fills the stack below the current stack pointer (down to the end of .bss) with [`PAINT`].
#[inline(never)]
fn paint_stack() {
    let sp: u32;
    // SAFETY: reads the stack pointer.
    unsafe { asm!("mov {}, sp", out(reg) sp, options(nomem, nostack)) };
    // SAFETY: the words between the end of .bss and the stack pointer belong to nobody yet;
    // no interrupt is enabled, and this function's frame is above `sp`.
    unsafe {
        let mut p = core::ptr::addr_of_mut!(__sheap);
        let end = (sp & !3).saturating_sub(64) as *mut u32;
        while p < end {
            core::ptr::write_volatile(p, PAINT);
            p = p.add(1);
        }
    }
}

/// Bytes of stack ever used: from the top down to the lowest word that lost its paint.
fn stack_peak() -> (u32, u32) {
    // SAFETY: reads painted RAM between the end of .bss and the top of the stack.
    unsafe {
        let start = core::ptr::addr_of_mut!(__sheap);
        let top = core::ptr::addr_of!(_stack_start) as u32;
        let mut p = start;
        while (p as u32) < top && core::ptr::read_volatile(p) == PAINT {
            p = p.add(1);
        }
        (top - p as u32, top - start as u32)
    }
}

/// An entry's body: paints the stack, runs `run` on the semihosting stdout, exits with its
/// result.
fn paint_run_exit(run: fn(&mut hio::HostStream) -> bool) -> ! {
    paint_stack();
    let ok = match hio::hstdout() {
        Ok(mut out) => run(&mut out),
        Err(()) => false,
    };
    exit(ok)
}
