/* Preemption fuzz of omni_receiver.h (tests/test_receiver_fuzz.py builds it with ASan and UBSan).
 *
 * usage: omni_rx_fuzz SEED TICKS MODE LINK      MODE: isr | tick   LINK: can | serial
 *
 * OMNI_RX_BARRIER() is defined as a hook.  At a random share of the barriers it runs another
 * context right there, as an interrupt would: MODE isr, the receive ISR (the next frame a simulated
 * host sent) preempts the control tick; MODE tick, the control tick preempts the receive ISR (a
 * firmware whose control loop has the higher priority).  Any context may also be preempted by a
 * reader taking omni_rx_snapshot.  A context never preempts itself.
 *
 * The host: handshakes (live, buffered or segments), live streams from seq 0 with lost, corrupted,
 * duplicated and stale rows, buffered refills that keep a short lead and resend rows just in time (so
 * the ISR rewrites the slot the tick is about to play), bursts that overflow the event FIFO, STOPs of
 * every reason (EMERGENCY released by STOP 0 + a handshake).  Wheel values are self-checking: wheel i
 * is mix(wheel 0, i), so a torn row can be told from a real one.  Segments: cubic pieces of 4 ticks
 * whose words are a function of (wheel, number), sent ahead within the ring, some lost, some CAN
 * fragments lost, some resent just as the tick loads them, now and then garbage (random SEGMENT
 * frames: any head, shifts and coefficients the evaluator must survive) and a SEGMENT_END.
 *
 * Checks (exit 1 with a message on the first failure; ASan/UBSan abort on their own):
 *   - every snapshot equals the publication of its tick, byte for byte (never torn);
 *   - between two publications no output moves by more than the accel step; DISARMED is zero;
 *   - with a step large enough to reach any target in one tick, every output is zero or a row the
 *     host sent (no torn row reached the motors);
 *   - three ticks after a STOP was fed the receiver is not ARMED, after an EMERGENCY it is LATCHED
 *     (unless what the host sent after the STOP came first); no more STOPs or EMERGENCYs taken
 *     than fed (the sticky STOP is never taken half-written or twice);
 *   - every STATUS frame polled is a page the protocol defines (CAN: DLC 8, a known kind; serial:
 *     0x00, a frame the decoder accepts, 0x00);
 *   - segments: every piece the tick has loaded is word for word the piece the host sent under that
 *     wheel and number (or a garbage piece, marked): a torn slot read never reaches the evaluator.
 * Last line: "fuzz ticks N feeds N barriers N isr_in_tick N tick_in_isr N snapshots N slot_busy N
 * holes N overflow N stops N emergencies N armed N applied N stale N big_step N seg_armed N pieces N
 * refused N skipped N loaded_checks N seg_busy N scribbles N" (seg_busy: piece slots found mid-write at
 * their tick; scribbles: half-written slots the tick could have read, see scribble_half_written).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void fuzz_barrier(void);
#define OMNI_RX_BARRIER() fuzz_barrier()
#define OMNI_BUFFER_ROWS 64u
#define OMNI_RX_SEGMENTS 8u
#define OMNI_RECEIVER_IMPLEMENTATION
#include "omni_receiver.h"

#define WHEELS 5u
#define INBOX 4096u
#define HISTORY 1024u

typedef struct {
    uint8_t can;            /* 1: a CAN frame, 0: serial bytes */
    uint8_t stop_end;       /* the last item of a STOP: 1 + its reason */
    uint32_t gen;           /* the host's STOPs before this item (items after a STOP may arm again) */
    uint32_t id;
    uint8_t ext, rtr, dlc, len;
    uint8_t data[32];
} item_t;

static omni_rx_t rx;
static omni_rx_config_t cfg;
static item_t inbox[INBOX];
static size_t in_head, in_tail;
static omni_rx_output_t history[HISTORY];
static uint32_t hist_valid[HISTORY];
static int mode_tick;       /* 1: the tick preempts the ISR; 0: the ISR preempts the tick */
static int link_can;
static int in_isr, in_tick, in_reader, running;  /* running: omni_rx_init is done (the ISRs are on) */
static uint64_t rng_state;
static unsigned long n_ticks, n_feeds, n_barriers, n_isr_in_tick, n_tick_in_isr, n_snapshots;
static unsigned long stop_check_at;  /* tick count at which the receiver must not be ARMED (0: none) */
static unsigned long n_armed, n_stop_checks;
static uint32_t host_gen, check_gen;
static unsigned long stops_fed, emergencies_fed, latch_check_at, n_latch_checks;
static omni_rx_output_t last_pub;
static int big_step;
static unsigned long n_seg_armed, n_loaded_checks, n_seg_busy, n_scribbles;

#define SEG_LEN 4u                   /* every piece of the host's tables: 4 ticks, from tick 0: a garbage
                                        piece starts at a tick that is not a multiple of 4 */


static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state >> 16);
}

static int chance(uint32_t per_mille)
{
    return (rnd() % 1000u) < per_mille;
}

/* The last things that happened, printed on a failure. */
#define TRAIL 64u
static char trail[TRAIL][160];
static unsigned trail_at;

static void note(const char *text)
{
    snprintf(trail[trail_at++ % TRAIL], sizeof trail[0], "%s", text);
}

static void fail(const char *what)
{
    unsigned k;
    for (k = 0u; k < TRAIL && getenv("FUZZ_TRAIL"); ++k) {
        fprintf(stderr, "  %s\n", trail[(trail_at + k) % TRAIL]);
    }
    fprintf(stderr, "fuzz: FAILED after %lu ticks: %s\n", n_ticks, what);
    exit(1);
}

static int16_t mix(int16_t v, unsigned i)
{
    return (int16_t)(uint16_t)(((uint16_t)v * (uint16_t)(2u * i + 1u)) ^ (uint16_t)(0x1357u * i));
}

static void row_values(uint16_t seq, int16_t w[OMNI_MAX_WHEELS])
{
    unsigned i;
    int16_t v = (int16_t)(uint16_t)(seq * 37u + 11u);
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        w[i] = (i < WHEELS) ? (i == 0u ? v : mix(v, i)) : 0;
    }
}

/* The words of piece `num` of wheel `w` (a cubic; its values wrap, which the evaluator must survive). */
static void piece_words(unsigned w, uint16_t num, uint32_t words[5])
{
    int16_t v = mix((int16_t)(uint16_t)(num * 37u + 11u), w);
    words[0] = SEG_LEN | (3uL << 15) | ((uint32_t)(num % 32u) << 17) | (20uL << 22) | (31uL << 27);
    words[1] = (uint32_t)(int32_t)v * 16384u;
    words[2] = (uint32_t)num * 2654435761u ^ (uint32_t)w;
    words[3] = (uint32_t)(num + 7u * w) * 40503u;
    words[4] = ((uint32_t)num << 4) | w;      /* bits 16..31 zero: not garbage */
}

/* ---- the host's frames ---------------------------------------------------------------- */

static item_t *push(void)
{
    item_t *it;
    if (in_head - in_tail >= INBOX) {
        fail("inbox full");
    }
    it = &inbox[in_head++ % INBOX];
    memset(it, 0, sizeof *it);
    it->can = (uint8_t)link_can;
    it->gen = host_gen;
    return it;
}

static void push_can(uint32_t id, const uint8_t *data, uint8_t dlc)
{
    item_t *it = push();
    it->id = id;
    it->dlc = dlc;
    memcpy(it->data, data, dlc);
}

static void push_serial(const uint8_t *bytes, size_t len)
{
    size_t at = 0u;
    while (at < len) {  /* split at random points: the decoder sees any chunking */
        size_t n = 1u + rnd() % (len - at);
        item_t *it = push();
        it->len = (uint8_t)n;
        memcpy(it->data, bytes + at, n);
        at += n;
    }
}

static void send_row(uint16_t seq, uint8_t flags, int corrupt)
{
    int16_t w[OMNI_MAX_WHEELS];
    row_values(seq, w);
    if (link_can) {
        uint8_t bank[2][8], sync[4], crc = OMNI_CRC8_INIT;
        unsigned b, i;
        for (b = 0u; b < 2u; ++b) {
            for (i = 0u; i < 4u; ++i) {
                omni_put_i16(&bank[b][2u * i], w[4u * b + i]);
            }
        }
        omni_put_u16(sync, seq);
        sync[2] = flags;
        crc = omni_crc8_update(crc, bank[0], 8u);
        crc = omni_crc8_update(crc, bank[1], 8u);
        sync[3] = (uint8_t)(omni_crc8_update(crc, sync, 3u) ^ (corrupt ? 0x10u : 0u));
        push_can(cfg.base_id + 0u, bank[0], 8u);
        push_can(cfg.base_id + 1u, bank[1], 8u);
        push_can(cfg.base_id + 2u, sync, 4u);
    } else {
        omni_serial_setpoint_t m;
        uint8_t buf[OMNI_SERIAL_MAX_FRAME];
        size_t n;
        unsigned i;
        m.seq = seq;
        m.flags = flags;
        m.n = WHEELS;
        for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
            m.wheel[i] = w[i];
        }
        n = omni_serial_pack_setpoint(buf, &m);
        if (corrupt) {
            buf[2] ^= 0x04u;
        }
        push_serial(buf, n);
    }
}

static void send_control(const uint8_t *payload, uint8_t len)
{
    if (link_can) {
        push_can(cfg.base_id + 7u, payload, len);
    } else {
        uint8_t buf[OMNI_SERIAL_MAX_FRAME];
        push_serial(buf, omni_serial_pack_control(buf, 0u, payload, len));
    }
}

static void send_stop(uint8_t reason)
{
    if (link_can) {
        push_can(cfg.base_id + 3u, &reason, 1u);
    } else {
        omni_serial_stop_t m;
        uint8_t buf[OMNI_SERIAL_MAX_FRAME];
        m.seq = 0u;
        m.reason = reason;
        push_serial(buf, omni_serial_pack_stop(buf, &m));
    }
    inbox[(in_head - 1u) % INBOX].stop_end = (uint8_t)(1u + reason);
}

static void send_config(uint8_t mode, uint16_t session)
{
    uint8_t p[8];
    omni_control_session_t s;
    omni_control_config_a_t a;
    omni_control_config_b_t b;
    uint8_t token = (uint8_t)rnd();
    s.token = token;
    s.session = session;
    send_control(p, omni_pack_control_session(p, &s));
    a.token = token;
    a.wheels = WHEELS;
    a.mode = mode;
    a.rate_mhz = cfg.rate_mhz;
    send_control(p, omni_pack_control_config_a(p, &a));
    b.token = token;
    b.accel_step = cfg.accel_step_lsb;
    b.scale = cfg.scale_radps_per_lsb;
    send_control(p, omni_pack_control_config_b(p, &b));
}

static void send_op(uint8_t op, uint16_t seq)
{
    uint8_t p[3];
    p[0] = op;
    omni_put_u16(&p[1], seq);
    send_control(p, op == OMNI_OP_CLEAR ? 3u : 1u);
}

/* ---- segments: the host's pieces --------------------------------------------------------- */

/* Piece `words` of wheel w, number num, from tick `start`; `lose` = 1 + the CAN frame not sent (0: all). */
static void send_piece(unsigned w, uint16_t num, uint16_t start, const uint32_t words[5], unsigned lose)
{
    unsigned degree = (unsigned)((words[0] >> 15) & 3u), f, i;
    uint8_t p[8], bytes[16];
    if (!link_can) {
        omni_serial_segment_t m;
        uint8_t buf[OMNI_SERIAL_MAX_FRAME];
        m.seq = start;
        m.tag = (uint8_t)(w | ((num % 32u) << 3));
        m.head = words[0];
        m.n = (uint8_t)(degree + 1u);
        for (i = 0u; i < 4u; ++i) {
            m.coeff[i] = (int32_t)words[1u + i];
        }
        push_serial(buf, omni_serial_pack_segment(buf, &m));
        return;
    }
    {
        omni_control_segment_head_t h;
        h.tag = (uint8_t)(w | ((num % 32u) << 3));
        h.start = start;
        h.head = words[0];
        if (lose != 1u) {
            send_control(p, omni_pack_control_segment_head(p, &h));
        }
    }
    for (i = 0u; i < 4u; ++i) {
        omni_put_u32(&bytes[4u * i], words[1u + i]);
    }
    for (f = 1u; 6u * (f - 1u) < 4u * (degree + 1u); ++f) {
        omni_control_segment_data_t d;
        d.tag = (uint8_t)(w | (f << 3) | ((num & 7u) << 5));
        for (i = 0u; i < 6u; ++i) {
            unsigned at = 6u * (f - 1u) + i;
            d.data[i] = (at < 4u * (degree + 1u)) ? bytes[at] : 0u;
        }
        if (lose != 1u + f) {
            send_control(p, omni_pack_control_segment_data(p, &d));
        }
    }
}

static void send_host_piece(unsigned w, uint16_t num)
{
    uint32_t words[5];
    piece_words(w, num, words);
    send_piece(w, num, (uint16_t)(num * SEG_LEN), words, chance(20u) ? 1u + rnd() % 4u : 0u);
}

/* Anything a broken host or bus could send: random wheel, number, start (never a multiple of 4),
 * head (any length, degree and shifts) and coefficients; or, on CAN, a lone SEGMENT_DATA. */
static void send_garbage_piece(void)
{
    uint32_t words[5];
    unsigned i;
    uint16_t start = (uint16_t)(rnd() | 1u);
    for (i = 0u; i < 5u; ++i) {
        words[i] = (rnd() << 16) ^ rnd();
    }
    if (link_can && chance(300u)) {
        uint8_t p[8];
        omni_control_segment_data_t d;
        d.tag = (uint8_t)rnd();
        for (i = 0u; i < 6u; ++i) {
            d.data[i] = (uint8_t)rnd();
        }
        send_control(p, omni_pack_control_segment_data(p, &d));
        return;
    }
    send_piece(rnd() % 8u, (uint16_t)rnd(), start, words, 0u);
}

/* ---- the contexts --------------------------------------------------------------------- */

/* The receive ISR takes the next item.  A STOP fed: the receiver must not be ARMED once three more
 * ticks completed (the one running, the next, and one more if the STOP was kept aside mid-write). */
static void isr_feed_next(void)
{
    item_t *it;
    if (in_tail == in_head) {
        return;
    }
    it = &inbox[in_tail++ % INBOX];
    in_isr = 1;
    if (it->can) {
        omni_rx_feed_can(&rx, it->id, it->ext != 0u, it->rtr != 0u, it->dlc, it->data);
    } else {
        omni_rx_feed_serial(&rx, it->data, it->len);
    }
    in_isr = 0;
    n_feeds++;
    {
        char text[160];
        snprintf(text, sizeof text, "feed %s id %lx d0 %02x d1 %02x d2 %02x len %u stop %u gen %lu tick %lu",
                 in_tick ? "(in tick)" : "", (unsigned long)it->id, it->data[0], it->data[1], it->data[2],
                 it->can ? it->dlc : it->len, it->stop_end, (unsigned long)it->gen, n_ticks);
        note(text);
    }
    if (it->stop_end) {
        stops_fed++;
        if (it->stop_end > 1u + OMNI_STOP_FAULT) {
            emergencies_fed++;
            latch_check_at = n_ticks + 3u;  /* LATCHED by then (the release needs a handshake) */
        }
    }
    if (it->stop_end && stop_check_at == 0u) {
        stop_check_at = n_ticks + 3u;
        check_gen = it->gen;
    } else if (stop_check_at != 0u && it->gen > check_gen) {
        stop_check_at = 0u;           /* what the host sent after the STOP came before the check */
        latch_check_at = 0u;
    }
}

static void check_pages(void)
{
    uint32_t id;
    uint8_t dlc, data[8], frame[OMNI_SERIAL_MAX_FRAME];
    size_t n;
    while (omni_rx_poll_can_tx(&rx, &id, &dlc, data)) {
        if (id != cfg.base_id + 6u || dlc != 8u || data[0] > OMNI_KIND_PIECES) {
            fail("a CAN STATUS frame that is no page");
        }
    }
    while ((n = omni_rx_poll_serial_tx(&rx, frame, sizeof frame)) != 0u) {
        omni_serial_decoder_t dec;
        omni_serial_msg_t msg;
        size_t i;
        int got = 0;
        if (frame[0] != 0u || frame[n - 1u] != 0u) {
            fail("a serial STATUS frame without its two 0x00");
        }
        omni_serial_decoder_init(&dec);
        for (i = 0u; i < n; ++i) {
            got += omni_serial_feed(&dec, frame[i], &msg);
        }
        if (got != 1 || msg.type != OMNI_SERIAL_TYPE_STATUS) {
            fail("a serial STATUS frame the decoder refuses");
        }
    }
}

static void check_publication(const omni_rx_output_t *o)
{
    unsigned i;
    for (i = 0u; i < WHEELS; ++i) {
        int d = o->wheel_lsb[i] - last_pub.wheel_lsb[i];
        if (d > (int)cfg.accel_step_lsb || -d > (int)cfg.accel_step_lsb) {
            fail("an output moved by more than the accel step");
        }
        if (o->state == OMNI_STATE_DISARMED && o->wheel_lsb[i] != 0) {
            fail("DISARMED with a non-zero output");
        }
    }
    if (big_step && o->mode != OMNI_MODE_SEGMENTS) {  /* segments: a held wheel beside played ones */
        int zero = 1;
        for (i = 0u; i < WHEELS; ++i) {
            zero = zero && o->wheel_lsb[i] == 0;
        }
        for (i = 1u; i < WHEELS && !zero; ++i) {
            if (o->wheel_lsb[i] != mix(o->wheel_lsb[0], i)) {
                fail("a torn row reached the output");
            }
        }
    }
    n_armed += o->state == OMNI_STATE_ARMED;
    n_seg_armed += o->state == OMNI_STATE_ARMED && o->mode == OMNI_MODE_SEGMENTS;
    last_pub = *o;
}

/* Every piece the tick has loaded is, word for word and with its start tick, a piece the host made:
 * piece_words(w, n) from tick 4n for the n its C3 names, n = its number mod 32 (a host that lost
 * track of the firmware's window files pieces under other numbers: the tag carries n mod 32 only),
 * or a garbage one (start not a multiple of 4).  A torn slot read would mix two pieces. */
static void check_loaded(void)
{
    unsigned w, i;
    if (rx.mode != OMNI_MODE_SEGMENTS) {
        return;
    }
    for (w = 0u; w < WHEELS; ++w) {
        const omni_rx_seg_wheel_t *s = &rx.seg_wheel[w];
        uint32_t want[5];
        uint16_t n = (uint16_t)(s->words[4] >> 4);
        if (!s->loaded || (s->start % SEG_LEN) != 0u) {
            continue;
        }
        piece_words(w, n, want);
        for (i = 0u; i < 5u; ++i) {
            if (s->words[i] != want[i]) {
                fail("a loaded piece that is not a piece the host sent (a torn slot read)");
            }
        }
        if (s->start != (uint16_t)(n * SEG_LEN) || (n % 32u) != (s->num % 32u)) {
            fail("a loaded piece with the start or number of another piece (a torn slot read)");
        }
        n_loaded_checks++;
    }
}

static void run_tick(void)
{
    const omni_rx_output_t *o;
    uint32_t busy = rx.counters.slot_busy;
    in_tick = 1;
    omni_rx_tick(&rx);
    in_tick = 0;
    n_seg_busy += rx.mode == OMNI_MODE_SEGMENTS ? rx.counters.slot_busy - busy : 0u;
    o = &rx.pub[rx.pub_count & 1u];   /* the publication just made (no barrier on the way) */
    history[o->ticks % HISTORY] = *o;
    hist_valid[o->ticks % HISTORY] = o->ticks + 1u;
    check_publication(o);
    check_loaded();
    n_ticks++;
    {
        char text[160];
        snprintf(text, sizeof text, "tick %lu %s seq %u play %u arm_edge %u stops %lu", n_ticks,
                 omni_rx_state_name(o->state), o->seq, o->play, rx.arm_edge, (unsigned long)o->counters.stops);
        note(text);
    }
    if (stop_check_at != 0u && n_ticks >= stop_check_at) {
        if (o->state == OMNI_STATE_ARMED) {
            fail("ARMED three ticks after a STOP");
        }
        stop_check_at = 0u;
        n_stop_checks++;
    }
    if (latch_check_at != 0u && n_ticks >= latch_check_at) {
        if (o->state != OMNI_STATE_LATCHED) {
            fail("an EMERGENCY fed three ticks ago did not latch");
        }
        latch_check_at = 0u;
        n_latch_checks++;
    }
    if (o->counters.stops > stops_fed || o->counters.emergencies > emergencies_fed) {
        fail("more STOPs or EMERGENCYs taken than were fed");
    }
    check_pages();
}

static void reader(void)
{
    omni_rx_output_t out;
    in_reader = 1;
    omni_rx_snapshot(&rx, &out);
    in_reader = 0;
    n_snapshots++;
    if (hist_valid[out.ticks % HISTORY] != out.ticks + 1u
        || memcmp(&history[out.ticks % HISTORY], &out, sizeof out) != 0) {
        fail("a snapshot that is not the publication of its tick");
    }
}

/* The tick preempts the ISR at a barrier, where no slot is half-copied; a real interrupt can come
 * between any two stores.  So a slot the ISR is writing (odd version) gets part of its content
 * scribbled while the tick runs, as a copy cut short would leave it, and put back after (what the
 * ISR's copy does when it resumes).  A tick that read such a slot would play a row or piece nobody
 * sent.  Called twice around the tick: the second call undoes the first (`undo`). */
static void scribble_half_written(int undo)
{
    unsigned i, w;
    for (i = 0u; i < OMNI_BUFFER_ROWS; ++i) {
        if (rx.ring[i].version & 1u) {
            rx.ring[i].row.wheel[2] = (int16_t)(rx.ring[i].row.wheel[2] ^ 0x5555);
            n_scribbles += !undo;
        }
    }
    for (w = 0u; w < OMNI_RX_SEG_WHEELS; ++w) {
        for (i = 0u; i < OMNI_RX_SEGMENTS; ++i) {
            if (rx.seg_ring[w][i].version & 1u) {
                rx.seg_ring[w][i].words[3] ^= 0xA5A5A5A5u;
                n_scribbles += !undo;
            }
        }
    }
}

static void fuzz_barrier(void)
{
    __asm__ __volatile__("" ::: "memory");
    n_barriers++;
    if (!running) {
        return;
    }
    if (!mode_tick && in_tick && !in_isr && chance(300u)) {
        n_isr_in_tick++;
        isr_feed_next();
    } else if (mode_tick && in_isr && !in_tick && chance(200u)) {
        n_tick_in_isr++;
        scribble_half_written(0);
        run_tick();
        scribble_half_written(1);
    }
    if (!in_reader && chance(100u)) {
        reader();
    }
    __asm__ __volatile__("" ::: "memory");
}

/* ---- the host's behaviour, one period at a time ---------------------------------------- */

typedef struct {
    int buffered, segments, streaming, wait, latched, lead;
    uint16_t seq, next_q, session, next_piece[WHEELS];
    unsigned long play_tick;
} host_t;

/* Segments: each wheel's next pieces while the ring (OMNI_RX_SEGMENTS, one short of it: the
 * firmware's window moves at the end of its tick) and the lead allow. */
static void host_pieces(host_t *h)
{
    uint16_t play = (uint16_t)(n_ticks - h->play_tick);
    unsigned w;
    for (w = 0u; w < WHEELS; ++w) {
        while ((uint16_t)(h->next_piece[w] - play / SEG_LEN) < OMNI_RX_SEGMENTS - 1u
               && (uint16_t)(h->next_piece[w] * SEG_LEN - play) < (uint16_t)h->lead) {
            if (!chance(30u)) {                  /* else lost */
                send_host_piece(w, h->next_piece[w]);
            }
            h->next_piece[w]++;
        }
    }
    if (chance(300u)) {                          /* resent just as the tick loads it */
        send_host_piece(rnd() % WHEELS, (uint16_t)((play + 1u) / SEG_LEN));
    }
    if (chance(10u)) {
        send_garbage_piece();
    }
    if (chance(3u)) {
        uint8_t p[3];
        omni_control_segment_end_t e;
        e.end = (uint16_t)(play + rnd() % 20u);
        send_control(p, omni_pack_control_segment_end(p, &e));
    }
}

static void host_start(host_t *h)
{
    unsigned kind = rnd() % 3u;                  /* live, buffered, segments */
    h->buffered = kind == 1u;
    h->segments = kind == 2u;
    h->session = (uint16_t)(1u + rnd() % 65535u);
    if (h->latched || kind != 0u || chance(500u)) {
        send_config(h->segments ? OMNI_MODE_SEGMENTS : h->buffered ? OMNI_MODE_BUFFERED : OMNI_MODE_LIVE,
                    h->session);
        h->latched = 0;
    } else {                       /* no handshake: live, the mode as it is */
        if (rx.mode != OMNI_MODE_LIVE) {
            send_config(OMNI_MODE_LIVE, h->session);
        }
    }
    h->seq = 0u;
    h->streaming = 1;
    h->lead = 2 + (int)(rnd() % 20u);
    if (h->buffered) {
        send_op(OMNI_OP_CLEAR, 0u);
        for (h->next_q = 0u; h->next_q < (uint16_t)h->lead; ++h->next_q) {
            send_row(h->next_q, OMNI_FLAG_ENABLE | OMNI_FLAG_QUEUE, 0);
        }
        send_op(OMNI_OP_PLAY, 0u);
        h->play_tick = n_ticks;
    }
    if (h->segments) {
        unsigned w;
        h->lead = 4 + (int)(rnd() % 40u);
        send_op(OMNI_OP_CLEAR, 0u);
        for (w = 0u; w < WHEELS; ++w) {
            h->next_piece[w] = 0u;
        }
        h->play_tick = n_ticks;
        host_pieces(h);
        send_op(OMNI_OP_PLAY, 0u);
    }
}

static void host_stop(host_t *h)
{
    uint8_t reason = (uint8_t)(rnd() % 5u);    /* 3 and 4: an emergency (4: an unknown code) */
    send_stop(reason);
    h->streaming = 0;
    h->wait = 5 + (int)(rnd() % 30u);
    if (reason > OMNI_STOP_FAULT) {
        h->latched = 1;
        send_stop(0u);                          /* released by STOP 0 and the next handshake */
    }
    host_gen++;
}

static void host_period(host_t *h)
{
    unsigned k, burst;
    if (!h->streaming) {
        if (--h->wait <= 0) {
            host_start(h);
        }
        return;
    }
    if (h->segments) {
        host_pieces(h);
    } else if (h->buffered) {
        uint16_t play = (uint16_t)(n_ticks - h->play_tick);
        burst = chance(20u) ? 40u : 4u;         /* now and then a burst that overflows the FIFO */
        for (k = 0u; k < burst && (uint16_t)(h->next_q - play) < (uint16_t)h->lead; ++k) {
            send_row(h->next_q, OMNI_FLAG_ENABLE | OMNI_FLAG_QUEUE, chance(30u));
            h->next_q++;
        }
        if (chance(300u)) {                      /* a row resent just in time: the slot the tick plays */
            send_row((uint16_t)(play + (uint16_t)(rnd() % 3u)), OMNI_FLAG_ENABLE | OMNI_FLAG_QUEUE, 0);
        }
    } else {
        burst = chance(20u) ? 30u : (chance(100u) ? 0u : 1u);
        for (k = 0u; k < burst; ++k) {
            int fault = (int)(rnd() % 20u);
            if (fault == 0) {
                continue;                          /* lost */
            }
            send_row(h->seq, OMNI_FLAG_ENABLE, fault == 1);
            if (fault == 2) {
                send_row(h->seq, OMNI_FLAG_ENABLE, 0);    /* duplicated */
            } else if (fault == 3) {
                send_row((uint16_t)(h->seq - 1000u), OMNI_FLAG_ENABLE, 0);  /* stale */
            }
            h->seq++;
        }
    }
    if (chance(8u)) {
        host_stop(h);
    }
}

/* The receive ISR between two ticks: some of what the host sent (the rest comes later, or, in
 * mode isr, at the tick's barriers). */
static void deliver_some(void)
{
    while (in_tail != in_head && (in_head - in_tail > 16u || chance(mode_tick ? 900u : 500u))) {
        isr_feed_next();
    }
}

int main(int argc, char **argv)
{
    host_t host;
    unsigned long want, period;
    if (argc != 5) {
        fprintf(stderr, "usage: omni_rx_fuzz SEED TICKS isr|tick can|serial\n");
        return 2;
    }
    rng_state = 0x9E3779B97F4A7C15ull * (strtoull(argv[1], NULL, 10) + 1u);
    want = strtoul(argv[2], NULL, 10);
    mode_tick = strcmp(argv[3], "tick") == 0;
    link_can = strcmp(argv[4], "can") == 0;
    big_step = (int)(strtoul(argv[1], NULL, 10) % 2u);  /* odd seeds: outputs reach any row in a tick */
    memset(&cfg, 0, sizeof cfg);
    cfg.wheels = WHEELS;
    cfg.base_id = 0x120u;
    cfg.accel_step_lsb = big_step ? 65535u : (uint16_t)(50u + rnd() % 500u);
    cfg.rate_mhz = 1000000uL;
    cfg.scale_radps_per_lsb = 0.01f;
    cfg.modes = OMNI_MODE_LIVE | OMNI_MODE_BUFFERED | OMNI_MODE_SEGMENTS;
    cfg.boot_id = (uint16_t)rnd();
    omni_rx_init(&rx, &cfg);
    last_pub = rx.pub[rx.pub_count & 1u];
    history[last_pub.ticks % HISTORY] = last_pub;
    hist_valid[last_pub.ticks % HISTORY] = last_pub.ticks + 1u;
    running = 1;
    memset(&host, 0, sizeof host);
    host.wait = 1;
    for (period = 0u; n_ticks < want; ++period) {
        unsigned long before = n_ticks;
        host_period(&host);
        deliver_some();
        if (!mode_tick || n_ticks == before) {
            run_tick();
        }
        if (period > 20u * want) {
            fail("no progress");
        }
    }
    printf("fuzz ticks %lu feeds %lu barriers %lu isr_in_tick %lu tick_in_isr %lu snapshots %lu "
           "stop_checks %lu latch_checks %lu slot_busy %lu holes %lu overflow %lu stops %lu emergencies %lu armed %lu "
           "applied %lu stale %lu big_step %d seg_armed %lu pieces %lu refused %lu skipped %lu "
           "loaded_checks %lu seg_busy %lu scribbles %lu\n",
           n_ticks, n_feeds, n_barriers, n_isr_in_tick, n_tick_in_isr, n_snapshots, n_stop_checks, n_latch_checks,
           (unsigned long)last_pub.counters.slot_busy, (unsigned long)last_pub.counters.holes,
           (unsigned long)last_pub.counters.overflow, (unsigned long)last_pub.counters.stops,
           (unsigned long)last_pub.counters.emergencies, n_armed, (unsigned long)last_pub.counters.applied,
           (unsigned long)last_pub.counters.stale, big_step, n_seg_armed,
           (unsigned long)last_pub.counters.queued_pieces,
           (unsigned long)(last_pub.counters.rejected_pieces + last_pub.counters.broken_pieces),
           (unsigned long)last_pub.counters.skipped_pieces, n_loaded_checks, n_seg_busy, n_scribbles);
    return 0;
}
