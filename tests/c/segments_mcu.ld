/* Memory map for tests/c/segments_mcu.c: 256 KB of flash at 0, 16 KB of RAM at 0x20000000 -- the
 * BBC micro:bit's nRF51 (Cortex-M0, QEMU -M microbit), and inside the MPS2 AN386 map (Cortex-M4,
 * QEMU -M mps2-an386). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 256K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 16K
}
ENTRY(omni_reset)
SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
    } > FLASH
    .data : {
        omni_data_start = .;
        *(.data*)
        omni_data_end = .;
    } > RAM AT > FLASH
    omni_data_load = LOADADDR(.data);
    .bss (NOLOAD) : {
        omni_bss_start = .;
        *(.bss*)
        *(COMMON)
        omni_bss_end = .;
    } > RAM
    omni_stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
