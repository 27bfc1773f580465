/* trace.c -- the trace port of trace.h: a single-producer (the control tick) single-consumer (the
 * idle loop) ring of records in RAM, sent out UART1 from the idle loop, so the tick never waits on
 * a UART; and the host's halt command, received by the UART1 interrupt. */
#include <string.h>

#include "board.h"
#include "trace.h"

#define TRACE_UART 1u
#define BARRIER() __asm__ __volatile__("" ::: "memory")

static uint8_t ring[TRACE_RECORDS][TRACE_RECORD_BYTES];
static volatile uint32_t head;          /* written by the tick: records pushed */
static volatile uint32_t tail;          /* written by the idle loop: records sent */
static uint32_t dropped;                /* tick: records lost to a full ring */
static uint8_t wheels;
static volatile uint32_t halt_at = 0xFFFFFFFFu;  /* UART1 ISR: the tick to halt before */
static volatile uint8_t halted;                 /* tick: the tick is stopped */

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }

static void put32(uint8_t *p, uint32_t v)
{
    put16(p, (uint16_t)v);
    put16(p + 2, (uint16_t)(v >> 16));
}

static void send(const uint8_t *record)
{
    unsigned i;
    for (i = 0u; i < TRACE_RECORD_BYTES; ++i) {
        board_uart_putc(TRACE_UART, record[i]);
    }
}

void trace_init(uint32_t baud, const trace_boot_t *boot)
{
    uint8_t r[TRACE_RECORD_BYTES] = {0xB0u, TRACE_VERSION};
    wheels = boot->wheels;
    board_uart_init(TRACE_UART, baud);
    board_irq_enable(IRQ_UART1, PRIO_UART1);
    r[2] = boot->wheels;
    r[3] = boot->modes;
    put32(r + 4, boot->rate_mhz);
    put32(r + 8, boot->boot_id);
    put16(r + 12, boot->accel_step_lsb);
    r[14] = boot->values;
    send(r);
}

/* One TICK record (and a MORE record beyond 4 wheels), or none, counted, when the ring is full. */
void trace_tick(uint32_t tick, uint8_t state, uint16_t seq, const int16_t *wheel_lsb)
{
    unsigned records = wheels > 4u ? 2u : 1u, k, i;
    uint32_t h = head;
    if (TRACE_RECORDS - (h - tail) < records) {
        dropped++;
        return;
    }
    for (k = 0u; k < records; ++k) {
        uint8_t *r = ring[(h + k) % TRACE_RECORDS];
        memset(r, 0, TRACE_RECORD_BYTES);
        r[0] = k ? 0xA2u : 0xA1u;
        r[1] = k ? 0u : state;
        put16(r + 2, k ? 0u : seq);
        put32(r + 4, tick);
        for (i = 4u * k; i < wheels && i < 4u * k + 4u; ++i) {
            put16(r + 8 + 2u * (i - 4u * k), (uint16_t)wheel_lsb[i]);
        }
    }
    BARRIER();       /* the records are written before the idle loop may see them */
    head = h + records;
}

void trace_flush(void)
{
    while (tail != head) {
        BARRIER();
        send(ring[tail % TRACE_RECORDS]);
        BARRIER();   /* sent before the slot is handed back to the tick */
        tail = tail + 1u;
    }
}

int trace_pending(void)
{
    return tail != head;
}

int trace_halt_due(uint32_t tick)
{
    if (tick < halt_at) {
        return 0;
    }
    halted = 1u;
    return 1;
}

int trace_halted(void)
{
    return halted;
}

uint32_t trace_dropped(void)
{
    return dropped;
}

void trace_final(const uint32_t *values, unsigned count, uint8_t state, uint32_t ticks)
{
    uint8_t r[TRACE_RECORD_BYTES];
    unsigned first, i;
    trace_flush();
    for (first = 0u; first < count; first += 3u) {
        memset(r, 0, sizeof r);
        r[0] = 0xC0u;
        r[1] = (uint8_t)first;
        r[2] = (uint8_t)count;
        for (i = 0u; i < 3u && first + i < count; ++i) {
            put32(r + 4 + 4u * i, values[first + i]);
        }
        send(r);
    }
    memset(r, 0, sizeof r);
    r[0] = 0xE0u;
    r[1] = state;
    put32(r + 4, ticks);
    send(r);
}

/* UART1 RX: the host's 5-byte halt command ('H', tick u32 little-endian). */
void uart1_handler(void)
{
    static uint8_t cmd[5];
    static unsigned got;
    UART_ICR(TRACE_UART) = UART_IM_RX;
    while (!(UART_FR(TRACE_UART) & UART_FR_RXFE)) {
        uint8_t byte = (uint8_t)UART_DR(TRACE_UART);
        if (got == 0u && byte != 'H') {
            continue;
        }
        cmd[got++] = byte;
        if (got == sizeof cmd) {
            halt_at = (uint32_t)cmd[1] | (uint32_t)cmd[2] << 8 | (uint32_t)cmd[3] << 16
                      | (uint32_t)cmd[4] << 24;
            got = 0u;
        }
    }
}
