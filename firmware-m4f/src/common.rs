// What every image of this crate shares (`include!`d): the exit through semihosting, and the
// device part of the vector table (cortex-m-rt's `device` feature): 32 interrupt vectors, all the default handler. Both boards have
// 32 external interrupts (QEMU's mps2-an386 NVIC, the nRF51 of the microbit); without the
// feature cortex-m-rt reserves ARMv7-M's maximum of 240 (832 B more flash), and no image here
// enables an interrupt.
extern "C" {
    fn DefaultHandler();
}

/// The interrupt vectors, IRQ 0..32.
#[link_section = ".vector_table.interrupts"]
#[no_mangle]
static __INTERRUPTS: [unsafe extern "C" fn(); 32] = [DefaultHandler; 32];

/// Ends the run through semihosting: status 0 when `ok`.
fn exit(ok: bool) -> ! {
    cortex_m_semihosting::debug::exit(if ok {
        cortex_m_semihosting::debug::EXIT_SUCCESS
    } else {
        cortex_m_semihosting::debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::nop();
    }
}
