/* QEMU mps2-an500 (ARM AN500: Cortex-M7), memory map from qemu hw/arm/mps2.c:
 *   0x00000000  4 MiB  ZBT SSRAM1   (the image's "flash": vectors, code, rodata)
 *   0x20000000  4 MiB  ZBT SSRAM2&3 (RAM: .data, .bss with the arena, the stack)
 *   0x60000000 16 MiB  PSRAM        (the policy blob, in its own section, read in place)
 * On QEMU all three are RAM; the image only ever reads the first and the third.
 * The blob needs its own region: the smallest policy of the supported kind (ResNet18 trunk,
 * i8 weights) is 11.3 MB, more than SSRAM1 holds. On a real part it would sit in external
 * (QSPI/OSPI, memory-mapped) flash. */
MEMORY
{
  FLASH  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM    : ORIGIN = 0x20000000, LENGTH = 4M
  POLICY : ORIGIN = 0x60000000, LENGTH = 16M
}

SECTIONS
{
  .policy (READONLY) : ALIGN(64)
  {
    KEEP(*(.policy .policy.*));
  } > POLICY
} INSERT AFTER .rodata;
