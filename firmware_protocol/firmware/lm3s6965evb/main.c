/* main.c -- the omnistream receiver (firmware_protocol/c/omni_receiver.h, unmodified) as the
 * firmware of a Stellaris LM3S6965 (Cortex-M3), as QEMU's lm3s6965evb runs it.  The skeleton of
 * PROTOCOL.md section 9 on a real part:
 *
 *   UART0 RX interrupt  -> omni_rx_feed_serial              (the receive ISR, highest priority)
 *   SysTick at the rate -> omni_rx_tick, omni_rx_snapshot   (the control tick, below it)
 *                          the applied output -> the trace port (trace.c; on a robot: the motors)
 *                          omni_rx_poll_serial_tx -> STATUS frames queued for UART0
 *   idle loop           -> UART0 TX of the queued frames, UART1 TX of the trace records, WFI
 *
 * Build-time configuration (-D, defaults below): OMNI_FW_WHEELS, OMNI_FW_RATE_MHZ,
 * OMNI_FW_ACCEL_STEP_LSB, OMNI_FW_SCALE (a float literal), OMNI_FW_MODES, OMNI_FW_BASE_ID,
 * OMNI_FW_BAUD.  `python -m firmware_protocol emulate --target lm3s6965evb` builds it with the
 * options it is given (firmware_protocol/qemu_build.py) and runs it under QEMU. */
#include <string.h>

#define OMNI_RECEIVER_IMPLEMENTATION  /* this file holds the receiver's one definition */
#include "omni_receiver.h"
#include "board.h"
#include "trace.h"

#ifndef OMNI_FW_WHEELS
#define OMNI_FW_WHEELS 3u
#endif
#ifndef OMNI_FW_RATE_MHZ
#define OMNI_FW_RATE_MHZ 1000000uL          /* 1 kHz */
#endif
#ifndef OMNI_FW_ACCEL_STEP_LSB
#define OMNI_FW_ACCEL_STEP_LSB 40u
#endif
#ifndef OMNI_FW_SCALE
#define OMNI_FW_SCALE 0.01f
#endif
#ifndef OMNI_FW_MODES
#define OMNI_FW_MODES (OMNI_MODE_LIVE | OMNI_MODE_BUFFERED)
#endif
#ifndef OMNI_FW_BASE_ID
#define OMNI_FW_BASE_ID OMNI_DEFAULT_BASE_ID
#endif
#ifndef OMNI_FW_BAUD
#define OMNI_FW_BAUD 1000000uL
#endif

/* SysTick cycles per tick: exact, and within its 24-bit counter (#if arithmetic is 64-bit). */
#define TICK_CYCLES ((uint32_t)((uint64_t)BOARD_CPU_HZ * 1000u / OMNI_FW_RATE_MHZ))
#if BOARD_CPU_HZ * 1000u % OMNI_FW_RATE_MHZ != 0u
#error "OMNI_FW_RATE_MHZ must divide the core clock (BOARD_CPU_HZ x 1000 mHz)"
#endif
#if BOARD_CPU_HZ * 1000u / OMNI_FW_RATE_MHZ > 0x1000000u
#error "OMNI_FW_RATE_MHZ too low for the 24-bit SysTick"
#endif

#define LINK_UART 0u
#define TX_BYTES 256u              /* STATUS frames queued for UART0 (a power of two) */
#define BOARD_VALUES 8u            /* board counters in the final report, before the receiver's */
#define RX_VALUES (sizeof(omni_rx_counters_t) / sizeof(uint32_t))
typedef char rx_counters_are_words[sizeof(omni_rx_counters_t) % sizeof(uint32_t) == 0u ? 1 : -1];

static omni_rx_t rx;               /* sizeof rx is the receiver's RAM */

/* written by the UART0 ISR */
static volatile uint32_t rx_bytes, rx_frames, rx_errors;
/* written by the control tick */
static volatile uint32_t tick_count, tick_overruns, tx_frames;
static uint8_t tx_queue[TX_BYTES];
static volatile uint32_t tx_head;  /* tick: bytes queued */
static volatile uint32_t tx_tail;  /* idle loop: bytes sent */

static void protocol_init(uint32_t boot_id)
{
    omni_rx_config_t cfg;
    memset(&cfg, 0, sizeof cfg);   /* a field a later receiver adds starts at zero */
    cfg.wheels = OMNI_FW_WHEELS;
    cfg.base_id = OMNI_FW_BASE_ID;
    cfg.accel_step_lsb = OMNI_FW_ACCEL_STEP_LSB;
    cfg.rate_mhz = OMNI_FW_RATE_MHZ;
    cfg.scale_radps_per_lsb = OMNI_FW_SCALE;
    cfg.modes = OMNI_FW_MODES;
    cfg.boot_id = (uint16_t)(boot_id ^ (boot_id >> 16));  /* the wire carries 16 bits */
    omni_rx_init(&rx, &cfg);
}

/* The receive ISR: everything in the RX FIFO to the receiver (it takes any chunking), until the
 * FIFO is empty: the interrupt flag is cleared first, and a byte left behind would raise no new
 * one (QEMU's PL011 models no receive timeout). */
void uart0_handler(void)
{
    uint8_t bytes[16];
    size_t n;
    UART_ICR(LINK_UART) = UART_IM_RX;
    do {
        for (n = 0u; n < sizeof bytes && !(UART_FR(LINK_UART) & UART_FR_RXFE); ++n) {
            uint32_t dr = UART_DR(LINK_UART);
            if (dr & UART_DR_ERRORS) {
                rx_errors++;   /* overrun, break, parity or framing: the frame's CRC rejects it */
            }
            bytes[n] = (uint8_t)dr;
            rx_frames += bytes[n] == 0u;   /* the COBS frame delimiter */
        }
        rx_bytes += n;
        omni_rx_feed_serial(&rx, bytes, n);
    } while (n == sizeof bytes);
}

/* Control tick: the STATUS frames the receiver has due, into the UART0 queue while they fit (a
 * frame that does not fit stays due in the receiver). */
static void queue_status_frames(void)
{
    uint8_t frame[OMNI_SERIAL_MAX_FRAME];
    size_t len, i;
    while (TX_BYTES - (tx_head - tx_tail) >= sizeof frame
           && (len = omni_rx_poll_serial_tx(&rx, frame, sizeof frame)) != 0u) {
        for (i = 0u; i < len; ++i) {
            tx_queue[(tx_head + i) % TX_BYTES] = frame[i];
        }
        OMNI_RX_BARRIER();
        tx_head = tx_head + len;
        tx_frames++;
    }
}

/* The control tick, once per period. */
void systick_handler(void)
{
    omni_rx_output_t out;
    uint32_t tick = tick_count;
    if (trace_halt_due(tick)) {
        board_tick_stop();
        return;
    }
    omni_rx_tick(&rx);
    omni_rx_snapshot(&rx, &out);
    trace_tick(tick, out.state, out.seq, out.wheel_lsb);  /* on a robot: motors_set_speed_lsb() */
    queue_status_frames();
    tick_count = tick + 1u;
    if (SCB_ICSR & ICSR_PENDSTSET) {
        tick_overruns++;   /* the next tick came due before this one ended */
    }
}

/* Idle loop: the queued STATUS bytes out of UART0. */
static void send_status_bytes(void)
{
    while (tx_tail != tx_head) {
        OMNI_RX_BARRIER();   /* the bytes are read after the tick's tx_head that covers them */
        board_uart_putc(LINK_UART, tx_queue[tx_tail % TX_BYTES]);
        tx_tail = tx_tail + 1u;
    }
}

/* After the host's halt: the board's counters, then the receiver's, out of the trace port. */
static void report(void)
{
    omni_rx_output_t out;
    uint32_t values[BOARD_VALUES + RX_VALUES];
    omni_rx_snapshot(&rx, &out);
    values[0] = tick_count;
    values[1] = tick_overruns;
    values[2] = rx_bytes;
    values[3] = rx_frames;
    values[4] = rx_errors;
    values[5] = tx_frames;
    values[6] = trace_dropped();
    values[7] = out.state;
    memcpy(values + BOARD_VALUES, &out.counters, sizeof out.counters);
    trace_final(values, BOARD_VALUES + RX_VALUES, out.state, tick_count);
}

int main(void)
{
    trace_boot_t boot = {OMNI_FW_WHEELS, OMNI_FW_MODES, OMNI_FW_ACCEL_STEP_LSB, OMNI_FW_RATE_MHZ,
                         0u, BOARD_VALUES + RX_VALUES};
    board_clock_init();
    boot.boot_id = board_boot_id();
    protocol_init(boot.boot_id);
    trace_init(OMNI_FW_BAUD, &boot);
    board_uart_init(LINK_UART, OMNI_FW_BAUD);
    board_irq_enable(IRQ_UART0, PRIO_UART0);
    board_tick_start(TICK_CYCLES, PRIO_TICK);
    for (;;) {
        send_status_bytes();
        trace_flush();
        if (trace_halted()) {
            report();
            break;
        }
        board_irq_off();
        if (tx_tail == tx_head && !trace_pending() && !trace_halted()) {
            board_wait();
        }
        board_irq_on();
    }
    for (;;) {
        board_wait();
    }
}
