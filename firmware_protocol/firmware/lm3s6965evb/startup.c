/* startup.c -- vector table and reset handler of the LM3S6965 (Cortex-M3).
 *
 * The table is the first thing in flash (the linker script puts .vectors at 0): the initial stack
 * pointer, the core's exception handlers, then the device interrupts this firmware uses (UART0 =
 * IRQ 5, UART1 = IRQ 6).  The later IRQs of the part are never enabled here, so the table stops
 * at IRQ 6.  reset_handler copies .data from flash, zeroes .bss and calls main. */
#include <stdint.h>

#include "board.h"

extern uint32_t _data_start, _data_end, _data_load, _bss_start, _bss_end, _stack_top;
extern int main(void);

void reset_handler(void);
void fault_handler(void);
void unused_handler(void);

void reset_handler(void)
{
    const uint32_t *src = &_data_load;
    uint32_t *dst;
    for (dst = &_data_start; dst < &_data_end; ++dst) {
        *dst = *src++;
    }
    for (dst = &_bss_start; dst < &_bss_end; ++dst) {
        *dst = 0u;
    }
    (void)main();
    for (;;) {
    }
}

/* A fault stops the firmware where it is (a debugger shows the stacked PC); the host sees the
 * per-tick records stop. */
void fault_handler(void)
{
    for (;;) {
    }
}

void unused_handler(void)
{
    for (;;) {
    }
}

typedef void (*vector_t)(void);

__attribute__((section(".vectors"), used))
static const vector_t vectors[16 + 7] = {
    (vector_t)(uintptr_t)&_stack_top, /* initial SP */
    reset_handler,
    fault_handler,                    /* NMI */
    fault_handler,                    /* HardFault */
    fault_handler,                    /* MemManage */
    fault_handler,                    /* BusFault */
    fault_handler,                    /* UsageFault */
    0, 0, 0, 0,                       /* reserved */
    unused_handler,                   /* SVCall */
    unused_handler,                   /* DebugMonitor */
    0,                                /* reserved */
    unused_handler,                   /* PendSV */
    systick_handler,                  /* SysTick: the control tick */
    unused_handler,                   /* IRQ 0 GPIO A */
    unused_handler,                   /* IRQ 1 GPIO B */
    unused_handler,                   /* IRQ 2 GPIO C */
    unused_handler,                   /* IRQ 3 GPIO D */
    unused_handler,                   /* IRQ 4 GPIO E */
    uart0_handler,                    /* IRQ 5 UART0: the omnistream link */
    uart1_handler,                    /* IRQ 6 UART1: the trace port */
};
