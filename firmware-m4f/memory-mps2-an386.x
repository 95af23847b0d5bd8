/* QEMU's mps2-an386 (Cortex-M4F): 4 MiB of code memory at 0x0, 4 MiB of SRAM at 0x20000000.
   The thumbv7em-none-eabihf build links with this one. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

/* The embedded candump logs are test input standing in for the CAN bus, not part of the
   monitor image: they get their own flash section so the measured flash figure leaves them out. */
SECTIONS
{
  .canlog : ALIGN(4)
  {
    KEEP(*(.canlog .canlog.*));
  } > FLASH
} INSERT AFTER .rodata;
