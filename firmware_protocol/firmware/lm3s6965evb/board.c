/* board.c -- clock, UART, SysTick and NVIC set-up of the LM3S6965, and the boot id. */
#include "board.h"

/* The PLL set-up of the data sheet ("Initialization and Configuration"): bypass the PLL and the
 * divider, select the 8 MHz crystal and power the PLL up, set the divider, wait for the lock, then
 * use the PLL. */
void board_clock_init(void)
{
    uint32_t rcc = SYSCTL_RCC;
    uint32_t wait;
    rcc = (rcc | RCC_BYPASS) & ~RCC_USESYSDIV;
    SYSCTL_RCC = rcc;
    rcc = (rcc & ~(RCC_XTAL_MASK | RCC_OSCSRC_MASK | RCC_MOSCDIS | RCC_PWRDN)) | RCC_XTAL_8MHZ;
    SYSCTL_RCC = rcc;
    rcc = (rcc & ~RCC_SYSDIV_MASK) | RCC_SYSDIV_4 | RCC_USESYSDIV;
    SYSCTL_RCC = rcc;
    for (wait = 0u; wait < 100000u && !(SYSCTL_RIS & RIS_PLLLRIS); ++wait) {
    }
    SYSCTL_RCC = rcc & ~RCC_BYPASS;
}

/* 8N1 with FIFOs at `baud` (the divisor is BOARD_CPU_HZ / (16 x baud), 6 fractional bits), the RX
 * interrupts unmasked; the NVIC line is enabled by the caller.  UART0 is on PA0/PA1, UART1 on
 * PD2/PD3. */
void board_uart_init(unsigned n, uint32_t baud)
{
    uint32_t div64 = (BOARD_CPU_HZ * 4u + baud / 2u) / baud;  /* 64 x CPU / (16 x baud) */
    SYSCTL_RCGC1 |= 1u << n;
    SYSCTL_RCGC2 |= n == 0u ? 1u << 0 : 1u << 3;
    if (n == 0u) {
        GPIOA_AFSEL |= 0x03u;
        GPIOA_DEN |= 0x03u;
    } else {
        GPIOD_AFSEL |= 0x0Cu;
        GPIOD_DEN |= 0x0Cu;
    }
    UART_CTL(n) = 0u;
    UART_IBRD(n) = div64 >> 6;
    UART_FBRD(n) = div64 & 0x3Fu;
    UART_LCRH(n) = UART_LCRH_8N1_FIFO;   /* also latches the divisor */
    UART_IFLS(n) = 0u;                   /* RX interrupt at 1/8 full (then the RX timeout) */
    UART_ICR(n) = 0x7FFu;
    UART_IM(n) = UART_IM_RX;
    UART_CTL(n) = UART_CTL_ENABLE;
}

/* Enables the line at `priority` and runs its handler once: bytes that arrived before the UART
 * was set up (the set-up clears its interrupt flags) are read, not left waiting for the next. */
void board_irq_enable(unsigned irq, uint8_t priority)
{
    NVIC_IPR(irq) = priority;
    NVIC_ISER0 = 1u << irq;
    NVIC_ISPR0 = 1u << irq;
}

/* SysTick every `cycles` core clock cycles (1 .. 2^24), at `priority`. */
void board_tick_start(uint32_t cycles, uint8_t priority)
{
    SCB_SHPR3 = (SCB_SHPR3 & 0x00FFFFFFu) | ((uint32_t)priority << 24);
    SYST_RVR = cycles - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_RUN;
}

void board_tick_stop(void)
{
    SYST_CSR = 0u;
}

/* ---- board_boot_id(): TO BE COMPLETED for protocol v3 -------------------------------------
 * A value that differs from one boot to the next, so the host can tell a firmware reset from a
 * link hiccup (the boot id of protocol v3's handshake).  What is here is a placeholder with two
 * weak sources: SRAM that the reset handler leaves alone (.noinit: random-ish after power-up on
 * real silicon; QEMU zeroes RAM, so `emulate --target lm3s6965evb` writes 8 random bytes there
 * at reset with QEMU's generic loader, as a power-up would leave them), with a counter kept in it
 * (survives a warm reset), and the SysTick phase at the call.  A product should use a true source: a hardware RNG, a counter in flash or
 * EEPROM incremented at boot, or ADC noise.  Never returns 0. */
struct boot_state {
    uint32_t noise[8];   /* first: at 0x2000FFC0, where the emulator writes its random seed */
    uint32_t count;
};
__attribute__((section(".noinit"))) static struct boot_state boot_state;

uint32_t board_boot_id(void)
{
    uint32_t h = 2166136261u;  /* FNV-1a over the noise, the counter and the SysTick phase */
    unsigned i;
    boot_state.count++;
    for (i = 0u; i < 8u; ++i) {
        h = (h ^ boot_state.noise[i]) * 16777619u;
    }
    h = (h ^ boot_state.count) * 16777619u;
    h = (h ^ SYST_CVR) * 16777619u;
    boot_state.noise[boot_state.count & 7u] ^= h;
    return h ? h : 1u;
}
