/* board.h -- the Stellaris LM3S6965 (QEMU -M lm3s6965evb) as this firmware uses it: the registers,
 * and the board functions of board.c.  Register names and bits follow the LM3S6965 data sheet.
 *
 *   system clock   50 MHz from the PLL (8 MHz crystal, 400 MHz PLL / 2 / SYSDIV 4)
 *   SysTick        on the core clock: the control tick, CPU_HZ / rate
 *   UART0 (PA0/1)  the omnistream link: RX interrupt -> omni_rx_feed_serial, TX from the idle loop
 *   UART1 (PD2/3)  the trace port: per-tick records out, host commands in (trace.c)
 */
#ifndef BOARD_H
#define BOARD_H

#include <stdint.h>

#define BOARD_CPU_HZ 50000000u

#define REG32(addr) (*(volatile uint32_t *)(addr))
#define REG8(addr) (*(volatile uint8_t *)(addr))

/* system control */
#define SYSCTL_RIS REG32(0x400FE050u)
#define SYSCTL_RCC REG32(0x400FE060u)
#define SYSCTL_RCGC1 REG32(0x400FE104u)      /* bit 0 UART0, bit 1 UART1 */
#define SYSCTL_RCGC2 REG32(0x400FE108u)      /* bit 0 GPIOA, bit 3 GPIOD */
#define RCC_MOSCDIS (1u << 0)
#define RCC_OSCSRC_MASK (3u << 4)            /* 0: main oscillator */
#define RCC_XTAL_MASK (0x1Fu << 6)
#define RCC_XTAL_8MHZ (0x0Eu << 6)
#define RCC_BYPASS (1u << 11)
#define RCC_PWRDN (1u << 13)
#define RCC_USESYSDIV (1u << 22)
#define RCC_SYSDIV_MASK (0xFu << 23)
#define RCC_SYSDIV_4 (3u << 23)              /* 400 MHz / 2 / 4 = 50 MHz */
#define RIS_PLLLRIS (1u << 6)

/* GPIO (alternate function: the UART pins) */
#define GPIOA_AFSEL REG32(0x40004420u)
#define GPIOA_DEN REG32(0x4000451Cu)
#define GPIOD_AFSEL REG32(0x40007420u)
#define GPIOD_DEN REG32(0x4000751Cu)

/* UART (an ARM PL011): base 0x4000C000 + 0x1000 x n */
#define UART_BASE(n) (0x4000C000u + 0x1000u * (n))
#define UART_DR(n) REG32(UART_BASE(n) + 0x000u)   /* bits 11:8: overrun, break, parity, framing */
#define UART_FR(n) REG32(UART_BASE(n) + 0x018u)
#define UART_IBRD(n) REG32(UART_BASE(n) + 0x024u)
#define UART_FBRD(n) REG32(UART_BASE(n) + 0x028u)
#define UART_LCRH(n) REG32(UART_BASE(n) + 0x02Cu)
#define UART_CTL(n) REG32(UART_BASE(n) + 0x030u)
#define UART_IFLS(n) REG32(UART_BASE(n) + 0x034u)
#define UART_IM(n) REG32(UART_BASE(n) + 0x038u)
#define UART_ICR(n) REG32(UART_BASE(n) + 0x044u)
#define UART_FR_RXFE (1u << 4)
#define UART_FR_TXFF (1u << 5)
#define UART_DR_ERRORS 0xF00u
#define UART_LCRH_8N1_FIFO (0x60u | 0x10u)        /* 8 data bits, FIFOs on */
#define UART_CTL_ENABLE ((1u << 0) | (1u << 8) | (1u << 9))  /* UARTEN, TXE, RXE */
#define UART_IM_RX ((1u << 4) | (1u << 6))        /* RX FIFO level, RX timeout */

/* Cortex-M3 core: SysTick, NVIC, SCB */
#define SYST_CSR REG32(0xE000E010u)
#define SYST_RVR REG32(0xE000E014u)
#define SYST_CVR REG32(0xE000E018u)
#define SYST_CSR_RUN 7u                           /* ENABLE | TICKINT | CLKSOURCE = core clock */
#define NVIC_ISER0 REG32(0xE000E100u)
#define NVIC_ISPR0 REG32(0xE000E200u)
#define NVIC_IPR(irq) REG8(0xE000E400u + (irq))
#define SCB_ICSR REG32(0xE000ED04u)
#define SCB_SHPR3 REG32(0xE000ED20u)              /* bits 31:24: SysTick priority */
#define ICSR_PENDSTSET (1u << 26)

#define IRQ_UART0 5u
#define IRQ_UART1 6u
/* Priorities (3 bits, high bits of the byte; lower is more urgent): the receive ISR preempts the
 * control tick, never the other way round (the concurrency contract of omni_receiver.h). */
#define PRIO_UART0 0x20u
#define PRIO_TICK 0x80u
#define PRIO_UART1 0x80u

/* The interrupt handlers (vector table of startup.c). */
void systick_handler(void);
void uart0_handler(void);
void uart1_handler(void);

void board_clock_init(void);
void board_uart_init(unsigned n, uint32_t baud);
void board_irq_enable(unsigned irq, uint8_t priority);
void board_tick_start(uint32_t cycles, uint8_t priority);
void board_tick_stop(void);
uint32_t board_boot_id(void);

static inline void board_uart_putc(unsigned n, uint8_t byte)
{
    while (UART_FR(n) & UART_FR_TXFF) {
    }
    UART_DR(n) = byte;
}

static inline void board_irq_off(void) { __asm__ __volatile__("cpsid i" ::: "memory"); }
static inline void board_irq_on(void) { __asm__ __volatile__("cpsie i" ::: "memory"); }
/* Sleep until an interrupt is pending (called with interrupts off: one that arrives between the
 * caller's check and the WFI still wakes it, and runs after board_irq_on). */
static inline void board_wait(void) { __asm__ __volatile__("wfi" ::: "memory"); }

#endif /* BOARD_H */
