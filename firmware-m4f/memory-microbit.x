/* QEMU's microbit (nRF51822, Cortex-M0): 256 KiB of flash at 0x0, 16 KiB of RAM at 0x20000000.
   The thumbv6m-none-eabi build links with this one. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 16K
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
