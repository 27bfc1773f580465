/* omni_receiver.h -- the firmware receiver of the omnistream native protocol (v3): one state machine
 * (DISARMED / ARMED / STOPPING / LATCHED) for CAN and serial, live ticks and buffered playback,
 * sessions (boot id, session id, free-running tick counter), the handshake and the STATUS pages.
 * PROTOCOL.md, section "Receiver", is its specification; firmware_protocol/receiver.py is its Python
 * twin (a test feeds both the same scripts and compares every tick).
 *
 * Hand-written (not generated).  C99, also valid C++; no allocation, no floating-point arithmetic
 * (the scale is only compared bit for bit), no double, no 64-bit division.  The caller owns the
 * storage of omni_rx_t (a static variable: sizeof(omni_rx_t) is its RAM).
 *
 * One definition, many users (as the exported tables' OMNI_TABLE_IMPLEMENTATION):
 *     in exactly ONE .c file:   #define OMNI_RECEIVER_IMPLEMENTATION
 *                               #include "omni_receiver.h"
 *     everywhere else:          #include "omni_receiver.h"     (types and declarations only)
 * The tunables below change the layout of omni_rx_t: define them for the whole build (-D on the
 * command line), never in one file only.
 *
 * Concurrency contract (single-core MCU):
 *   - omni_rx_feed_can / omni_rx_feed_serial run in the receive ISR(s).  Both may be used, at the
 *     same interrupt priority (never nested with each other).
 *   - omni_rx_tick, omni_rx_poll_can_tx, omni_rx_poll_serial_tx, omni_rx_report_errors and the
 *     FEEDBACK builders run in the control context: the periodic control tick.  It may run below
 *     the receive ISR (the ISR preempts it) or above it (it preempts the ISR): both are safe, no
 *     function ever waits for the other context (a ring slot the ISR is rewriting when its row is
 *     due is played as a hole and counted in slot_busy).
 *   - omni_rx_snapshot runs in any context, an ISR included.
 *   - omni_rx_init runs before the ISRs are enabled.
 * Data flows ISR -> tick through a single-producer single-consumer event FIFO, the ring's per-slot
 * sequence counters and a sequence-counted sticky STOP; tick -> anyone through a double-buffered
 * snapshot with a publish counter.  Each shared word is written by one context only.  This needs
 * aligned 32-bit loads and stores to be atomic (any 32-bit MCU).  OMNI_RX_BARRIER() orders the plain
 * stores around the shared counters: a compiler barrier with GCC/Clang (enough on one core); define
 * it as a full memory barrier (e.g. __DMB()) on a multi-core part.  Another compiler must define it.
 *
 * Tunables (define before including, for the whole build): OMNI_BUFFER_ROWS (ring rows, a power of
 * two, default 256), OMNI_RX_EVENTS (event FIFO entries, a power of two, default 16), OMNI_RX_SEGMENTS
 * (segments mode, PROTOCOL.md 5.8: a ring of that many pieces per wheel, a power of two 2..16; 0 or
 * undefined: no segments) and OMNI_RX_SEG_WHEELS (the wheels those rings are sized for, default 8;
 * a firmware with more wheels does not advertise segments).
 */
#ifndef OMNI_RECEIVER_H
#define OMNI_RECEIVER_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "omni_player.h"
#include "omni_protocol.h"

#ifndef OMNI_RX_SEGMENTS
#define OMNI_RX_SEGMENTS 0u
#endif
#ifndef OMNI_RX_SEG_WHEELS
#define OMNI_RX_SEG_WHEELS OMNI_MAX_WHEELS
#endif
#if OMNI_RX_SEGMENTS != 0
#if (OMNI_RX_SEGMENTS & (OMNI_RX_SEGMENTS - 1u)) != 0u || OMNI_RX_SEGMENTS < 2u || OMNI_RX_SEGMENTS > OMNI_SEGMENT_RING_MAX
#error "OMNI_RX_SEGMENTS must be 0 or a power of two, 2 .. 16"
#endif
#if OMNI_RX_SEG_WHEELS < 1 || OMNI_RX_SEG_WHEELS > OMNI_MAX_WHEELS
#error "OMNI_RX_SEG_WHEELS must be 1 .. 8"
#endif
#include "omni_segments.h"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#ifndef OMNI_RX_EVENTS
#define OMNI_RX_EVENTS 16u
#endif
#ifndef OMNI_RX_BARRIER
#if defined(__GNUC__)
#define OMNI_RX_BARRIER() __asm__ __volatile__("" ::: "memory")
#else
#error "omni_receiver.h: define OMNI_RX_BARRIER() for this compiler (a compiler barrier on one core, a memory barrier such as __DMB() on several)"
#endif
#endif

#if (OMNI_BUFFER_ROWS & (OMNI_BUFFER_ROWS - 1u)) != 0u || OMNI_BUFFER_ROWS < 2u || OMNI_BUFFER_ROWS > 32768u
#error "OMNI_BUFFER_ROWS must be a power of two, 2 .. 32768"
#endif
#if (OMNI_RX_EVENTS & (OMNI_RX_EVENTS - 1u)) != 0u || OMNI_RX_EVENTS < 2u
#error "OMNI_RX_EVENTS must be a power of two >= 2"
#endif

/* ---- Configuration and output ---------------------------------------------- */

typedef struct {
    uint8_t wheels;              /* 1..8 */
    uint16_t base_id;            /* CAN base id B (<= 0x7F8; a multiple of 8 fits one mask filter) */
    uint16_t accel_step_lsb;     /* largest output change per tick, >= 1 */
    uint32_t rate_mhz;           /* the control tick rate, mHz (1 kHz = 1000000) */
    float scale_radps_per_lsb;   /* compared bit for bit with the host's, never computed with */
    uint8_t modes;               /* OMNI_MODE_LIVE | OMNI_MODE_BUFFERED [| OMNI_MODE_SEGMENTS, when built
                                    with OMNI_RX_SEGMENTS] supported; others are dropped at init */
    uint16_t boot_id;            /* drawn at each boot: a hardware RNG, ADC noise, or a counter kept in
                                    backup RAM / flash and incremented at boot (PROTOCOL.md 5.5) */
} omni_rx_config_t;

typedef struct {
    /* written by the receive ISR */
    uint32_t crc;            /* CAN tick with a CRC-8 mismatch */
    uint32_t missing;        /* SYNC before every setpoint frame of its tick */
    uint32_t bad_frame;      /* frame of the block: extended, remote, DLC code > 8, wrong DLC, unknown opcode */
    uint32_t serial;         /* serial frames rejected by the decoder (COBS, length, CRC, type) */
    uint32_t wrong_count;    /* serial SETPOINT whose n is not the configured wheel count */
    uint32_t rejected_rows;  /* row of the wrong mode (QUEUE in live, plain in buffered) or outside the ring */
    uint32_t overflow;       /* event FIFO full: a live tick or control dropped */
    uint32_t queued;         /* rows stored in the ring */
    /* written by the control tick */
    uint32_t applied;        /* rows that set the target at a tick */
    uint32_t seq_gaps;       /* applied seq not previous + 1 while ARMED */
    uint32_t duplicates;     /* live row with the seq just applied (ignored, does not feed the watchdog) */
    uint32_t overwritten;    /* live row replaced by a newer one before it reached a tick */
    uint32_t ignored;        /* row or control not allowed in the current state (no session edge, STOPPING, LATCHED, mode) */
    uint32_t watchdog_trips; /* ARMED without a fresh row for OMNI_WATCHDOG_MS worth of ticks */
    uint32_t ramp_ticks;     /* ticks where the accel step limited the output */
    uint32_t holes;          /* buffered: row not played at its tick (missing or busy; previous target held) */
    uint32_t underruns;      /* buffered: ring empty before LAST (ramp to zero) */
    uint32_t stops;          /* STOP frames */
    uint32_t emergencies;    /* STOP frames that latched (reason 3 or unknown) */
    uint32_t config_errors;  /* CONFIG answered with a non-zero result */
    uint32_t stale;          /* live row more than OMNI_SEQ_WINDOW ahead of the last applied, or behind it */
    uint32_t slot_busy;      /* buffered: the ISR was rewriting the row's slot at its tick (played as a hole) */
    /* segments mode (always present; zero in a firmware without OMNI_RX_SEGMENTS) */
    uint32_t queued_pieces;  /* receive ISR: pieces stored in a wheel's ring */
    uint32_t rejected_pieces; /* receive ISR: pieces refused (mode, wheel, window, length 0, n != degree + 1) */
    uint32_t broken_pieces;  /* receive ISR: CAN pieces dropped for a lost or out-of-order fragment */
    uint32_t skipped_pieces; /* control tick: pieces never played (every tick of theirs had passed, or the next was due) */
} omni_rx_counters_t;

typedef struct {
    uint32_t ticks;                   /* omni_rx_tick calls since boot (the free-running tick counter) */
    uint8_t state;                    /* OMNI_STATE_* */
    uint8_t mode;                     /* OMNI_MODE_LIVE, OMNI_MODE_BUFFERED or OMNI_MODE_SEGMENTS */
    uint8_t status;                   /* OMNI_STATUS_* bits */
    uint8_t playing;                  /* buffered: 1 while the ring plays */
    uint16_t seq;                     /* seq of the last applied row */
    uint16_t play;                    /* buffered, segments: seq of the next row (tick) to play */
    uint16_t level;                   /* buffered: rows queued ahead of play, holes included;
                                         segments: ticks every wheel covers without a gap ahead of play */
    uint16_t session;                 /* session id of the last accepted CONFIG, 0 before any */
    int16_t wheel_lsb[OMNI_MAX_WHEELS]; /* the applied output (wheels used), LSB */
    omni_rx_counters_t counters;
} omni_rx_output_t;

/* ---- Internal types (the storage is the caller's; the fields are not an API) ---- */

#define OMNI_RX_EV_ROW 1u          /* event types, receive ISR -> tick */
#define OMNI_RX_EV_STOP 2u
#define OMNI_RX_EV_CONFIG 3u
#define OMNI_RX_EV_CONFIG_BAD 4u
#define OMNI_RX_EV_PLAY 5u
#define OMNI_RX_EV_HOLD 6u
#define OMNI_RX_EV_CLEAR 7u
#define OMNI_RX_EV_END 8u
#define OMNI_RX_TX_ECHO_A 0x001u   /* STATUS pages due, sent lowest bit first */
#define OMNI_RX_TX_ECHO_B 0x002u
#define OMNI_RX_TX_STATE 0x004u
#define OMNI_RX_TX_CLOCK 0x008u
#define OMNI_RX_TX_BUFFER 0x010u
#define OMNI_RX_TX_COUNTERS 0x020u
#define OMNI_RX_TX_FAULTS 0x040u
#define OMNI_RX_TX_LINK 0x080u
#define OMNI_RX_TX_ROWS 0x100u
#define OMNI_RX_TX_PIECES 0x200u

typedef struct {
    uint16_t seq;
    uint8_t flags;
    int16_t wheel[OMNI_MAX_WHEELS];
} omni_rx_row_t;

typedef struct {
    uint8_t type;                /* OMNI_RX_EV_* */
    uint8_t code;                /* STOP reason, CONFIG mode */
    uint16_t epoch;              /* STOP, CLEAR: the ring epoch they start */
    uint16_t seq;                /* CLEAR: the play index; CONFIG: accel step; END: the end tick */
    uint16_t session;            /* CONFIG */
    uint8_t wheels;              /* CONFIG */
    uint32_t rate_mhz;           /* CONFIG */
    uint32_t scale_bits;         /* CONFIG */
    omni_rx_row_t row;           /* ROW */
} omni_rx_event_t;

typedef struct {
    volatile uint32_t version;   /* odd while the receive ISR writes the slot */
    uint16_t epoch;              /* 0: never written or scrubbed */
    omni_rx_row_t row;
} omni_rx_slot_t;

#if OMNI_RX_SEGMENTS
typedef struct {
    volatile uint32_t version;   /* odd while the receive ISR writes the slot */
    uint16_t epoch;              /* 0: never written or scrubbed */
    uint16_t num;                /* the piece's number in its wheel's run (from 0 at CLEAR) */
    uint16_t start;              /* its first tick (row seq space) */
    uint32_t words[1u + OMNI_SEGMENT_MAX_COEFFS];  /* head, C0..C3 (unused: 0): omni_seg_eval's piece */
} omni_rx_seg_slot_t;

typedef struct {                 /* one wheel's place in its pieces (control tick only) */
    uint32_t words[1u + OMNI_SEGMENT_MAX_COEFFS];  /* the piece loaded (a copy of its slot) */
    uint16_t num;                /* number of the piece loaded, or awaited */
    uint16_t start;              /* its first tick */
    uint16_t through_num;        /* the first piece not known to follow without a gap */
    uint16_t through_tick;       /* where that gapless run ends */
    int16_t last;                /* the last value (held in a hole) */
    uint8_t loaded, played;
} omni_rx_seg_wheel_t;

typedef struct {                 /* a CAN piece being assembled (receive ISR only) */
    uint8_t active, discarding, dropped, wheel, num5, next, need, have;  /* dropped: wheel | num mod 8 << 5 */
    uint16_t start;
    uint32_t head;
    uint8_t bytes[4u * OMNI_SEGMENT_MAX_COEFFS];
} omni_rx_seg_asm_t;
#endif

struct omni_rx {
    omni_rx_config_t cfg;
    uint32_t watchdog_ticks;     /* OMNI_WATCHDOG_MS at the configured rate, >= 1 */
    uint32_t status_ticks;       /* OMNI_STATUS_PERIOD_MS at the configured rate, >= 1 */
    uint32_t end_wait_ticks;     /* OMNI_END_WAIT_MS at the configured rate, >= 1 */
    uint8_t banks;               /* setpoint frames per CAN tick */
    /* receive ISR only */
    uint8_t latched[2][8];
    uint8_t received;            /* bit b: setpoint frame b arrived since the last SYNC */
    uint8_t cfg_stage, cfg_token, cfg_a_wheels, cfg_a_mode; /* stage 1: SESSION seen, 2: CONFIG_A too */
    uint16_t cfg_session;
    uint32_t cfg_a_rate;
    uint16_t isr_epoch, isr_base, isr_head, scrub;
    omni_serial_decoder_t serial;
    /* receive ISR -> control tick */
    omni_rx_event_t events[OMNI_RX_EVENTS];
    volatile uint32_t ev_head;   /* written by the ISR */
    volatile uint32_t stop_seq;  /* ISR: odd while it writes the sticky STOP, +2 per STOP kept aside */
    volatile uint8_t stop_sticky_reason;
    volatile uint16_t stop_sticky_epoch;
    volatile uint32_t head_pub;  /* ISR: (epoch << 16) | one past the furthest row queued */
    omni_rx_slot_t ring[OMNI_BUFFER_ROWS];
    /* control tick -> receive ISR */
    volatile uint32_t ev_tail;   /* written by the tick */
    volatile uint32_t stop_seen; /* the stop_seq the tick took */
    volatile uint32_t play_pub;  /* (epoch << 16) | play index */
    volatile uint8_t mode_pub;
    /* control tick only */
    uint8_t state, mode, status, playing, unlatch_ok, row_this_tick, prev_state, errors_latched;
    uint8_t arm_edge;            /* a session edge: the next eligible ENABLE row may arm */
    uint8_t session_open;        /* a handshake's session streams: STATUS every period */
    uint8_t end_due;             /* the LAST row played: the next tick ramps out (the table's end) */
    uint32_t end_wait;           /* ticks left after a table's end: another session's CONFIG is BUSY */
    uint16_t last_seq, play, play_epoch, session;
    uint32_t silent_ticks, period_tick, periods, ticks;
    int16_t target[OMNI_MAX_WHEELS];
    int16_t out[OMNI_MAX_WHEELS];
    uint8_t echo_result;
    uint16_t tx_can, tx_serial;  /* OMNI_RX_TX_* pages due on each link */
    omni_rx_counters_t counters; /* each field written by the one context named in its type */
#if OMNI_RX_SEGMENTS
    /* segments: receive ISR only */
    omni_rx_seg_asm_t seg_asm;
    uint16_t seg_isr_base[OMNI_RX_SEG_WHEELS], seg_isr_head[OMNI_RX_SEG_WHEELS];
    uint8_t seg_scrub_wheel, seg_scrub_slot;   /* the slot the next epoch scrubs */
    /* segments: receive ISR -> control tick */
    volatile uint32_t seg_head_pub[OMNI_RX_SEG_WHEELS];   /* (epoch << 16) | one past the highest number queued */
    omni_rx_seg_slot_t seg_ring[OMNI_RX_SEG_WHEELS][OMNI_RX_SEGMENTS];
    /* segments: control tick -> receive ISR */
    volatile uint32_t seg_base_pub[OMNI_RX_SEG_WHEELS];   /* (epoch << 16) | number of the piece playing or awaited */
    /* segments: control tick only */
    omni_rx_seg_wheel_t seg_wheel[OMNI_RX_SEG_WHEELS];
    uint16_t seg_end;
    uint8_t seg_end_set;
#endif
    /* control tick -> any context */
    omni_rx_output_t pub[2];
    volatile uint32_t pub_count;
};
typedef struct omni_rx omni_rx_t;

/* ---- API ---------------------------------------------------------------------- */

/* Context: before the ISRs run.  Out-of-range settings are clamped (wheels 1..8, accel step >= 1,
 * rate >= 1 mHz, no mode -> live).  Boots DISARMED in live mode (buffered if live is unsupported),
 * with no session; boot is a session edge. */
void omni_rx_init(omni_rx_t *rx, const omni_rx_config_t *cfg);

/* Context: receive ISR.  One received CAN frame: id, IDE (extended) and RTR (remote) bits, the DLC
 * code as received (0..15) and its data.  Frames outside B..B+7 are other nodes' and ignored;
 * extended, remote and DLC > 8 frames of the block are counted (bad_frame) and ignored.  Any
 * standard data frame on B+3 stops (a wrong DLC is counted; no reason byte = EMERGENCY). */
void omni_rx_feed_can(omni_rx_t *rx, uint32_t id, bool extended, bool remote, uint8_t dlc, const uint8_t *data);

/* Context: receive ISR.  Raw bytes off the UART (any chunking). */
void omni_rx_feed_serial(omni_rx_t *rx, const uint8_t *bytes, size_t len);

/* Context: control tick, once per firmware period (1 / rate).  Takes the events the receive ISR
 * posted since the previous tick in arrival order, plays the ring (buffered), runs the watchdog,
 * moves the output by at most the accel step, schedules STATUS pages and publishes the snapshot. */
void omni_rx_tick(omni_rx_t *rx);

/* Context: control tick.  Drive-error bits (OMNI_ERROR_*) for the next STATE page (latched). */
void omni_rx_report_errors(omni_rx_t *rx, uint8_t error_bits);

/* Context: any, an ISR included.  A consistent copy of what the last tick published (the output
 * to apply, the state, the counters).  Lock-free: the tick writes the buffer not being read and
 * then counts the publication; the copy is retried only if a tick completed meanwhile. */
void omni_rx_snapshot(const omni_rx_t *rx, omni_rx_output_t *out);

/* Context: any.  "DISARMED", "ARMED", "STOPPING", "LATCHED" (or "?"). */
const char *omni_rx_state_name(uint8_t state);

/* Context: control tick (after omni_rx_tick).  The next STATUS frame due on CAN, if any: returns
 * true and fills id (B+6), dlc and data.  Call until false. */
bool omni_rx_poll_can_tx(omni_rx_t *rx, uint32_t *id, uint8_t *dlc, uint8_t data[8]);

/* Context: control tick.  The next serial STATUS frame due (0x00, COBS bytes, 0x00) into buf
 * (cap >= OMNI_SERIAL_MAX_FRAME); returns its length, 0 when nothing is due or cap is short. */
size_t omni_rx_poll_serial_tx(omni_rx_t *rx, uint8_t *buf, size_t cap);

/* Context: control tick.  FEEDBACK of the measured speeds (LSB, wheels used) on CAN: fills ids,
 * dlcs (8) and data of 1 or 2 frames; returns the frame count. */
uint8_t omni_rx_feedback_can(const omni_rx_t *rx, const int16_t *measured_lsb, uint32_t ids[2], uint8_t data[2][8]);

/* Context: control tick.  A serial FEEDBACK frame (seq = last applied) into buf; returns its length. */
size_t omni_rx_feedback_serial(const omni_rx_t *rx, const int16_t *measured_lsb, uint8_t buf[OMNI_SERIAL_MAX_FRAME]);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_RECEIVER_H */

/* ==== the one definition (only where OMNI_RECEIVER_IMPLEMENTATION is defined before the include) ==== */
#if defined(OMNI_RECEIVER_IMPLEMENTATION) && !defined(OMNI_RECEIVER_DEFINED)
#define OMNI_RECEIVER_DEFINED

#ifdef __cplusplus
extern "C" {
#endif

/* ---- Helpers --------------------------------------------------------------- */

static uint16_t omni_rx_next_epoch(uint16_t epoch)
{
    epoch = (uint16_t)(epoch + 1u);
    return epoch ? epoch : 1u;   /* 0 marks a never-written or scrubbed slot */
}

/* Ticks in `ms` milliseconds at rate_mhz, rounded down, at least 1 (no 64-bit division). */
static uint32_t omni_rx_ms_ticks(uint32_t ms, uint32_t rate_mhz)
{
    uint32_t ticks = (rate_mhz / 1000000u) * ms + ((rate_mhz % 1000000u) * ms) / 1000000u;
    return ticks ? ticks : 1u;
}

static void omni_rx_zero(void *p, size_t n)
{
    uint8_t *b = (uint8_t *)p;
    size_t i;
    for (i = 0u; i < n; ++i) {
        b[i] = 0u;
    }
}

static bool omni_rx_out_at_zero(const omni_rx_t *rx)
{
    uint8_t i;
    for (i = 0u; i < rx->cfg.wheels; ++i) {
        if (rx->out[i] != 0) {
            return false;
        }
    }
    return true;
}

/* ---- Receive side (receive ISR) ---------------------------------------------- */

static bool omni_rx_room(const omni_rx_t *rx)
{
    return rx->ev_head - rx->ev_tail < OMNI_RX_EVENTS;
}

static void omni_rx_post(omni_rx_t *rx, const omni_rx_event_t *ev)
{
    uint32_t head = rx->ev_head;
    if (!omni_rx_room(rx)) {
        rx->counters.overflow++;
        return;
    }
    rx->events[head & (OMNI_RX_EVENTS - 1u)] = *ev;
    OMNI_RX_BARRIER();
    rx->ev_head = head + 1u;
}

/* The play index the ring window starts at, as far as the ISR knows. */
static uint16_t omni_rx_isr_base(const omni_rx_t *rx)
{
    uint32_t pub = rx->play_pub;
    return ((uint16_t)(pub >> 16) == rx->isr_epoch) ? (uint16_t)(pub & 0xFFFFu) : rx->isr_base;
}

static void omni_rx_slot_write(omni_rx_slot_t *slot, uint16_t epoch, const omni_rx_row_t *row)
{
    uint32_t version = slot->version;
    slot->version = version + 1u;
    OMNI_RX_BARRIER();
    slot->epoch = epoch;
    if (row != NULL) {
        slot->row = *row;
    }
    OMNI_RX_BARRIER();
    slot->version = version + 2u;
}

#if OMNI_RX_SEGMENTS
/* ---- Segments: the receive side (PROTOCOL.md 5.8) ------------------------------ */

/* A new epoch (STOP, CLEAR): every ring is emptied (numbers restart at 0) and one slot scrubbed,
 * round robin, so an old epoch can never pass for the current one (as the row ring). */
static void omni_rx_seg_new_epoch(omni_rx_t *rx)
{
    omni_rx_seg_slot_t *slot = &rx->seg_ring[rx->seg_scrub_wheel][rx->seg_scrub_slot];
    uint32_t version = slot->version;
    uint8_t w;
    slot->version = version + 1u;
    OMNI_RX_BARRIER();
    slot->epoch = 0u;
    OMNI_RX_BARRIER();
    slot->version = version + 2u;
    rx->seg_scrub_slot = (uint8_t)((rx->seg_scrub_slot + 1u) & (OMNI_RX_SEGMENTS - 1u));
    if (rx->seg_scrub_slot == 0u) {
        rx->seg_scrub_wheel = (uint8_t)(rx->seg_scrub_wheel + 1u < OMNI_RX_SEG_WHEELS ? rx->seg_scrub_wheel + 1u : 0u);
    }
    for (w = 0u; w < OMNI_RX_SEG_WHEELS; ++w) {
        rx->seg_isr_base[w] = 0u;
        rx->seg_isr_head[w] = 0u;
        rx->seg_head_pub[w] = (uint32_t)rx->isr_epoch << 16;
    }
}

/* A complete piece (either link): checked, then stored in slot (number mod ring) of its wheel. */
static void omni_rx_seg_piece(omni_rx_t *rx, uint8_t wheel, uint8_t num5, uint16_t start, const uint32_t *words)
{
    omni_rx_seg_slot_t *slot;
    uint32_t pub, version;
    uint16_t base, num, head_dist;
    uint8_t offset, i;
    if (rx->mode_pub != OMNI_MODE_SEGMENTS || wheel >= rx->cfg.wheels || omni_seg_piece_ticks(words[0]) == 0u) {
        rx->counters.rejected_pieces++;
        return;
    }
    pub = rx->seg_base_pub[wheel];
    base = ((uint16_t)(pub >> 16) == rx->isr_epoch) ? (uint16_t)(pub & 0xFFFFu) : rx->seg_isr_base[wheel];
    offset = (uint8_t)((uint8_t)(num5 - (uint8_t)(base & 0xFFu)) & 31u);
    if (offset >= OMNI_RX_SEGMENTS) {
        rx->counters.rejected_pieces++;    /* beyond the ring, or a late copy of a piece played */
        return;
    }
    num = (uint16_t)(base + offset);
    slot = &rx->seg_ring[wheel][num & (OMNI_RX_SEGMENTS - 1u)];
    version = slot->version;
    slot->version = version + 1u;
    OMNI_RX_BARRIER();
    slot->epoch = rx->isr_epoch;
    slot->num = num;
    slot->start = start;
    for (i = 0u; i < 1u + OMNI_SEGMENT_MAX_COEFFS; ++i) {
        slot->words[i] = words[i];
    }
    OMNI_RX_BARRIER();
    slot->version = version + 2u;
    head_dist = (uint16_t)(rx->seg_isr_head[wheel] - base);
    if (head_dist > OMNI_RX_SEGMENTS) {
        head_dist = 0u;
    }
    if ((uint16_t)(offset + 1u) > head_dist) {
        rx->seg_isr_head[wheel] = (uint16_t)(num + 1u);
    }
    rx->seg_head_pub[wheel] = ((uint32_t)rx->isr_epoch << 16) | rx->seg_isr_head[wheel];
    rx->counters.queued_pieces++;
}

/* A partial CAN piece dropped (another CONTROL, or a DATA frame that does not continue it), and a
 * stray DATA frame (tag; stray = 0: none): each broken piece counted once, by wheel and number mod 8. */
static void omni_rx_seg_broken(omni_rx_t *rx, bool stray, uint8_t tag)
{
    omni_rx_seg_asm_t *a = &rx->seg_asm;
    uint8_t ident;
    if (a->active) {
        rx->counters.broken_pieces++;
        a->active = 0u;
        a->discarding = 1u;
        a->dropped = (uint8_t)(a->wheel | (uint8_t)((a->num5 & 7u) << 5));
    }
    if (!stray) {
        return;
    }
    ident = (uint8_t)(tag & 0xE7u);    /* wheel and number mod 8: the tag without its fragment */
    if (!(a->discarding && ident == a->dropped)) {
        rx->counters.broken_pieces++;
    }
    a->discarding = 1u;
    a->dropped = ident;
}

static void omni_rx_seg_data(omni_rx_t *rx, const omni_control_segment_data_t *d)
{
    omni_rx_seg_asm_t *a = &rx->seg_asm;
    uint32_t words[1u + OMNI_SEGMENT_MAX_COEFFS];
    uint8_t i, take;
    if (!a->active || (d->tag & 7u) != a->wheel || ((d->tag >> 3) & 3u) != a->next
        || (d->tag >> 5) != (a->num5 & 7u)) {
        omni_rx_seg_broken(rx, true, d->tag);
        return;
    }
    take = (uint8_t)(a->need - a->have);
    take = take > OMNI_SEGMENT_FRAGMENT_BYTES ? (uint8_t)OMNI_SEGMENT_FRAGMENT_BYTES : take;
    for (i = 0u; i < take; ++i) {
        a->bytes[a->have + i] = d->data[i];
    }
    a->have = (uint8_t)(a->have + take);
    a->next++;
    if (a->have < a->need) {
        return;
    }
    a->active = 0u;
    words[0] = a->head;
    for (i = 0u; i < OMNI_SEGMENT_MAX_COEFFS; ++i) {
        words[1u + i] = (4u * i < a->need) ? omni_get_u32(&a->bytes[4u * i]) : 0u;
    }
    omni_rx_seg_piece(rx, a->wheel, a->num5, a->start, words);
}

/* SEGMENT_HEAD and SEGMENT_DATA (true); any other CONTROL payload drops a partial piece (false). */
static bool omni_rx_seg_control(omni_rx_t *rx, const uint8_t *data, uint8_t len)
{
    omni_control_segment_head_t h;
    omni_control_segment_data_t d;
    omni_rx_seg_asm_t *a = &rx->seg_asm;
    if (omni_unpack_control_segment_head(data, len, &h) == 0) {
        if (a->active) {
            rx->counters.broken_pieces++;
        }
        a->active = 1u;
        a->discarding = 0u;
        a->wheel = (uint8_t)(h.tag & 7u);
        a->num5 = (uint8_t)(h.tag >> 3);
        a->start = h.start;
        a->head = h.head;
        a->need = (uint8_t)(4u * (omni_seg_piece_degree(h.head) + 1u));
        a->have = 0u;
        a->next = 1u;
        return true;
    }
    if (omni_unpack_control_segment_data(data, len, &d) == 0) {
        omni_rx_seg_data(rx, &d);
        return true;
    }
    omni_rx_seg_broken(rx, false, 0u);
    return false;
}

/* A serial SEGMENT: one whole piece. */
static void omni_rx_seg_serial(omni_rx_t *rx, const omni_serial_segment_t *m)
{
    uint32_t words[1u + OMNI_SEGMENT_MAX_COEFFS];
    uint8_t i;
    if (m->n != omni_seg_piece_degree(m->head) + 1u) {
        rx->counters.rejected_pieces++;
        return;
    }
    words[0] = m->head;
    for (i = 0u; i < OMNI_SEGMENT_MAX_COEFFS; ++i) {
        words[1u + i] = (i < m->n) ? (uint32_t)m->coeff[i] : 0u;
    }
    omni_rx_seg_piece(rx, (uint8_t)(m->tag & 7u), (uint8_t)(m->tag >> 3), m->seq, words);
}
#endif

static void omni_rx_queue(omni_rx_t *rx, const omni_rx_row_t *row)
{
    uint16_t base = omni_rx_isr_base(rx);
    uint16_t dist = (uint16_t)(row->seq - base);
    uint16_t head_dist;
    if (dist >= OMNI_BUFFER_ROWS) {
        rx->counters.rejected_rows++;
        return;
    }
    omni_rx_slot_write(&rx->ring[row->seq & (OMNI_BUFFER_ROWS - 1u)], rx->isr_epoch, row);
    head_dist = (uint16_t)(rx->isr_head - base);
    if (head_dist > OMNI_BUFFER_ROWS) {
        head_dist = 0u;                /* everything queued was played: the head is the base */
    }
    if ((uint16_t)(dist + 1u) > head_dist) {
        rx->isr_head = (uint16_t)(row->seq + 1u);
    }
    rx->head_pub = ((uint32_t)rx->isr_epoch << 16) | rx->isr_head;
    rx->counters.queued++;
}

static void omni_rx_deliver(omni_rx_t *rx, const omni_rx_row_t *row)
{
    bool queue = (row->flags & OMNI_FLAG_QUEUE) != 0u;
    bool buffered = rx->mode_pub == OMNI_MODE_BUFFERED;
    omni_rx_event_t ev;
    if (rx->mode_pub == OMNI_MODE_SEGMENTS || queue != buffered) {
        rx->counters.rejected_rows++;
        return;
    }
    if (queue) {
        omni_rx_queue(rx, row);
        return;
    }
    omni_rx_zero(&ev, sizeof ev);
    ev.type = OMNI_RX_EV_ROW;
    ev.row = *row;
    omni_rx_post(rx, &ev);
}

/* A STOP or CLEAR starts a new ring epoch: every queued row is discarded at once.  Each new epoch
 * scrubs one slot (round robin), so an epoch value comes back only after every slot has been
 * rewritten or scrubbed: a slot of an old epoch can never pass for the current one. */
static uint16_t omni_rx_new_epoch(omni_rx_t *rx, uint16_t base)
{
    omni_rx_slot_write(&rx->ring[rx->scrub], 0u, NULL);
    rx->scrub = (uint16_t)((rx->scrub + 1u) & (OMNI_BUFFER_ROWS - 1u));
    rx->isr_epoch = omni_rx_next_epoch(rx->isr_epoch);
    rx->isr_base = base;
    rx->isr_head = base;
    rx->head_pub = ((uint32_t)rx->isr_epoch << 16) | base;
#if OMNI_RX_SEGMENTS
    omni_rx_seg_new_epoch(rx);
#endif
    return rx->isr_epoch;
}

/* A STOP is never lost: with the FIFO full it is kept aside (an emergency dominates), its reason
 * and epoch written between two increments of stop_seq, so the tick never takes a torn pair. */
static void omni_rx_stop(omni_rx_t *rx, uint8_t reason)
{
    omni_rx_event_t ev;
    uint32_t seq;
    omni_rx_zero(&ev, sizeof ev);
    ev.type = OMNI_RX_EV_STOP;
    ev.code = reason;
    ev.epoch = omni_rx_new_epoch(rx, omni_rx_isr_base(rx));
    if (omni_rx_room(rx)) {
        omni_rx_post(rx, &ev);
        return;
    }
    seq = rx->stop_seq;
    if (seq != rx->stop_seen && rx->stop_sticky_reason > OMNI_STOP_FAULT) {
        reason = rx->stop_sticky_reason;
    }
    rx->stop_seq = seq + 1u;
    OMNI_RX_BARRIER();
    rx->stop_sticky_reason = reason;
    rx->stop_sticky_epoch = ev.epoch;
    OMNI_RX_BARRIER();
    rx->stop_seq = seq + 2u;
}

static void omni_rx_config_b(omni_rx_t *rx, uint8_t stage, const omni_control_config_b_t *b)
{
    omni_rx_event_t ev;
    omni_rx_zero(&ev, sizeof ev);
    if (stage == 2u && b->token == rx->cfg_token) {
        ev.type = OMNI_RX_EV_CONFIG;
        ev.code = rx->cfg_a_mode;
        ev.wheels = rx->cfg_a_wheels;
        ev.rate_mhz = rx->cfg_a_rate;
        ev.seq = b->accel_step;
        ev.scale_bits = omni_f32_bits(b->scale);
        ev.session = rx->cfg_session;
    } else {
        ev.type = OMNI_RX_EV_CONFIG_BAD;
    }
    omni_rx_post(rx, &ev);
}

/* SESSION or CONFIG_A, the first two frames of a handshake (the caller checked data[0]); false
 * when the payload does not unpack. */
static bool omni_rx_handshake_frame(omni_rx_t *rx, uint8_t stage, const uint8_t *data, uint8_t len)
{
    omni_control_session_t s;
    omni_control_config_a_t a;
    if (data[0] == OMNI_OP_SESSION) {
        if (omni_unpack_control_session(data, len, &s) != 0) {
            return false;
        }
        if (s.session != 0u) {
            rx->cfg_stage = 1u;
            rx->cfg_token = s.token;
            rx->cfg_session = s.session;
        }
        return true;
    }
    if (omni_unpack_control_config_a(data, len, &a) != 0) {
        return false;
    }
    if (stage == 1u && a.token == rx->cfg_token) {
        rx->cfg_stage = 2u;
        rx->cfg_a_wheels = a.wheels;
        rx->cfg_a_mode = a.mode;
        rx->cfg_a_rate = a.rate_mhz;
    }
    return true;
}

/* One CONTROL payload (CAN B+7 data or the payload of a serial CONTROL frame).  The handshake is
 * SESSION, CONFIG_A, CONFIG_B with one token, nothing else between them. */
static void omni_rx_control(omni_rx_t *rx, const uint8_t *data, uint8_t len)
{
    omni_rx_event_t ev;
    omni_control_config_b_t b;
    omni_control_clear_t clear;
    uint8_t stage = rx->cfg_stage;
#if OMNI_RX_SEGMENTS
    omni_control_segment_end_t end;
#endif
    omni_rx_zero(&ev, sizeof ev);
    rx->cfg_stage = 0u;
    if (len == 0u) {
#if OMNI_RX_SEGMENTS
        (void)omni_rx_seg_control(rx, data, len);  /* drops a partial piece */
#endif
        rx->counters.bad_frame++;
        return;
    }
#if OMNI_RX_SEGMENTS
    if (omni_rx_seg_control(rx, data, len)) {
        return;
    }
#endif
    switch (data[0]) {
    case OMNI_OP_SESSION:
    case OMNI_OP_CONFIG_A:
        if (omni_rx_handshake_frame(rx, stage, data, len)) {
            return;
        }
        break;
    case OMNI_OP_CONFIG_B:
        if (omni_unpack_control_config_b(data, len, &b) != 0) {
            break;
        }
        omni_rx_config_b(rx, stage, &b);
        return;
    case OMNI_OP_PLAY:
    case OMNI_OP_HOLD:
        if (len != OMNI_LEN_CONTROL_PLAY) {
            break;
        }
        ev.type = (data[0] == OMNI_OP_PLAY) ? (uint8_t)OMNI_RX_EV_PLAY : (uint8_t)OMNI_RX_EV_HOLD;
        omni_rx_post(rx, &ev);
        return;
    case OMNI_OP_CLEAR:
        if (omni_unpack_control_clear(data, len, &clear) != 0) {
            break;
        }
        if (!omni_rx_room(rx)) {
            rx->counters.overflow++;   /* dropped before it starts an epoch the tick never learns of */
            return;
        }
        ev.type = OMNI_RX_EV_CLEAR;
        ev.seq = clear.seq;
        ev.epoch = omni_rx_new_epoch(rx, clear.seq);
        omni_rx_post(rx, &ev);
        return;
#if OMNI_RX_SEGMENTS
    case OMNI_OP_SEGMENT_END:
        if (omni_unpack_control_segment_end(data, len, &end) != 0) {
            break;
        }
        ev.type = OMNI_RX_EV_END;
        ev.seq = end.end;
        ev.epoch = rx->isr_epoch;
        omni_rx_post(rx, &ev);
        return;
#endif
    default:
        break;
    }
    rx->counters.bad_frame++;
}

static void omni_rx_sync(omni_rx_t *rx, const uint8_t *data, uint8_t dlc)
{
    uint8_t complete = (uint8_t)(rx->received == (uint8_t)((1u << rx->banks) - 1u));
    uint8_t crc = OMNI_CRC8_INIT;
    uint8_t b, i;
    omni_rx_row_t row;
    rx->received = 0u;
    if (dlc != OMNI_CAN_DLC_SYNC) {
        rx->counters.bad_frame++;
        return;
    }
    if (!complete) {
        rx->counters.missing++;
        return;
    }
    for (b = 0u; b < rx->banks; ++b) {
        crc = omni_crc8_update(crc, rx->latched[b], 8u);
    }
    if (omni_crc8_update(crc, data, 3u) != data[3]) {
        rx->counters.crc++;
        return;
    }
    row.seq = omni_get_u16(data);
    row.flags = data[2];
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        row.wheel[i] = (i < rx->cfg.wheels) ? omni_get_i16(&rx->latched[i / 4u][2u * (i % 4u)]) : 0;
    }
    omni_rx_deliver(rx, &row);
}

void omni_rx_feed_can(omni_rx_t *rx, uint32_t id, bool extended, bool remote, uint8_t dlc, const uint8_t *data)
{
    uint32_t offset = id - rx->cfg.base_id;
    uint8_t i;
    if (id < rx->cfg.base_id || offset >= OMNI_CAN_ID_BLOCK) {
        return;
    }
    if (extended || remote || dlc > 8u) {
        rx->counters.bad_frame++;
        return;
    }
    switch (offset) {
    case OMNI_CAN_OFFSET_SETPOINT_0_3:
    case OMNI_CAN_OFFSET_SETPOINT_4_7:
        if (dlc != OMNI_CAN_DLC_SETPOINT_0_3) {
            rx->counters.bad_frame++;
        } else if (offset < rx->banks) {
            for (i = 0u; i < 8u; ++i) {
                rx->latched[offset][i] = data[i];
            }
            rx->received = (uint8_t)(rx->received | (1u << offset));
        }
        return;
    case OMNI_CAN_OFFSET_SYNC:
        omni_rx_sync(rx, data, dlc);
        return;
    case OMNI_CAN_OFFSET_STOP:
        if (dlc != OMNI_CAN_DLC_STOP) {
            rx->counters.bad_frame++;
        }
        omni_rx_stop(rx, dlc ? data[0] : (uint8_t)OMNI_STOP_EMERGENCY);
        return;
    case OMNI_CAN_OFFSET_CONTROL:
        omni_rx_control(rx, data, dlc);
        return;
    default:
        return; /* FEEDBACK, STATUS: the firmware's own frames */
    }
}

void omni_rx_feed_serial(omni_rx_t *rx, const uint8_t *bytes, size_t len)
{
    omni_serial_msg_t msg;
    omni_rx_row_t row;
    size_t k;
    uint8_t i;
    for (k = 0u; k < len; ++k) {
        if (!omni_serial_feed(&rx->serial, bytes[k], &msg)) {
            continue;
        }
        switch (msg.type) {
        case OMNI_SERIAL_TYPE_SETPOINT:
            if (msg.u.setpoint.n != rx->cfg.wheels) {
                rx->counters.wrong_count++;
                break;
            }
            row.seq = msg.u.setpoint.seq;
            row.flags = msg.u.setpoint.flags;
            for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
                row.wheel[i] = msg.u.setpoint.wheel[i];
            }
            omni_rx_deliver(rx, &row);
            break;
        case OMNI_SERIAL_TYPE_STOP:
            omni_rx_stop(rx, msg.u.stop.reason);
            break;
        case OMNI_SERIAL_TYPE_CONTROL:
            omni_rx_control(rx, msg.u.control.data, msg.u.control.len);
            break;
        case OMNI_SERIAL_TYPE_SEGMENT:
#if OMNI_RX_SEGMENTS
            omni_rx_seg_serial(rx, &msg.u.segment);
#else
            rx->counters.rejected_pieces++;    /* this firmware plays no segments */
#endif
            break;
        default:
            break; /* STATUS, FEEDBACK: the firmware's own frames */
        }
    }
}

/* ---- Control tick ----------------------------------------------------------- */

/* ARMED -> STOPPING (and playing stops); any other state is left as it is. */
static void omni_rx_ramp_out(omni_rx_t *rx, uint8_t why_status_bit)
{
    if (rx->state == OMNI_STATE_ARMED) {
        rx->state = OMNI_STATE_STOPPING;
        rx->playing = 0u;
        rx->status = (uint8_t)(rx->status | why_status_bit);
    }
}

/* A watchdog trip, an underrun, an EMERGENCY: nothing arms until a new session. */
static void omni_rx_end_session(omni_rx_t *rx)
{
    rx->arm_edge = 0u;
    rx->session_open = 0u;
}

/* The table's end (the tick after the LAST row, or SEGMENT_END's tick): ramp out at once, as a
 * STOP reason 0 would, so the host's STOP, late or not, never trips the watchdog; for
 * OMNI_END_WAIT_MS (or until that STOP) another session's CONFIG is answered BUSY. */
static void omni_rx_table_end(omni_rx_t *rx)
{
    rx->playing = 0u;
    omni_rx_ramp_out(rx, OMNI_STATUS_STOPPED);
    rx->end_wait = rx->end_wait_ticks;
}

/* DISARMED: whether this ENABLE row arms (a session edge, and a live stream's first rows). */
static bool omni_rx_arms(omni_rx_t *rx, const omni_rx_row_t *row, bool played)
{
    if (!rx->arm_edge || (!played && row->seq >= OMNI_START_ROWS)) {
        rx->counters.ignored++;        /* no session edge, or a stream that began before it */
        return false;
    }
    rx->state = OMNI_STATE_ARMED;
    rx->arm_edge = 0u;
    rx->last_seq = row->seq;
    rx->status = (uint8_t)(rx->status & ~(OMNI_STATUS_WATCHDOG | OMNI_STATUS_STOPPED | OMNI_STATUS_UNDERRUN));
    return true;
}

/* ARMED: whether this row is ahead of the last applied one (live rows; played rows always are). */
static bool omni_rx_ahead(omni_rx_t *rx, const omni_rx_row_t *row, bool played)
{
    uint16_t ahead = (uint16_t)(row->seq - rx->last_seq);
    if (!played && ahead == 0u) {
        rx->counters.duplicates++;
        return false;
    }
    if (!played && ahead > OMNI_SEQ_WINDOW) {
        rx->counters.stale++;
        return false;
    }
    if (ahead != 1u) {
        rx->counters.seq_gaps++;
    }
    rx->last_seq = row->seq;
    return true;
}

/* A row reaching the tick: live from the FIFO, or played from the ring. */
static void omni_rx_row(omni_rx_t *rx, const omni_rx_row_t *row, bool played)
{
    bool enable = (row->flags & OMNI_FLAG_ENABLE) != 0u && (row->flags & OMNI_FLAG_STOP) == 0u;
    uint8_t i;
    switch (rx->state) {
    case OMNI_STATE_LATCHED:
        if (rx->unlatch_ok && !(row->flags & OMNI_FLAG_ENABLE)) {
            rx->state = OMNI_STATE_STOPPING;  /* STOP 0..2 then a disabled row: released (DISARMED at zero) */
            rx->unlatch_ok = 0u;
            rx->status = (uint8_t)(rx->status & ~OMNI_STATUS_LATCHED);
            rx->last_seq = row->seq;
        } else {
            rx->counters.ignored++;
        }
        return;
    case OMNI_STATE_STOPPING:
        rx->counters.ignored++;
        return;
    case OMNI_STATE_DISARMED:
        if (!enable || !omni_rx_arms(rx, row, played)) {
            return;
        }
        break;
    default: /* ARMED */
        if (!omni_rx_ahead(rx, row, played)) {
            return;
        }
        if (!enable) {
            rx->silent_ticks = 0u;
            omni_rx_ramp_out(rx, OMNI_STATUS_STOPPED);
            return;
        }
        break;
    }
    if (rx->row_this_tick) {
        rx->counters.overwritten++;
    } else {
        rx->counters.applied++;
    }
    rx->row_this_tick = 1u;
    rx->silent_ticks = 0u;
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        rx->target[i] = row->wheel[i];
    }
}

#if OMNI_RX_SEGMENTS
/* ---- Segments: the control tick (PROTOCOL.md 5.8) ------------------------------- */

#define OMNI_RX_SEG_PLAYED 0u
#define OMNI_RX_SEG_HELD 1u          /* no piece at this tick; a later one of this wheel is queued */
#define OMNI_RX_SEG_UNDERRUN 2u      /* no piece at this tick, nothing queued for this wheel: dry */
#define OMNI_RX_SEG_LOOKS 4u     /* pieces a wheel may pass over in one tick before it holds */

/* CLEAR (tick = its seq) or STOP (the play index): nothing loaded, numbers from 0, no end. */
static void omni_rx_seg_reset(omni_rx_t *rx, uint16_t tick)
{
    uint8_t w;
    for (w = 0u; w < OMNI_RX_SEG_WHEELS; ++w) {
        omni_rx_seg_wheel_t *s = &rx->seg_wheel[w];
        s->loaded = 0u;
        s->played = 0u;
        s->num = 0u;
        s->through_num = 0u;
        s->through_tick = tick;
        s->last = 0;
    }
    rx->seg_end_set = 0u;
}

/* Copy the slot of piece `num` of wheel `w` if it holds that piece of the current epoch.  Never
 * waits: a slot the receive ISR is rewriting (twice in a row, or preempted) sets *busy. */
static bool omni_rx_seg_slot(const omni_rx_t *rx, uint8_t w, uint16_t num, omni_rx_seg_slot_t *copy, bool *busy)
{
    const omni_rx_seg_slot_t *slot = &rx->seg_ring[w][num & (OMNI_RX_SEGMENTS - 1u)];
    uint8_t attempt, i;
    *busy = false;
    for (attempt = 0u; attempt < 2u; ++attempt) {
        uint32_t v1 = slot->version, v2;
        OMNI_RX_BARRIER();
        copy->epoch = slot->epoch;
        copy->num = slot->num;
        copy->start = slot->start;
        for (i = 0u; i < 1u + OMNI_SEGMENT_MAX_COEFFS; ++i) {
            copy->words[i] = slot->words[i];
        }
        OMNI_RX_BARRIER();
        v2 = slot->version;
        if ((v1 & 1u) == 0u && v1 == v2) {
            return copy->epoch == rx->play_epoch && copy->num == num;
        }
    }
    *busy = true;
    return false;
}

/* Whether the receive ISR queued a piece of wheel w numbered after `num` (a hole, not an underrun). */
static bool omni_rx_seg_queued_after(const omni_rx_t *rx, uint8_t w, uint16_t num)
{
    uint32_t head = rx->seg_head_pub[w];
    uint16_t ahead = (uint16_t)((uint16_t)(head & 0xFFFFu) - num);
    return (uint16_t)(head >> 16) == rx->play_epoch && ahead > 0u && ahead <= OMNI_RX_SEGMENTS;
}

static uint8_t omni_rx_seg_missing(omni_rx_t *rx, uint8_t w, uint16_t num, bool busy)
{
    if (busy) {
        rx->counters.slot_busy++;
        return OMNI_RX_SEG_HELD;
    }
    return omni_rx_seg_queued_after(rx, w, num) ? (uint8_t)OMNI_RX_SEG_HELD : (uint8_t)OMNI_RX_SEG_UNDERRUN;
}

/* Wheel w at tick t: its value into seg_wheel[w].last (held when not PLAYED).  The piece loaded if it
 * covers t (omni_seg_eval at local tick t - start: what omni_seg_next gives), else the next one (a
 * late one joins at its place; when the one after it is due, the missing one is skipped). */
static uint8_t omni_rx_seg_value(omni_rx_t *rx, uint8_t w, uint16_t t)
{
    omni_rx_seg_wheel_t *s = &rx->seg_wheel[w];
    omni_rx_seg_slot_t slot;
    bool busy;
    uint8_t look, i;
    for (look = 0u; look < OMNI_RX_SEG_LOOKS; ++look) {
        if (s->loaded) {
            uint16_t u = (uint16_t)(t - s->start);
            if ((uint32_t)u < omni_seg_piece_ticks(s->words[0])) {
                s->last = omni_seg_eval(s->words, u);
                s->played = 1u;
                return OMNI_RX_SEG_PLAYED;
            }
            if (u >= 0x8000u) {
                return OMNI_RX_SEG_HELD;          /* its start is still ahead of the tick */
            }
            if (!s->played) {
                rx->counters.skipped_pieces++;    /* every tick of it had passed when it came */
            }
            s->loaded = 0u;
            s->num = (uint16_t)(s->num + 1u);
            continue;
        }
        if (!omni_rx_seg_slot(rx, w, s->num, &slot, &busy)) {
            if (busy || !omni_rx_seg_slot(rx, w, (uint16_t)(s->num + 1u), &slot, &busy)
                || (uint16_t)(t - slot.start) >= 0x8000u) {
                return omni_rx_seg_missing(rx, w, s->num, busy);
            }
            rx->counters.skipped_pieces++;        /* the next piece is due: the missing one is lost */
        }
        s->loaded = 1u;
        s->played = 0u;
        s->num = slot.num;
        s->start = slot.start;
        for (i = 0u; i < 1u + OMNI_SEGMENT_MAX_COEFFS; ++i) {
            s->words[i] = slot.words[i];
        }
    }
    return OMNI_RX_SEG_HELD;
}

/* One tick of the segment rings: every wheel's value at the play index, as one played row. */
static void omni_rx_seg_play(omni_rx_t *rx)
{
    omni_rx_row_t row;
    uint16_t t = rx->play;
    uint8_t w, dry = 0u, held = 0u;
    if (rx->seg_end_set && t == rx->seg_end) {
        omni_rx_table_end(rx);
        return;
    }
    for (w = 0u; w < rx->cfg.wheels; ++w) {
        uint8_t result = omni_rx_seg_value(rx, w, t);
        dry = (uint8_t)(dry + (result == OMNI_RX_SEG_UNDERRUN));
        held = (uint8_t)(held | (result != OMNI_RX_SEG_PLAYED));
    }
    if (dry == rx->cfg.wheels) {          /* every ring ran dry: an underrun */
        rx->counters.underruns++;
        rx->playing = 0u;
        omni_rx_end_session(rx);
        omni_rx_ramp_out(rx, OMNI_STATUS_UNDERRUN);
        return;                           /* the play index stays at the tick that had no piece */
    }
    if (held) {
        rx->counters.holes++;             /* a wheel without its piece holds its last value */
    }
    row.seq = t;
    row.flags = OMNI_FLAG_ENABLE;
    for (w = 0u; w < OMNI_MAX_WHEELS; ++w) {
        row.wheel[w] = (w < rx->cfg.wheels) ? rx->seg_wheel[w].last : 0;
    }
    omni_rx_row(rx, &row, true);
    rx->play = (uint16_t)(t + 1u);
}

/* Move each wheel's gapless run ahead over the pieces queued (two per tick at most: a bounded tick). */
static void omni_rx_seg_extend(omni_rx_t *rx)
{
    omni_rx_seg_slot_t slot;
    bool busy;
    uint8_t w, k;
    for (w = 0u; w < rx->cfg.wheels; ++w) {
        omni_rx_seg_wheel_t *s = &rx->seg_wheel[w];
        if ((uint16_t)(s->through_num - s->num) >= 0x8000u) {
            s->through_num = s->num;      /* pieces were skipped: the run starts again at the one playing */
            s->through_tick = s->loaded ? s->start : rx->play;
        }
        for (k = 0u; k < 2u; ++k) {
            if (!omni_rx_seg_slot(rx, w, s->through_num, &slot, &busy) || slot.start != s->through_tick) {
                break;
            }
            s->through_tick = (uint16_t)(s->through_tick + omni_seg_piece_ticks(slot.words[0]));
            s->through_num = (uint16_t)(s->through_num + 1u);
        }
    }
}

/* Ticks ahead of the play index that every wheel covers without a gap. */
static uint16_t omni_rx_seg_level(const omni_rx_t *rx)
{
    uint16_t level = 0xFFFFu;
    uint8_t w;
    for (w = 0u; w < rx->cfg.wheels; ++w) {
        uint16_t ahead = (uint16_t)(rx->seg_wheel[w].through_tick - rx->play);
        ahead = ahead < 0x8000u ? ahead : 0u;
        level = ahead < level ? ahead : level;
    }
    return level;
}
#endif

static void omni_rx_echo(omni_rx_t *rx, uint8_t result)
{
    uint16_t pages = OMNI_RX_TX_ECHO_A | OMNI_RX_TX_ECHO_B | OMNI_RX_TX_STATE | OMNI_RX_TX_CLOCK;
    rx->echo_result = result;
    if (result) {
        rx->counters.config_errors++;
    }
    rx->tx_can = (uint16_t)(rx->tx_can | pages);
    rx->tx_serial = (uint16_t)(rx->tx_serial | pages);
}

static void omni_rx_config_event(omni_rx_t *rx, const omni_rx_event_t *ev)
{
    uint8_t result = 0u;
    if (ev->wheels != rx->cfg.wheels) {
        result |= OMNI_CONFIG_WHEELS;
    }
    if (ev->scale_bits != omni_f32_bits(rx->cfg.scale_radps_per_lsb)) {
        result |= OMNI_CONFIG_SCALE;
    }
    if (ev->rate_mhz != rx->cfg.rate_mhz) {
        result |= OMNI_CONFIG_RATE;
    }
    if (ev->seq == 0u || ev->seq > rx->cfg.accel_step_lsb) {
        result |= OMNI_CONFIG_ACCEL;
    }
    if ((ev->code != OMNI_MODE_LIVE && ev->code != OMNI_MODE_BUFFERED && ev->code != OMNI_MODE_SEGMENTS)
        || !(ev->code & rx->cfg.modes)) {
        result |= OMNI_CONFIG_MODE;
    }
    if (rx->state == OMNI_STATE_LATCHED && !rx->unlatch_ok) {
        result |= OMNI_CONFIG_LATCHED;
    } else if ((rx->state != OMNI_STATE_DISARMED && rx->state != OMNI_STATE_LATCHED) || rx->playing
               || rx->end_wait != 0u || (rx->state == OMNI_STATE_LATCHED && !omni_rx_out_at_zero(rx))) {
        result |= OMNI_CONFIG_BUSY;
    }
    if (result == 0u) {
        rx->mode = ev->code;
        rx->mode_pub = ev->code;
        rx->session = ev->session;
        rx->arm_edge = 1u;
        rx->session_open = 1u;
        if (rx->state == OMNI_STATE_LATCHED) {  /* STOP 0..2 then this handshake: released */
            rx->state = OMNI_STATE_DISARMED;
            rx->unlatch_ok = 0u;
            rx->status = (uint8_t)(rx->status & ~OMNI_STATUS_LATCHED);
        }
    }
    omni_rx_echo(rx, (uint8_t)result);
}

static void omni_rx_stop_event(omni_rx_t *rx, uint8_t reason, uint16_t epoch)
{
    rx->counters.stops++;
    rx->playing = 0u;
    rx->play_epoch = epoch;
    rx->session_open = 0u;
    rx->end_wait = 0u;               /* the host closed its session: another may begin */
#if OMNI_RX_SEGMENTS
    omni_rx_seg_reset(rx, rx->play);
#endif
    if (reason > OMNI_STOP_FAULT) {  /* EMERGENCY, or a code this firmware does not know */
        rx->counters.emergencies++;
        omni_rx_end_session(rx);
        rx->state = OMNI_STATE_LATCHED;
        rx->unlatch_ok = 0u;
        rx->status = (uint8_t)(rx->status | OMNI_STATUS_LATCHED);
        return;
    }
    rx->arm_edge = 1u;               /* the edge of a live stream that restarts (seq from 0) */
    if (rx->state == OMNI_STATE_LATCHED) {
        rx->unlatch_ok = 1u;
    } else {
        omni_rx_ramp_out(rx, OMNI_STATUS_STOPPED);
    }
}

/* HOLD, CLEAR in buffered mode: ramp out; an armed session may arm again at PLAY. */
static void omni_rx_pause(omni_rx_t *rx)
{
    if (rx->state == OMNI_STATE_ARMED) {
        rx->arm_edge = 1u;
    }
    omni_rx_ramp_out(rx, 0u);
}

static void omni_rx_event(omni_rx_t *rx, const omni_rx_event_t *ev)
{
    bool buffered = rx->mode == OMNI_MODE_BUFFERED || rx->mode == OMNI_MODE_SEGMENTS;  /* a ring plays */
    switch (ev->type) {
    case OMNI_RX_EV_ROW:
        omni_rx_row(rx, &ev->row, false);
        break;
    case OMNI_RX_EV_STOP:
        omni_rx_stop_event(rx, ev->code, ev->epoch);
        break;
    case OMNI_RX_EV_CONFIG:
        omni_rx_config_event(rx, ev);
        break;
    case OMNI_RX_EV_CONFIG_BAD:
        omni_rx_echo(rx, OMNI_CONFIG_INCOMPLETE);
        break;
    case OMNI_RX_EV_PLAY:
        if (buffered && (rx->state == OMNI_STATE_DISARMED || rx->state == OMNI_STATE_ARMED)) {
            rx->playing = 1u;
        } else {
            rx->counters.ignored++;
        }
        break;
    case OMNI_RX_EV_HOLD:
        if (buffered && rx->state != OMNI_STATE_LATCHED) {
            rx->playing = 0u;
            omni_rx_pause(rx);
        } else {
            rx->counters.ignored++;
        }
        break;
#if OMNI_RX_SEGMENTS
    case OMNI_RX_EV_END:
        if (rx->mode == OMNI_MODE_SEGMENTS && ev->epoch == rx->play_epoch) {
            rx->seg_end = ev->seq;
            rx->seg_end_set = 1u;
        } else {
            rx->counters.ignored++;
        }
        break;
#endif
    default: /* CLEAR */
        rx->playing = 0u;
        rx->play = ev->seq;
        rx->play_epoch = ev->epoch;
#if OMNI_RX_SEGMENTS
        omni_rx_seg_reset(rx, ev->seq);
#endif
        if (buffered && rx->state != OMNI_STATE_LATCHED) {
            omni_rx_pause(rx);
        } else if (!buffered) {
            rx->counters.ignored++;
        }
        break;
    }
}

/* The sticky STOP, if the ISR kept one aside and is not writing it now. */
static void omni_rx_take_sticky_stop(omni_rx_t *rx)
{
    uint32_t seq = rx->stop_seq;
    uint8_t reason;
    uint16_t epoch;
    if (seq == rx->stop_seen || (seq & 1u) != 0u) {
        return;                        /* none, or the ISR is writing it: take it at the next tick */
    }
    OMNI_RX_BARRIER();
    reason = rx->stop_sticky_reason;
    epoch = rx->stop_sticky_epoch;
    OMNI_RX_BARRIER();
    if (rx->stop_seq != seq) {
        return;                        /* another STOP came meanwhile: both fields are its at the next tick */
    }
    rx->stop_seen = seq;
    omni_rx_stop_event(rx, reason, epoch);
}

/* Rows queued ahead of the play index (holes included), 0 if the ring holds none of this epoch. */
static uint16_t omni_rx_level(const omni_rx_t *rx)
{
    uint32_t head = rx->head_pub;
    uint16_t level = (uint16_t)((uint16_t)(head & 0xFFFFu) - rx->play);
    if ((uint16_t)(head >> 16) != rx->play_epoch || level > OMNI_BUFFER_ROWS) {
        return 0u;
    }
    return level;
}

/* Copy the ring slot of seq `seq` if it holds that row of the current epoch.  Never waits: a slot
 * the receive ISR is rewriting (twice in a row, or preempted mid-write by this tick) sets *busy. */
static bool omni_rx_slot(const omni_rx_t *rx, uint16_t seq, omni_rx_row_t *row, bool *busy)
{
    const omni_rx_slot_t *slot = &rx->ring[seq & (OMNI_BUFFER_ROWS - 1u)];
    uint8_t attempt;
    *busy = false;
    for (attempt = 0u; attempt < 2u; ++attempt) {
        uint32_t v1 = slot->version, v2;
        uint16_t epoch;
        OMNI_RX_BARRIER();
        epoch = slot->epoch;
        *row = slot->row;
        OMNI_RX_BARRIER();
        v2 = slot->version;
        if ((v1 & 1u) == 0u && v1 == v2) {
            return epoch == rx->play_epoch && row->seq == seq;
        }
    }
    *busy = true;
    return false;
}

static void omni_rx_play(omni_rx_t *rx)
{
    omni_rx_row_t row;
    bool busy;
    if (rx->end_due) {                 /* the tick after the LAST row */
        rx->end_due = 0u;
        if (!rx->playing) {
            omni_rx_table_end(rx);
        }
    }
    if (!rx->playing) {
        return;
    }
#if OMNI_RX_SEGMENTS
    if (rx->mode == OMNI_MODE_SEGMENTS) {
        omni_rx_seg_play(rx);
        return;
    }
#endif
    if (omni_rx_slot(rx, rx->play, &row, &busy)) {
        omni_rx_row(rx, &row, true);
        if (row.flags & OMNI_FLAG_LAST) {
            rx->playing = 0u;
            rx->end_due = 1u;
        }
    } else if (busy || omni_rx_level(rx) > 0u) {
        rx->counters.holes++;          /* hold the previous target */
        if (busy) {
            rx->counters.slot_busy++;
        }
        if (rx->state == OMNI_STATE_ARMED) {
            rx->last_seq = rx->play;
        }
    } else {
        rx->counters.underruns++;
        rx->playing = 0u;
        omni_rx_end_session(rx);
        omni_rx_ramp_out(rx, OMNI_STATUS_UNDERRUN);
        return;                        /* the play index stays at the missing row */
    }
    rx->play = (uint16_t)(rx->play + 1u);
}

static void omni_rx_schedule_status(omni_rx_t *rx)
{
    const uint16_t counter_pages = OMNI_RX_TX_COUNTERS | OMNI_RX_TX_FAULTS | OMNI_RX_TX_LINK | OMNI_RX_TX_ROWS;
    uint16_t due = 0u;
    if (++rx->period_tick >= rx->status_ticks) {
        bool counters;
        rx->period_tick = 0u;
        rx->periods++;
        counters = (rx->periods % OMNI_COUNTERS_EVERY) == 0u;
        if (rx->state != OMNI_STATE_DISARMED || rx->playing || rx->session_open) {
            due = (uint16_t)(OMNI_RX_TX_STATE | OMNI_RX_TX_CLOCK
                             | (rx->mode != OMNI_MODE_LIVE ? OMNI_RX_TX_BUFFER : 0u));
            if (counters) {
                due = (uint16_t)(due | counter_pages
                                 | (rx->mode == OMNI_MODE_SEGMENTS ? OMNI_RX_TX_PIECES : 0u));
            }
        } else if (counters) {
            due = (uint16_t)(OMNI_RX_TX_STATE | OMNI_RX_TX_CLOCK | counter_pages);  /* heartbeat */
        }
    }
    if (rx->state != rx->prev_state) {
        due = (uint16_t)(due | OMNI_RX_TX_STATE);
        rx->prev_state = rx->state;
    }
    rx->tx_can = (uint16_t)(rx->tx_can | due);
    rx->tx_serial = (uint16_t)(rx->tx_serial | due);
}

static void omni_rx_publish(omni_rx_t *rx)
{
    uint32_t count = rx->pub_count;
    omni_rx_output_t *o = &rx->pub[(count + 1u) & 1u];
    uint8_t i;
    o->ticks = rx->ticks;
    o->state = rx->state;
    o->mode = rx->mode;
    o->status = (uint8_t)(rx->status | (rx->state == OMNI_STATE_ARMED ? OMNI_STATUS_ENABLED : 0u)
                          | (rx->mode != OMNI_MODE_LIVE ? OMNI_STATUS_BUFFERED : 0u)
                          | (rx->playing ? OMNI_STATUS_PLAYING : 0u)
                          | (rx->errors_latched ? OMNI_STATUS_FAULT : 0u));
    o->playing = rx->playing;
    o->seq = rx->last_seq;
    o->play = rx->play;
#if OMNI_RX_SEGMENTS
    o->level = (rx->mode == OMNI_MODE_SEGMENTS) ? omni_rx_seg_level(rx) : omni_rx_level(rx);
#else
    o->level = omni_rx_level(rx);
#endif
    o->session = rx->session;
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        o->wheel_lsb[i] = rx->out[i];
    }
    o->counters = rx->counters;
    o->counters.serial = rx->serial.errors.cobs + rx->serial.errors.truncated + rx->serial.errors.oversize
                         + rx->serial.errors.crc + rx->serial.errors.unknown_type;
    OMNI_RX_BARRIER();
    rx->pub_count = count + 1u;
}

/* ---- Initialisation and the tick ------------------------------------------------ */

void omni_rx_init(omni_rx_t *rx, const omni_rx_config_t *cfg)
{
    omni_rx_zero(rx, sizeof *rx);
    rx->cfg = *cfg;
    if (rx->cfg.wheels < 1u) {
        rx->cfg.wheels = 1u;
    }
    if (rx->cfg.wheels > OMNI_MAX_WHEELS) {
        rx->cfg.wheels = OMNI_MAX_WHEELS;
    }
    if (rx->cfg.accel_step_lsb < 1u) {
        rx->cfg.accel_step_lsb = 1u;
    }
    if (rx->cfg.rate_mhz < 1u) {
        rx->cfg.rate_mhz = 1u;
    }
    rx->cfg.modes = (uint8_t)(rx->cfg.modes & (OMNI_MODE_LIVE | OMNI_MODE_BUFFERED
                                               | ((OMNI_RX_SEGMENTS != 0u && rx->cfg.wheels <= OMNI_RX_SEG_WHEELS)
                                                  ? OMNI_MODE_SEGMENTS : 0u)));
    if (rx->cfg.modes == 0u) {
        rx->cfg.modes = OMNI_MODE_LIVE;
    }
    rx->watchdog_ticks = omni_rx_ms_ticks(OMNI_WATCHDOG_MS, rx->cfg.rate_mhz);
    rx->status_ticks = omni_rx_ms_ticks(OMNI_STATUS_PERIOD_MS, rx->cfg.rate_mhz);
    rx->end_wait_ticks = omni_rx_ms_ticks(OMNI_END_WAIT_MS, rx->cfg.rate_mhz);
    rx->banks = (uint8_t)((rx->cfg.wheels + OMNI_WHEELS_PER_CAN_FRAME - 1u) / OMNI_WHEELS_PER_CAN_FRAME);
    rx->mode = (rx->cfg.modes & OMNI_MODE_LIVE) ? (uint8_t)OMNI_MODE_LIVE
               : (rx->cfg.modes & OMNI_MODE_BUFFERED) ? (uint8_t)OMNI_MODE_BUFFERED : (uint8_t)OMNI_MODE_SEGMENTS;
    rx->mode_pub = rx->mode;
    rx->state = OMNI_STATE_DISARMED;
    rx->prev_state = OMNI_STATE_DISARMED;
    rx->arm_edge = 1u;                /* boot is a session edge */
    rx->isr_epoch = 1u;
    rx->play_epoch = 1u;
    rx->play_pub = 1uL << 16;
    rx->head_pub = 1uL << 16;
#if OMNI_RX_SEGMENTS
    {
        uint8_t w;
        for (w = 0u; w < OMNI_RX_SEG_WHEELS; ++w) {
            rx->seg_head_pub[w] = 1uL << 16;
            rx->seg_base_pub[w] = 1uL << 16;
        }
    }
#endif
    omni_serial_decoder_init(&rx->serial);
    omni_rx_publish(rx);
}

void omni_rx_tick(omni_rx_t *rx)
{
    static const int16_t zero[OMNI_MAX_WHEELS] = {0};
    const int16_t *target;
    rx->ticks++;
    rx->row_this_tick = 0u;
    if (rx->end_wait != 0u) {
        rx->end_wait--;
    }
    while (rx->ev_tail != rx->ev_head) {
        omni_rx_event_t ev;
        uint32_t tail = rx->ev_tail;
        OMNI_RX_BARRIER();
        ev = rx->events[tail & (OMNI_RX_EVENTS - 1u)];
        OMNI_RX_BARRIER();
        rx->ev_tail = tail + 1u;
        omni_rx_event(rx, &ev);
    }
    omni_rx_take_sticky_stop(rx);
    omni_rx_play(rx);
#if OMNI_RX_SEGMENTS
    if (rx->mode == OMNI_MODE_SEGMENTS) {
        omni_rx_seg_extend(rx);
    }
#endif
    if (rx->state == OMNI_STATE_ARMED && !rx->playing && !rx->row_this_tick
        && ++rx->silent_ticks >= rx->watchdog_ticks) {
        rx->counters.watchdog_trips++;
        omni_rx_end_session(rx);
        omni_rx_ramp_out(rx, OMNI_STATUS_WATCHDOG);
    }
    target = (rx->state == OMNI_STATE_ARMED) ? rx->target : zero;
    if (!omni_ramp_vec(rx->out, target, rx->cfg.wheels, rx->cfg.accel_step_lsb)) {
        rx->counters.ramp_ticks++;
    }
    if (rx->state == OMNI_STATE_STOPPING && omni_rx_out_at_zero(rx)) {
        rx->state = OMNI_STATE_DISARMED;
    }
    rx->play_pub = ((uint32_t)rx->play_epoch << 16) | rx->play;
#if OMNI_RX_SEGMENTS
    {
        uint8_t w;
        for (w = 0u; w < OMNI_RX_SEG_WHEELS; ++w) {
            rx->seg_base_pub[w] = ((uint32_t)rx->play_epoch << 16) | rx->seg_wheel[w].num;
        }
    }
#endif
    omni_rx_schedule_status(rx);
    omni_rx_publish(rx);
}

void omni_rx_report_errors(omni_rx_t *rx, uint8_t error_bits)
{
    rx->errors_latched = (uint8_t)(rx->errors_latched | error_bits);
}

/* ---- Snapshot (any context) ------------------------------------------------- */

void omni_rx_snapshot(const omni_rx_t *rx, omni_rx_output_t *out)
{
    uint32_t c1, c2;
    do {
        size_t i;
        const volatile uint8_t *src;
        uint8_t *dst = (uint8_t *)out;
        c1 = rx->pub_count;
        OMNI_RX_BARRIER();
        src = (const volatile uint8_t *)&rx->pub[c1 & 1u];
        for (i = 0u; i < sizeof *out; ++i) {
            dst[i] = src[i];
        }
        OMNI_RX_BARRIER();
        c2 = rx->pub_count;
    } while (c1 != c2);
}

const char *omni_rx_state_name(uint8_t state)
{
    switch (state) {
    case OMNI_STATE_DISARMED: return "DISARMED";
    case OMNI_STATE_ARMED: return "ARMED";
    case OMNI_STATE_STOPPING: return "STOPPING";
    case OMNI_STATE_LATCHED: return "LATCHED";
    default: return "?";
    }
}

/* ---- STATUS pages and FEEDBACK (control tick) -------------------------------- */

static uint16_t omni_rx_u16(uint32_t count)
{
    return (uint16_t)(count & 0xFFFFu);
}

static uint8_t omni_rx_counter_page(const omni_rx_output_t *o, uint16_t page, uint8_t data[8])
{
    const omni_rx_counters_t *c = &o->counters;
    switch (page) {
    case OMNI_RX_TX_COUNTERS: {
        omni_status_counters_t m;
        m.version = OMNI_PROTOCOL_VERSION;
        m.seq_gaps = omni_rx_u16(c->seq_gaps);
        m.crc_errors = omni_rx_u16(c->crc);
        m.missing_setpoint = omni_rx_u16(c->missing);
        return omni_pack_status_counters(data, &m);
    }
    case OMNI_RX_TX_FAULTS: {
        omni_status_faults_t m;
        m.state = o->state;
        m.watchdog_trips = omni_rx_u16(c->watchdog_trips);
        m.underruns = omni_rx_u16(c->underruns);
        m.rx_errors = omni_rx_u16(c->crc + c->missing + c->bad_frame + c->serial + c->wrong_count
                                  + c->rejected_rows + c->overflow);
        return omni_pack_status_faults(data, &m);
    }
    case OMNI_RX_TX_LINK: {
        omni_status_link_t m;
        m.state = o->state;
        m.bad_frames = omni_rx_u16(c->bad_frame);
        m.serial_errors = omni_rx_u16(c->serial + c->wrong_count);
        m.overwritten = omni_rx_u16(c->overwritten);
        return omni_pack_status_link(data, &m);
    }
    case OMNI_RX_TX_PIECES: {
        omni_status_pieces_t m;
        m.state = o->state;
        m.queued = omni_rx_u16(c->queued_pieces);
        m.refused = omni_rx_u16(c->rejected_pieces + c->broken_pieces);
        m.skipped = omni_rx_u16(c->skipped_pieces);
        return omni_pack_status_pieces(data, &m);
    }
    default: {
        omni_status_rows_t m;
        m.state = o->state;
        m.applied = omni_rx_u16(c->applied);
        m.stale = omni_rx_u16(c->stale + c->duplicates);
        m.slot_busy = omni_rx_u16(c->slot_busy);
        return omni_pack_status_rows(data, &m);
    }
    }
}

/* Build the page `page` (OMNI_RX_TX_*) from the last published output into data; returns its length. */
static uint8_t omni_rx_page(omni_rx_t *rx, uint16_t page, uint8_t data[8])
{
    const omni_rx_output_t *o = &rx->pub[rx->pub_count & 1u];
    switch (page) {
    case OMNI_RX_TX_ECHO_A: {
        omni_status_echo_a_t m;
        m.version = OMNI_PROTOCOL_VERSION;
        m.wheels = rx->cfg.wheels;
        m.modes = rx->cfg.modes;
        m.rate_mhz = rx->cfg.rate_mhz;
        return omni_pack_status_echo_a(data, &m);
    }
    case OMNI_RX_TX_ECHO_B: {
        omni_status_echo_b_t m;
        m.result = rx->echo_result;
        m.accel_step = rx->cfg.accel_step_lsb;
        m.scale = rx->cfg.scale_radps_per_lsb;
        return omni_pack_status_echo_b(data, &m);
    }
    case OMNI_RX_TX_STATE: {
        omni_status_state_t m;
        m.state = o->state;
        m.status = (uint8_t)(o->status | (rx->errors_latched ? OMNI_STATUS_FAULT : 0u));
        m.errors = rx->errors_latched;
        rx->errors_latched = 0u;
        m.boot_id = rx->cfg.boot_id;
        m.session = o->session;
        return omni_pack_status_state(data, &m);
    }
    case OMNI_RX_TX_CLOCK: {
        omni_status_clock_t m;
        m.state = o->state;
        m.seq = (o->mode != OMNI_MODE_LIVE) ? o->play : o->seq;
        m.tick = o->ticks;
        return omni_pack_status_clock(data, &m);
    }
    case OMNI_RX_TX_BUFFER: {
        omni_status_buffer_t m;
        m.state = o->state;
        m.play = o->play;
        m.level = o->level;
        m.holes = omni_rx_u16(o->counters.holes);
        return omni_pack_status_buffer(data, &m);
    }
    default:
        return omni_rx_counter_page(o, page, data);
    }
}

static uint16_t omni_rx_take(uint16_t *pending)
{
    uint16_t page = (uint16_t)(*pending & (uint16_t)(0u - *pending));  /* lowest bit: ECHO first */
    *pending = (uint16_t)(*pending & ~page);
    return page;
}

bool omni_rx_poll_can_tx(omni_rx_t *rx, uint32_t *id, uint8_t *dlc, uint8_t data[8])
{
    uint16_t page = omni_rx_take(&rx->tx_can);
    if (page == 0u) {
        return false;
    }
    *id = OMNI_CAN_ID_STATUS(rx->cfg.base_id);
    *dlc = omni_rx_page(rx, page, data);
    return true;
}

size_t omni_rx_poll_serial_tx(omni_rx_t *rx, uint8_t *buf, size_t cap)
{
    uint8_t data[8], len;
    uint16_t page;
    if (cap < OMNI_SERIAL_MAX_FRAME || rx->tx_serial == 0u) {
        return 0u;
    }
    page = omni_rx_take(&rx->tx_serial);
    len = omni_rx_page(rx, page, data);
    return omni_serial_pack_status(buf, rx->pub[rx->pub_count & 1u].seq, data, len);
}

uint8_t omni_rx_feedback_can(const omni_rx_t *rx, const int16_t *measured_lsb, uint32_t ids[2], uint8_t data[2][8])
{
    omni_can_feedback_0_3_t f;
    uint8_t b, i;
    for (b = 0u; b < rx->banks; ++b) {
        for (i = 0u; i < 4u; ++i) {
            uint8_t w = (uint8_t)(4u * b + i);
            f.wheel[i] = (w < rx->cfg.wheels) ? measured_lsb[w] : 0;
        }
        omni_can_pack_feedback_0_3(data[b], &f);   /* FEEDBACK_4_7 has the same layout */
        ids[b] = rx->cfg.base_id + OMNI_CAN_OFFSET_FEEDBACK_0_3 + b;
    }
    return rx->banks;
}

size_t omni_rx_feedback_serial(const omni_rx_t *rx, const int16_t *measured_lsb, uint8_t buf[OMNI_SERIAL_MAX_FRAME])
{
    omni_serial_feedback_t f;
    uint8_t i;
    f.seq = rx->pub[rx->pub_count & 1u].seq;
    f.n = rx->cfg.wheels;
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        f.wheel[i] = (i < rx->cfg.wheels) ? measured_lsb[i] : 0;
    }
    return omni_serial_pack_feedback(buf, &f);
}

#ifdef __cplusplus
}
#endif

#endif /* OMNI_RECEIVER_IMPLEMENTATION */
