/* omni_emulator_log.h -- the emulator's per-tick CSV log: a lock-free single-producer ring the
 * control tick copies a fixed-size record into, and a writer thread that formats the records and
 * writes them to the file in place every 20 ms (flushed: a killed emulator leaves the rows up to
 * then), so file I/O never delays a tick.  Part of omni_emulator.c (one translation
 * unit, included after omni_receiver.h); Linux/POSIX, C11 atomics. */
#ifndef OMNI_EMULATOR_LOG_H
#define OMNI_EMULATOR_LOG_H

#include <errno.h>
#include <inttypes.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stdio.h>
#include <time.h>

#define LOG_RING 65536u          /* records: 65 s at 1 kHz before a stalled writer drops rows */
#define LOG_CHUNK (256u * 1024u) /* bytes formatted before one write() */
#define OMNI_EMULATOR_MAX_WHEELS 8

typedef struct {
    int64_t t_ns;
    uint16_t seq;
    uint8_t state;
    int16_t w[OMNI_EMULATOR_MAX_WHEELS];
} log_row_t;

static log_row_t ring[LOG_RING];
static atomic_uint ring_head;      /* written by the tick (producer) */
static atomic_uint ring_tail;      /* written by the writer thread (consumer) */
static atomic_bool ring_closed;
static unsigned long long rows_dropped;

typedef struct {
    FILE *file;
    unsigned wheels;
    unsigned long long rows;
    int error;
} writer_t;

static size_t format_row(char *out, const log_row_t *row, unsigned wheels)
{
    int n = sprintf(out, "%" PRId64 ",%s,%u", row->t_ns, omni_rx_state_name(row->state),
                    (unsigned)row->seq);
    for (unsigned i = 0; i < wheels; ++i) {
        n += sprintf(out + n, ",%d", row->w[i]);
    }
    out[n++] = '\n';
    return (size_t)n;
}

/* Write the formatted rows and flush them to the file (a kill -9 loses at most the last round). */
static void write_chunk(writer_t *wr, const char *chunk, size_t *used)
{
    if (*used && !wr->error && (fwrite(chunk, 1, *used, wr->file) != *used || fflush(wr->file) != 0)) {
        wr->error = errno ? errno : EIO;
    }
    *used = 0;
}

static void *writer_main(void *arg)
{
    writer_t *wr = arg;
    static char chunk[LOG_CHUNK];
    size_t used = 0;
    for (;;) {
        unsigned head = atomic_load_explicit(&ring_head, memory_order_acquire);
        unsigned tail = atomic_load_explicit(&ring_tail, memory_order_relaxed);
        bool closed = atomic_load_explicit(&ring_closed, memory_order_acquire);
        head = atomic_load_explicit(&ring_head, memory_order_acquire); /* after the closed flag */
        while (tail != head) {
            used += format_row(chunk + used, &ring[tail % LOG_RING], wr->wheels);
            tail++;
            wr->rows++;
            if (used > LOG_CHUNK - 256u) {
                atomic_store_explicit(&ring_tail, tail, memory_order_release);
                write_chunk(wr, chunk, &used);
            }
        }
        atomic_store_explicit(&ring_tail, tail, memory_order_release);
        write_chunk(wr, chunk, &used);  /* every round: the file grows as the emulator runs */
        if (closed) {
            break;
        }
        struct timespec nap = {0, 20 * 1000 * 1000};
        nanosleep(&nap, NULL);
    }
    return NULL;
}

static void log_push(int64_t t_ns, const omni_rx_output_t *out, unsigned wheels)
{
    unsigned head = atomic_load_explicit(&ring_head, memory_order_relaxed);
    if (head - atomic_load_explicit(&ring_tail, memory_order_acquire) >= LOG_RING) {
        rows_dropped++;
        return;
    }
    log_row_t *row = &ring[head % LOG_RING];
    row->t_ns = t_ns;
    row->seq = out->seq;
    row->state = out->state;
    for (unsigned i = 0; i < wheels; ++i) {
        row->w[i] = out->wheel_lsb[i];
    }
    atomic_store_explicit(&ring_head, head + 1u, memory_order_release);
}

#endif /* OMNI_EMULATOR_LOG_H */
