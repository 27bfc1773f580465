/* lm3s6965evb.ld -- memory map of the Stellaris LM3S6965 (QEMU -M lm3s6965evb):
 * 256 KB flash at 0x00000000, 64 KB SRAM at 0x20000000.  The vector table comes first in flash
 * (the Cortex-M3 boots from address 0: initial stack pointer, then the reset handler). */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 64K - 64
    NOINIT (rw) : ORIGIN = 0x2000FFC0, LENGTH = 64   /* at a fixed address: the emulator seeds it */
}

ENTRY(reset_handler)

SECTIONS
{
    .vectors : { KEEP(*(.vectors)) } > FLASH
    .text : { *(.text .text.*) *(.rodata .rodata.*) . = ALIGN(4); } > FLASH
    .ARM.exidx : { *(.ARM.exidx*) } > FLASH

    /* initialised data: stored in flash after the code, copied to SRAM by reset_handler */
    .data : { _data_start = .; *(.data .data.*) . = ALIGN(4); _data_end = .; } > SRAM AT > FLASH
    _data_load = LOADADDR(.data);

    /* zeroed by reset_handler */
    .bss (NOLOAD) : { _bss_start = .; *(.bss .bss.* COMMON) . = ALIGN(4); _bss_end = .; } > SRAM

    /* left as the power-up (or the last run) left it: the boot id's entropy */
    .noinit (NOLOAD) : { *(.noinit .noinit.*) } > NOINIT

    /* the stack grows down from the top of SRAM (below the noinit words) */
    _stack_top = ORIGIN(SRAM) + LENGTH(SRAM);
    _stack_limit = _stack_top - 2K;
    ASSERT(_bss_end <= _stack_limit, "the firmware's RAM leaves less than 2 KB of stack")
}
