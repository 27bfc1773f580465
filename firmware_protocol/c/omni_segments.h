/* omni_segments.h -- evaluator of omnistream polynomial segments (`omnistream export --format
 * c-segments | bin-segments`): per wheel, pieces of degree <= 3 over runs of ticks, played one tick at
 * a time in 32-bit integer arithmetic (no float, no 64-bit arithmetic, no division: Cortex-M0 safe).
 *
 * A piece is 2 + d words (d = degree):
 *     head  bits 0..14 length in ticks (1..32767), bits 15..16 degree d,
 *           bits 17..21 k1, 22..26 k2, 27..31 k3 (shifts, 0 when unused)
 *     C0 .. Cd  coefficients, int32 two's complement
 * Its value at local tick u = 0 .. length-1 (Horner's rule, asr = arithmetic shift right = floor):
 *     h = Cd;  for j = d .. 1: h = C(j-1) + asr(h * u, kj);  value = saturate_int16(asr(h, 14))
 * The exporter proves, by evaluating every tick, that no product or sum of a piece leaves int32;
 * the code below computes in uint32 (wrapping), so even a corrupted piece is never undefined
 * behaviour -- only a wrong value, which the CRC-32 check at boot catches first.
 *
 * A body (the c-segments array, the bin-segments payload) is, for each wheel in order, a u32 piece
 * count and that many pieces; each wheel's lengths add up to the table's rows.
 *
 * Layers:
 *   omni_seg_eval(piece, u)                pure: one value of one piece
 *   omni_seg_wheel_t, _load, _tick         one wheel's cursor: the piece playing and its local tick;
 *                                          the caller feeds it the next piece when one ends (from a
 *                                          table, or from a ring of received pieces)
 *   omni_seg_state_t, omni_seg_start/_next a whole body played tick by tick (the exported table)
 *   omni_seg_bin_parse                     the bin-segments blob checked and opened
 *
 * RAM: omni_seg_state_t is 12 + 12 x OMNI_SEG_MAX_WHEELS bytes (define OMNI_SEG_MAX_WHEELS before the
 * first include; an exported c-segments header defines it as its wheel count if nobody did).
 * Per wheel and tick: d multiplications, d + 1 shifts, d + 1 additions.
 *
 * Hand-written (not generated).  C99 (also valid C++), header-only, no allocation.  omni_seg_eval and
 * omni_seg_crc32_words are pure (any context); a cursor or a state belongs to one context (the control
 * tick): no function here locks anything.
 */
#ifndef OMNI_SEGMENTS_H
#define OMNI_SEGMENTS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifndef OMNI_CRC32_H   /* (already there when embedded in an exported header) */
#include "omni_crc32.h"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#ifndef OMNI_SEG_MAX_WHEELS
#define OMNI_SEG_MAX_WHEELS 8u   /* the native protocol's limit */
#endif
#define OMNI_SEG_OUT_SHIFT 14u
#define OMNI_SEG_MAX_PIECE_TICKS 0x7FFFu

/* Results of omni_seg_start / omni_seg_bin_parse (0 = accepted). */
#define OMNI_SEG_OK 0
#define OMNI_SEG_BAD_WHEELS 1   /* 0 wheels, or more than OMNI_SEG_MAX_WHEELS */
#define OMNI_SEG_SHORT 2        /* the body ends inside a wheel's run of pieces */
#define OMNI_SEG_BAD_PIECE 3    /* a piece of length 0 */
#define OMNI_SEG_BAD_TICKS 4    /* a wheel's pieces do not add up to the rows (or rows = 0) */
#define OMNI_SEG_SIZE 5         /* words are left after the last wheel */
#define OMNI_SEG_BIN_SHORT 6    /* bin: fewer bytes than the 32-byte header, or not whole words */
#define OMNI_SEG_BIN_MAGIC 7    /* bin: not "OMNS" */
#define OMNI_SEG_BIN_VERSION 8  /* bin: another format version, or reserved bits set */
#define OMNI_SEG_BIN_RATE 9     /* bin: rate 0 */
#define OMNI_SEG_BIN_SCALE 10   /* bin: scale zero, negative, infinite or NaN */
#define OMNI_SEG_BIN_CRC 11     /* bin: the body does not match the header's CRC-32 */
#define OMNI_SEG_BIN_ORDER 12   /* bin: this CPU is big-endian (the words are little-endian) */

static inline uint32_t omni_seg_piece_ticks(uint32_t head)
{
    return head & OMNI_SEG_MAX_PIECE_TICKS;
}

static inline unsigned omni_seg_piece_degree(uint32_t head)
{
    return (unsigned)((head >> 15) & 3u);
}

/* Words of the piece whose head this is (2 + degree). */
static inline unsigned omni_seg_piece_words(uint32_t head)
{
    return 2u + omni_seg_piece_degree(head);
}

/* Arithmetic shift right (floor division by 2^k) of an int32 held as its uint32 bits, k <= 31. */
static inline uint32_t omni_seg_asr(uint32_t bits, unsigned k)
{
    return (bits & 0x80000000u) != 0u ? ~(~bits >> k) : bits >> k;
}

/* The value of the piece `piece` (its head word, then its coefficients) at local tick u. */
static inline int16_t omni_seg_eval(const uint32_t *piece, uint32_t u)
{
    uint32_t head = piece[0];
    unsigned degree = omni_seg_piece_degree(head);
    uint32_t h = piece[1u + degree];
    int32_t value;
    for (unsigned j = degree; j > 0u; --j) {
        unsigned k = (unsigned)((head >> (12u + 5u * j)) & 31u);   /* kj at bits 17 + 5 (j - 1) */
        h = piece[j] + omni_seg_asr(h * u, k);
    }
    h = omni_seg_asr(h, OMNI_SEG_OUT_SHIFT);
    value = (h & 0x80000000u) != 0u ? -(int32_t)(~h) - 1 : (int32_t)h;
    if (value > 32767) {
        return 32767;
    }
    return value < -32768 ? (int16_t)-32768 : (int16_t)value;
}

/* ---------------------------------------------------------------- one wheel's cursor */

typedef struct {
    const uint32_t *piece;   /* the piece playing (its head word); NULL: none, `last` is held */
    uint32_t left;           /* pieces after this one (omni_seg_state_t's bookkeeping) */
    uint16_t u;              /* local tick of the next value */
    int16_t last;            /* the last value given */
} omni_seg_wheel_t;

/* Play `piece` from its tick 0 at the next omni_seg_wheel_tick (NULL: hold the last value). */
static inline void omni_seg_wheel_load(omni_seg_wheel_t *w, const uint32_t *piece)
{
    w->piece = piece;
    w->u = 0u;
}

/* This tick's value into *out; true when the piece has ended (load the next one before the next
 * tick) or when there is none (then *out is the last value, held). */
static inline bool omni_seg_wheel_tick(omni_seg_wheel_t *w, int16_t *out)
{
    if (w->piece == NULL) {
        *out = w->last;
        return true;
    }
    w->last = omni_seg_eval(w->piece, w->u);
    *out = w->last;
    w->u = (uint16_t)(w->u + 1u);
    return (uint32_t)w->u >= omni_seg_piece_ticks(w->piece[0]);
}

/* ---------------------------------------------------------------- a body, tick by tick */

typedef struct {
    uint32_t tick;      /* ticks played */
    uint32_t rows;      /* ticks in the body */
    uint8_t wheels;
    omni_seg_wheel_t wheel[OMNI_SEG_MAX_WHEELS];
} omni_seg_state_t;

/* Check the body `words` (n words) of `wheels` wheels x `rows` ticks and set s to play it from its
 * first tick.  Returns OMNI_SEG_OK or the first problem found (s then plays nothing). */
static inline int omni_seg_start(omni_seg_state_t *s, const uint32_t *words, size_t n, unsigned wheels,
                                 uint32_t rows)
{
    size_t at = 0u;
    s->tick = 0u;
    s->rows = 0u;
    s->wheels = 0u;
    if (wheels == 0u || wheels > (unsigned)OMNI_SEG_MAX_WHEELS) {
        return OMNI_SEG_BAD_WHEELS;
    }
    for (unsigned w = 0u; w < wheels; ++w) {
        uint32_t count, ticks = 0u;
        if (at >= n) {
            return OMNI_SEG_SHORT;
        }
        count = words[at++];
        s->wheel[w].piece = count > 0u ? &words[at] : NULL;
        s->wheel[w].left = count > 0u ? count - 1u : 0u;
        s->wheel[w].u = 0u;
        s->wheel[w].last = 0;
        for (uint32_t p = 0u; p < count; ++p) {
            uint32_t len;
            if (at >= n || n - at < omni_seg_piece_words(words[at])) {
                return OMNI_SEG_SHORT;
            }
            len = omni_seg_piece_ticks(words[at]);
            if (len == 0u) {
                return OMNI_SEG_BAD_PIECE;
            }
            if (len > rows - ticks) {
                return OMNI_SEG_BAD_TICKS;
            }
            ticks += len;
            at += omni_seg_piece_words(words[at]);
        }
        if (ticks != rows || rows == 0u) {
            return OMNI_SEG_BAD_TICKS;
        }
    }
    if (at != n) {
        return OMNI_SEG_SIZE;
    }
    s->rows = rows;
    s->wheels = (uint8_t)wheels;
    return OMNI_SEG_OK;
}

/* One tick: every wheel's value into out[0 .. wheels-1]; true while the body plays, false once all
 * its ticks are played (out then holds each wheel's last value).  Control tick context. */
static inline bool omni_seg_next(omni_seg_state_t *s, int16_t *out)
{
    bool playing = s->tick < s->rows;
    for (unsigned w = 0u; w < (unsigned)s->wheels; ++w) {
        omni_seg_wheel_t *wh = &s->wheel[w];
        if (!playing) {
            out[w] = wh->last;
        } else if (omni_seg_wheel_tick(wh, &out[w]) && wh->piece != NULL) {
            const uint32_t *next = wh->piece + omni_seg_piece_words(wh->piece[0]);
            omni_seg_wheel_load(wh, wh->left > 0u ? next : NULL);
            if (wh->left > 0u) {
                wh->left--;
            }
        }
    }
    if (playing) {
        s->tick++;
    }
    return playing;
}

/* The running CRC-32 after `n` words, each as 4 little-endian bytes (any CPU byte order). */
static inline uint32_t omni_seg_crc32_update_words(uint32_t crc, const uint32_t *words, size_t n)
{
    for (size_t i = 0u; i < n; ++i) {
        uint8_t bytes[4];
        bytes[0] = (uint8_t)(words[i] & 0xFFu);
        bytes[1] = (uint8_t)((words[i] >> 8) & 0xFFu);
        bytes[2] = (uint8_t)((words[i] >> 16) & 0xFFu);
        bytes[3] = (uint8_t)(words[i] >> 24);
        crc = omni_crc32_update(crc, bytes, 4u);
    }
    return crc;
}

/* ---------------------------------------------------------------- the bin-segments blob */

#define OMNI_SEG_BIN_FORMAT 1u
#define OMNI_SEG_BIN_HEADER_WORDS 8u   /* 32 bytes */

typedef struct {
    uint16_t version;
    uint16_t wheels;
    uint32_t rows;
    uint32_t rate_mhz;
    uint32_t scale_bits;        /* the f32 scale's IEEE-754 bits (rad/s at the motor per LSB) */
    uint32_t crc32;             /* CRC-32 of the body */
    uint32_t table_crc32;       /* CRC-32 of the int16 table the pieces reproduce */
    uint16_t accel_step_lsb;
    const uint32_t *body;
    size_t body_words;
} omni_seg_bin_t;

/* Check the blob (`len` bytes, read into 32-bit words: any 4-byte aligned buffer) and open it:
 * header, CRC-32 and the body's shape (omni_seg_start's checks, into `s`, ready to play).  The words
 * are little-endian, so a big-endian CPU gets OMNI_SEG_BIN_ORDER. */
static inline int omni_seg_bin_parse(const uint32_t *blob, size_t len, omni_seg_bin_t *hdr,
                                     omni_seg_state_t *s)
{
    const uint8_t *b = (const uint8_t *)blob;
    const uint32_t one = 1u;
    uint32_t exponent;
    if (*(const uint8_t *)&one != 1u) {
        return OMNI_SEG_BIN_ORDER;
    }
    if (len < 4u * OMNI_SEG_BIN_HEADER_WORDS || len % 4u != 0u) {
        return OMNI_SEG_BIN_SHORT;
    }
    if (b[0] != 'O' || b[1] != 'M' || b[2] != 'N' || b[3] != 'S') {
        return OMNI_SEG_BIN_MAGIC;
    }
    hdr->version = (uint16_t)(blob[1] & 0xFFFFu);
    hdr->wheels = (uint16_t)(blob[1] >> 16);
    hdr->rows = blob[2];
    hdr->rate_mhz = blob[3];
    hdr->scale_bits = blob[4];
    hdr->crc32 = blob[5];
    hdr->table_crc32 = blob[6];
    hdr->accel_step_lsb = (uint16_t)(blob[7] & 0xFFFFu);
    hdr->body = blob + OMNI_SEG_BIN_HEADER_WORDS;
    hdr->body_words = len / 4u - OMNI_SEG_BIN_HEADER_WORDS;
    if (hdr->version != OMNI_SEG_BIN_FORMAT || (blob[7] >> 16) != 0u) {
        return OMNI_SEG_BIN_VERSION;
    }
    if (hdr->rate_mhz == 0u) {
        return OMNI_SEG_BIN_RATE;
    }
    exponent = (hdr->scale_bits >> 23) & 0xFFu;
    if ((hdr->scale_bits & 0x80000000u) != 0u || exponent == 0xFFu || (hdr->scale_bits & 0x7FFFFFFFu) == 0u) {
        return OMNI_SEG_BIN_SCALE;
    }
    if (omni_crc32_final(omni_seg_crc32_update_words(OMNI_CRC32_INIT, hdr->body, hdr->body_words))
        != hdr->crc32) {
        return OMNI_SEG_BIN_CRC;
    }
    return omni_seg_start(s, hdr->body, hdr->body_words, hdr->wheels, hdr->rows);
}

#ifdef __cplusplus
}
#endif

#endif /* OMNI_SEGMENTS_H */
