/* omni_protocol.h -- omnistream native wire protocol v3: host <-> motor-controller firmware.
 *
 * GENERATED FILE -- DO NOT EDIT.  Regenerate with:  python -m firmware_protocol generate
 * Source: firmware_protocol/definition.py and firmware_protocol/templates/omni_runtime.h.in.
 * Documentation: firmware_protocol/PROTOCOL.md.
 *
 * C99, header-only (static inline), no allocation, no dependencies beyond <stddef.h>,
 * <stdint.h> and <string.h> (memcpy of a float).  Every multi-byte field is little-endian.
 */
#ifndef OMNI_PROTOCOL_H
#define OMNI_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- Constants ----------------------------------------------------------- */

#define OMNI_PROTOCOL_VERSION 3
#define OMNI_WATCHDOG_MS 20                              /* no fresh row for this long -> ramp to zero */
#define OMNI_DEFAULT_BASE_ID 0x100u                      /* 11-bit CAN base id B */
#define OMNI_DEFAULT_SCALE_RADPS_PER_LSB 0.01f           /* rad/s per setpoint LSB */
#define OMNI_DEFAULT_SERIAL_BAUD 1000000uL
#define OMNI_MAX_WHEELS 8u
#define OMNI_SEGMENT_MAX_COEFFS 4u                       /* C0..C3: a piece of degree <= 3 */
#define OMNI_SEGMENT_RING_MAX 16u                        /* largest OMNI_RX_SEGMENTS: half the piece number's 5 bits */
#define OMNI_SEGMENT_FRAGMENT_BYTES 6u                   /* coefficient bytes per SEGMENT_DATA */
#define OMNI_WHEELS_PER_CAN_FRAME 4u
#define OMNI_CAN_ID_BLOCK 8u                             /* ids B .. B+7 belong to the protocol */
#ifndef OMNI_BUFFER_ROWS
#define OMNI_BUFFER_ROWS 256u                            /* buffered ring; override with -D, a power of two */
#endif
#define OMNI_STATUS_PERIOD_MS 10u                        /* STATUS at least this often unless DISARMED */
#define OMNI_COUNTERS_EVERY 10u                          /* a COUNTERS page every Nth STATUS period */
#define OMNI_START_ROWS 8u                               /* a live stream arms only on a row with seq below */
#define OMNI_SEQ_WINDOW 1024u                            /* a live row is ahead if 1 <= seq - last <= this */
#define OMNI_END_WAIT_MS 2000u                           /* after a table's end: BUSY to another session this long */
#define OMNI_CRC8_POLY 0x07u
#define OMNI_CRC8_INIT 0x00u
#define OMNI_CRC16_POLY 0x1021u
#define OMNI_CRC16_INIT 0xFFFFu

/* ---- Flags and codes -------------------------------------------------------- */

/* Flag: Tick flags carried by CAN SYNC and serial SETPOINT frames (u8). */
#define OMNI_FLAG_ENABLE 0x01u                           /* drive the motors with this tick's setpoints; clear: ramp to zero (DISARMED) */
#define OMNI_FLAG_LAST 0x02u                             /* this tick is the final table row */
#define OMNI_FLAG_STOP 0x04u                             /* this tick is part of the host's safe-stop ramp: the firmware ramps to zero itself */
#define OMNI_FLAG_QUEUE 0x08u                            /* buffered mode: store this row in the ring at its seq, play it at its own tick */

/* StopReason: Reason code of a STOP frame (u8). */
#define OMNI_STOP_END_OF_TABLE 0u                        /* the table played to its end */
#define OMNI_STOP_OPERATOR_ABORT 1u                      /* Ctrl-C / SIGTERM on the host */
#define OMNI_STOP_FAULT 2u                               /* host-side error (bus error, deadline policy, exception) */
#define OMNI_STOP_EMERGENCY 3u                           /* emergency stop; also how to treat an unknown reason code */

/* StatusFlag: Firmware state bits reported in STATUS frames (u8). */
#define OMNI_STATUS_ENABLED 0x01u                        /* state ARMED: motors are driven from received setpoints */
#define OMNI_STATUS_WATCHDOG 0x02u                       /* the last ramp-out was a watchdog trip (cleared on arming) */
#define OMNI_STATUS_STOPPED 0x04u                        /* the last ramp-out was a STOP (frame, STOP-ramp tick, or a buffered table's end; cleared on arming) */
#define OMNI_STATUS_FAULT 0x08u                          /* a drive fault is active (see the error bits) */
#define OMNI_STATUS_LATCHED 0x10u                        /* an EMERGENCY STOP latched the receiver (state LATCHED) */
#define OMNI_STATUS_BUFFERED 0x20u                       /* the configured mode plays a ring: buffered or segments */
#define OMNI_STATUS_PLAYING 0x40u                        /* buffered or segments mode: the ring is being played */
#define OMNI_STATUS_UNDERRUN 0x80u                       /* the last ramp-out was an underrun (cleared on arming) */

/* ErrorFlag: Firmware error bits reported in STATUS frames (u8); causes are latched until sent. */
#define OMNI_ERROR_DRIVER 0x01u                          /* motor driver reported a fault */
#define OMNI_ERROR_OVERCURRENT 0x02u                     /* current limit tripped */
#define OMNI_ERROR_OVERTEMPERATURE 0x04u                 /* driver or motor over temperature */
#define OMNI_ERROR_UNDERVOLTAGE 0x08u                    /* supply below the driver's minimum */
#define OMNI_ERROR_ENCODER 0x10u                         /* wheel speed measurement lost */

/* ReceiverState: State of the firmware's receiver (u8 in STATUS). */
#define OMNI_STATE_DISARMED 0u                           /* output zero; only the first ENABLE row of a session arms (section 5.2) */
#define OMNI_STATE_ARMED 1u                              /* output follows the setpoints, at most the accel step per tick */
#define OMNI_STATE_STOPPING 2u                           /* ramping the output to zero at the accel step, then DISARMED */
#define OMNI_STATE_LATCHED 3u                            /* EMERGENCY: output ramped to zero, rows ignored until STOP 0..2, then a new handshake (or, live, a row without ENABLE) */

/* Mode: Playback modes (u8 bit set): what the firmware supports, one bit in CONFIG. */
#define OMNI_MODE_LIVE 0x01u                             /* live: apply each tick's setpoints at the next firmware tick (v1) */
#define OMNI_MODE_BUFFERED 0x02u                         /* buffered: queue rows by seq, play row k at firmware tick k after PLAY (v2) */
#define OMNI_MODE_SEGMENTS 0x04u                         /* segments: per-wheel polynomial pieces queued by tick, evaluated by the firmware at each tick (firmware built with OMNI_RX_SEGMENTS) */

/* ControlOp: Opcode of a CONTROL frame (byte 0), host to firmware. */
#define OMNI_OP_CONFIG_A 1u                              /* handshake, first half: token, wheel count, mode, rate */
#define OMNI_OP_CONFIG_B 2u                              /* handshake, second half (same token): accel step, scale; the firmware answers */
#define OMNI_OP_PLAY 3u                                  /* buffered: start (or resume) playing at the play index, one row per tick */
#define OMNI_OP_HOLD 4u                                  /* buffered: stop playing, keep the queue, ramp to zero; PLAY resumes */
#define OMNI_OP_CLEAR 5u                                 /* buffered: discard the queue, stop playing, set the play index to seq */
#define OMNI_OP_SESSION 6u                               /* handshake, first frame (v3): token and the session id the host drew */
#define OMNI_OP_SEGMENT_HEAD 7u                          /* segments: a piece's first frame: wheel, piece number, start tick, head word */
#define OMNI_OP_SEGMENT_DATA 8u                          /* segments: the next 6 bytes of that piece's coefficients */
#define OMNI_OP_SEGMENT_END 9u                           /* segments: the tick after the table's last (playing stops there) */

/* StatusKind: Page of a STATUS frame (byte 0), firmware to host. */
#define OMNI_KIND_STATE 0u                               /* receiver state, status and error bits, boot id, session id */
#define OMNI_KIND_BUFFER 1u                              /* buffered or segments mode: play index, ring level, holes */
#define OMNI_KIND_ECHO_A 2u                              /* handshake answer, first half: version, wheels, modes, rate */
#define OMNI_KIND_ECHO_B 3u                              /* handshake answer, second half: result bits, accel step, scale */
#define OMNI_KIND_COUNTERS 4u                            /* version and the link's first error counters (seq gaps, CRC, missing setpoints) */
#define OMNI_KIND_CLOCK 5u                               /* the free-running tick counter with the play index (buffered) or last applied seq (live) */
#define OMNI_KIND_FAULTS 6u                              /* watchdog trips, underruns, rejected frames and rows */
#define OMNI_KIND_LINK 7u                                /* bad CAN frames, serial errors, overwritten live rows */
#define OMNI_KIND_ROWS 8u                                /* rows applied, stale rows ignored, ring slots busy at their tick */
#define OMNI_KIND_PIECES 9u                              /* segments mode: pieces queued, refused or broken, and skipped */

/* ConfigResult: Handshake answer bits in STATUS ECHO_B (u8); 0 = the CONFIG was accepted. */
#define OMNI_CONFIG_WHEELS 0x01u                         /* wheel count differs from the firmware's */
#define OMNI_CONFIG_SCALE 0x02u                          /* scale differs from the firmware's */
#define OMNI_CONFIG_RATE 0x04u                           /* rate differs from the firmware's */
#define OMNI_CONFIG_ACCEL 0x08u                          /* accel step is 0 or above the firmware's */
#define OMNI_CONFIG_MODE 0x10u                           /* mode is not one supported bit */
#define OMNI_CONFIG_INCOMPLETE 0x20u                     /* CONFIG_B without the CONFIG_A of the same token just before it */
#define OMNI_CONFIG_BUSY 0x40u                           /* CONFIG while not DISARMED or while the ring plays, whatever its session (nothing changed) */
#define OMNI_CONFIG_LATCHED 0x80u                        /* CONFIG while an EMERGENCY latches the receiver and no STOP 0..2 followed it (nothing changed) */

/* ---- Serial frames: 0x00, COBS(type u8, seq u16, payload, CRC-16 u16), 0x00 ---- */

#define OMNI_SERIAL_TYPE_SETPOINT 0x01u                  /* SETPOINT, host -> firmware */
#define OMNI_SERIAL_FIXED_SETPOINT 5u                    /* type, seq and fixed fields */
#define OMNI_SERIAL_SIZE_SETPOINT(n) (5u + 2u * (size_t)(n) + 2u) /* decoded, CRC included */

#define OMNI_SERIAL_TYPE_STOP 0x03u                      /* STOP, host -> firmware */
#define OMNI_SERIAL_FIXED_STOP 4u                        /* type, seq and fixed fields */
#define OMNI_SERIAL_SIZE_STOP 6u                         /* decoded, CRC included */

#define OMNI_SERIAL_TYPE_CONTROL 0x05u                   /* CONTROL, host -> firmware */
#define OMNI_SERIAL_FIXED_CONTROL 3u                     /* type, seq and fixed fields */
#define OMNI_SERIAL_SIZE_CONTROL(len) (3u + (size_t)(len) + 2u) /* decoded, CRC included, len payload bytes */

#define OMNI_SERIAL_TYPE_SEGMENT 0x06u                   /* SEGMENT, host -> firmware */
#define OMNI_SERIAL_FIXED_SEGMENT 9u                     /* type, seq and fixed fields */
#define OMNI_SERIAL_SIZE_SEGMENT(n) (9u + 4u * (size_t)(n) + 2u) /* decoded, CRC included */

#define OMNI_SERIAL_TYPE_STATUS 0x81u                    /* STATUS, firmware -> host */
#define OMNI_SERIAL_FIXED_STATUS 3u                      /* type, seq and fixed fields */
#define OMNI_SERIAL_SIZE_STATUS(len) (3u + (size_t)(len) + 2u) /* decoded, CRC included, len payload bytes */

#define OMNI_SERIAL_TYPE_FEEDBACK 0x82u                  /* FEEDBACK, firmware -> host */
#define OMNI_SERIAL_FIXED_FEEDBACK 4u                    /* type, seq and fixed fields */
#define OMNI_SERIAL_SIZE_FEEDBACK(n) (4u + 2u * (size_t)(n) + 2u) /* decoded, CRC included */

#define OMNI_SERIAL_MAX_DECODED 27u                      /* largest decoded frame */
#define OMNI_SERIAL_MAX_ENCODED 28u                      /* largest COBS frame, 0x00 excluded */
#define OMNI_SERIAL_MAX_FRAME 30u                        /* largest frame sent: 0x00, COBS, 0x00 */
#define OMNI_SERIAL_OK 0
#define OMNI_SERIAL_ERR_COBS 1
#define OMNI_SERIAL_ERR_TRUNCATED 2
#define OMNI_SERIAL_ERR_OVERSIZE 3
#define OMNI_SERIAL_ERR_CRC 4
#define OMNI_SERIAL_ERR_UNKNOWN_TYPE 5

/* ---- Little-endian field access ------------------------------------------ */

static inline uint8_t omni_get_u8(const uint8_t *p) { return p[0]; }
static inline uint16_t omni_get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}
static inline int16_t omni_get_i16(const uint8_t *p)
{
    uint16_t v = omni_get_u16(p);
    return (v & 0x8000u) ? (int16_t)(-(int32_t)(0x10000uL - v)) : (int16_t)v;
}
static inline void omni_put_u8(uint8_t *p, uint8_t v) { p[0] = v; }
static inline void omni_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}
static inline void omni_put_i16(uint8_t *p, int16_t v) { omni_put_u16(p, (uint16_t)v); }
static inline uint32_t omni_get_u32(const uint8_t *p)
{
    return (uint32_t)omni_get_u16(p) | ((uint32_t)omni_get_u16(p + 2) << 16);
}
static inline void omni_put_u32(uint8_t *p, uint32_t v)
{
    omni_put_u16(p, (uint16_t)(v & 0xFFFFu));
    omni_put_u16(p + 2, (uint16_t)(v >> 16));
}
static inline int32_t omni_get_i32(const uint8_t *p)
{
    uint32_t v = omni_get_u32(p);
    return (v & 0x80000000u) ? (int32_t)(-(int32_t)(~v) - 1) : (int32_t)v;
}
static inline void omni_put_i32(uint8_t *p, int32_t v) { omni_put_u32(p, (uint32_t)v); }
/* IEEE-754 binary32, sent as its bit pattern (u32 LE). */
static inline uint32_t omni_f32_bits(float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    return bits;
}
static inline float omni_get_f32(const uint8_t *p)
{
    uint32_t bits = omni_get_u32(p);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}
static inline void omni_put_f32(uint8_t *p, float v) { omni_put_u32(p, omni_f32_bits(v)); }

/* ---- CRCs (bitwise: no table, a few bytes of flash) -------------------- */

/* CRC-8: poly 0x07, init 0x00, no reflection, no xor-out.  Check: "123456789" -> 0xF4.
 * Chain calls by passing the previous result as crc. */
static inline uint8_t omni_crc8_update(uint8_t crc, const uint8_t *data, size_t len)
{
    size_t i;
    int bit;
    for (i = 0; i < len; ++i) {
        crc = (uint8_t)(crc ^ data[i]);
        for (bit = 0; bit < 8; ++bit) {
            crc = (uint8_t)((unsigned)(crc << 1) ^ ((crc & 0x80u) ? OMNI_CRC8_POLY : 0u));
        }
    }
    return crc;
}

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no xor-out.
 * Check: "123456789" -> 0x29B1. */
static inline uint16_t omni_crc16_update(uint16_t crc, const uint8_t *data, size_t len)
{
    size_t i;
    int bit;
    for (i = 0; i < len; ++i) {
        crc = (uint16_t)(crc ^ ((uint16_t)data[i] << 8));
        for (bit = 0; bit < 8; ++bit) {
            crc = (uint16_t)((unsigned)(crc << 1) ^ ((crc & 0x8000u) ? OMNI_CRC16_POLY : 0u));
        }
    }
    return crc;
}

/* ---- Watchdog ---------------------------------------------------------- */

/* Non-zero when more than OMNI_WATCHDOG_MS passed since the last valid tick
 * (a free-running millisecond counter; wrap-around safe). */
static inline int omni_watchdog_expired(uint32_t last_valid_ms, uint32_t now_ms)
{
    return (uint32_t)(now_ms - last_valid_ms) > (uint32_t)OMNI_WATCHDOG_MS;
}

/* ---- COBS ---------------------------------------------------------------- */

/* Encode len bytes into out (capacity >= len + len / 254 + 1); no delimiter added.
 * Returns the encoded length. */
static inline size_t omni_cobs_encode(const uint8_t *in, size_t len, uint8_t *out)
{
    size_t code_at = 0u, w = 1u, i;
    uint8_t code = 1u;
    for (i = 0; i < len; ++i) {
        if (in[i] == 0u) {
            out[code_at] = code;
            code_at = w++;
            code = 1u;
            continue;
        }
        out[w++] = in[i];
        if (++code == 0xFFu) {
            out[code_at] = code;
            code_at = w++;
            code = 1u;
        }
    }
    out[code_at] = code;
    return w;
}

/* Decode one frame (without its 0x00) into out (capacity cap).  Returns the decoded
 * length, or -1 if a code byte is 0 or runs past the end, or out would overflow. */
static inline long omni_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap)
{
    size_t r = 0u, w = 0u;
    while (r < len) {
        uint8_t code = in[r];
        size_t end = r + code, k;
        if (code == 0u || end > len) {
            return -1;
        }
        for (k = r + 1u; k < end; ++k) {
            if (in[k] == 0u || w >= cap) {
                return -1;
            }
            out[w++] = in[k];
        }
        r = end;
        if (code != 0xFFu && r < len) {
            if (w >= cap) {
                return -1;
            }
            out[w++] = 0u;
        }
    }
    return (long)w;
}

/* ---- CAN messages: classic frames, 11-bit id = B + offset ------------------ */

#define OMNI_CAN_OFFSET_SETPOINT_0_3 0u                  /* SETPOINT_0_3, host -> firmware */
#define OMNI_CAN_DLC_SETPOINT_0_3 8u
#define OMNI_CAN_ID_SETPOINT_0_3(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_SETPOINT_0_3)

/* SETPOINT_0_3 (id B+0, DLC 8): Setpoints of wheels 0..3 for the coming SYNC; unused slots 0. */
typedef struct {
    int16_t wheel[4];                    /* speed setpoint of the wheel (LSB = scale, rad/s) */
} omni_can_setpoint_0_3_t;

static inline void omni_can_pack_setpoint_0_3(uint8_t data[OMNI_CAN_DLC_SETPOINT_0_3], const omni_can_setpoint_0_3_t *m)
{
    omni_put_i16(&data[0], m->wheel[0]);
    omni_put_i16(&data[2], m->wheel[1]);
    omni_put_i16(&data[4], m->wheel[2]);
    omni_put_i16(&data[6], m->wheel[3]);
}

/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_SETPOINT_0_3. */
static inline int omni_can_unpack_setpoint_0_3(const uint8_t *data, uint8_t dlc, omni_can_setpoint_0_3_t *m)
{
    if (dlc != OMNI_CAN_DLC_SETPOINT_0_3) {
        return -1;
    }
    m->wheel[0] = omni_get_i16(&data[0]);
    m->wheel[1] = omni_get_i16(&data[2]);
    m->wheel[2] = omni_get_i16(&data[4]);
    m->wheel[3] = omni_get_i16(&data[6]);
    return 0;
}

#define OMNI_CAN_OFFSET_SETPOINT_4_7 1u                  /* SETPOINT_4_7, host -> firmware */
#define OMNI_CAN_DLC_SETPOINT_4_7 8u
#define OMNI_CAN_ID_SETPOINT_4_7(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_SETPOINT_4_7)

/* SETPOINT_4_7 (id B+1, DLC 8): Setpoints of wheels 4..7; sent only when the robot has more than 4 wheels. */
typedef struct {
    int16_t wheel[4];                    /* speed setpoint of the wheel (LSB = scale, rad/s) */
} omni_can_setpoint_4_7_t;

static inline void omni_can_pack_setpoint_4_7(uint8_t data[OMNI_CAN_DLC_SETPOINT_4_7], const omni_can_setpoint_4_7_t *m)
{
    omni_put_i16(&data[0], m->wheel[0]);
    omni_put_i16(&data[2], m->wheel[1]);
    omni_put_i16(&data[4], m->wheel[2]);
    omni_put_i16(&data[6], m->wheel[3]);
}

/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_SETPOINT_4_7. */
static inline int omni_can_unpack_setpoint_4_7(const uint8_t *data, uint8_t dlc, omni_can_setpoint_4_7_t *m)
{
    if (dlc != OMNI_CAN_DLC_SETPOINT_4_7) {
        return -1;
    }
    m->wheel[0] = omni_get_i16(&data[0]);
    m->wheel[1] = omni_get_i16(&data[2]);
    m->wheel[2] = omni_get_i16(&data[4]);
    m->wheel[3] = omni_get_i16(&data[6]);
    return 0;
}

#define OMNI_CAN_OFFSET_SYNC 2u                          /* SYNC, host -> firmware */
#define OMNI_CAN_DLC_SYNC 4u
#define OMNI_CAN_ID_SYNC(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_SYNC)

/* SYNC (id B+2, DLC 4): Ends a tick: live, applied at the next firmware tick; with QUEUE, stored in the ring. */
typedef struct {
    uint16_t seq;                        /* tick counter mod 65536: the table row index while the table plays, continuing +1 per tick through the safe-stop ramp */
    uint8_t flags;                       /* bit0 ENABLE, bit1 LAST (final table row), bit2 STOP (safe-stop ramp tick), bit3 QUEUE (buffered row); other bits 0 */
    uint8_t crc8;                        /* CRC-8 over this tick's setpoint payload bytes then SYNC bytes 0..2 */
} omni_can_sync_t;

static inline void omni_can_pack_sync(uint8_t data[OMNI_CAN_DLC_SYNC], const omni_can_sync_t *m)
{
    omni_put_u16(&data[0], m->seq);
    omni_put_u8(&data[2], m->flags);
    omni_put_u8(&data[3], m->crc8);
}

/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_SYNC. */
static inline int omni_can_unpack_sync(const uint8_t *data, uint8_t dlc, omni_can_sync_t *m)
{
    if (dlc != OMNI_CAN_DLC_SYNC) {
        return -1;
    }
    m->seq = omni_get_u16(&data[0]);
    m->flags = omni_get_u8(&data[2]);
    m->crc8 = omni_get_u8(&data[3]);
    return 0;
}

#define OMNI_CAN_OFFSET_STOP 3u                          /* STOP, host -> firmware */
#define OMNI_CAN_DLC_STOP 1u
#define OMNI_CAN_ID_STOP(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_STOP)

/* STOP (id B+3, DLC 1): Ramp to zero now (the buffered queue is discarded); EMERGENCY latches. */
typedef struct {
    uint8_t reason;                      /* 0 end of table, 1 operator abort, 2 fault, 3 emergency */
} omni_can_stop_t;

static inline void omni_can_pack_stop(uint8_t data[OMNI_CAN_DLC_STOP], const omni_can_stop_t *m)
{
    omni_put_u8(&data[0], m->reason);
}

/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_STOP. */
static inline int omni_can_unpack_stop(const uint8_t *data, uint8_t dlc, omni_can_stop_t *m)
{
    if (dlc != OMNI_CAN_DLC_STOP) {
        return -1;
    }
    m->reason = omni_get_u8(&data[0]);
    return 0;
}

#define OMNI_CAN_OFFSET_FEEDBACK_0_3 4u                  /* FEEDBACK_0_3, firmware -> host */
#define OMNI_CAN_DLC_FEEDBACK_0_3 8u
#define OMNI_CAN_ID_FEEDBACK_0_3(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_FEEDBACK_0_3)

/* FEEDBACK_0_3 (id B+4, DLC 8): Measured speeds of wheels 0..3 (controller units); unused slots 0. */
typedef struct {
    int16_t wheel[4];                    /* measured speed of the wheel (LSB = scale, rad/s) */
} omni_can_feedback_0_3_t;

static inline void omni_can_pack_feedback_0_3(uint8_t data[OMNI_CAN_DLC_FEEDBACK_0_3], const omni_can_feedback_0_3_t *m)
{
    omni_put_i16(&data[0], m->wheel[0]);
    omni_put_i16(&data[2], m->wheel[1]);
    omni_put_i16(&data[4], m->wheel[2]);
    omni_put_i16(&data[6], m->wheel[3]);
}

/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_FEEDBACK_0_3. */
static inline int omni_can_unpack_feedback_0_3(const uint8_t *data, uint8_t dlc, omni_can_feedback_0_3_t *m)
{
    if (dlc != OMNI_CAN_DLC_FEEDBACK_0_3) {
        return -1;
    }
    m->wheel[0] = omni_get_i16(&data[0]);
    m->wheel[1] = omni_get_i16(&data[2]);
    m->wheel[2] = omni_get_i16(&data[4]);
    m->wheel[3] = omni_get_i16(&data[6]);
    return 0;
}

#define OMNI_CAN_OFFSET_FEEDBACK_4_7 5u                  /* FEEDBACK_4_7, firmware -> host */
#define OMNI_CAN_DLC_FEEDBACK_4_7 8u
#define OMNI_CAN_ID_FEEDBACK_4_7(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_FEEDBACK_4_7)

/* FEEDBACK_4_7 (id B+5, DLC 8): Measured speeds of wheels 4..7; only with more than 4 wheels. */
typedef struct {
    int16_t wheel[4];                    /* measured speed of the wheel (LSB = scale, rad/s) */
} omni_can_feedback_4_7_t;

static inline void omni_can_pack_feedback_4_7(uint8_t data[OMNI_CAN_DLC_FEEDBACK_4_7], const omni_can_feedback_4_7_t *m)
{
    omni_put_i16(&data[0], m->wheel[0]);
    omni_put_i16(&data[2], m->wheel[1]);
    omni_put_i16(&data[4], m->wheel[2]);
    omni_put_i16(&data[6], m->wheel[3]);
}

/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_FEEDBACK_4_7. */
static inline int omni_can_unpack_feedback_4_7(const uint8_t *data, uint8_t dlc, omni_can_feedback_4_7_t *m)
{
    if (dlc != OMNI_CAN_DLC_FEEDBACK_4_7) {
        return -1;
    }
    m->wheel[0] = omni_get_i16(&data[0]);
    m->wheel[1] = omni_get_i16(&data[2]);
    m->wheel[2] = omni_get_i16(&data[4]);
    m->wheel[3] = omni_get_i16(&data[6]);
    return 0;
}

#define OMNI_CAN_OFFSET_STATUS 6u                        /* STATUS, firmware -> host */
#define OMNI_CAN_DLC_STATUS 8u                           /* the longest; each variant has its own length */
#define OMNI_CAN_ID_STATUS(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_STATUS)

#define OMNI_LEN_STATUS_STATE 8u                         /* bytes of STATUS STATE, byte 0 included */

/* STATUS STATE (OMNI_KIND_STATE, 8 bytes): Receiver state and identity: which boot, which session. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint8_t status;                      /* StatusFlag bits */
    uint8_t errors;                      /* ErrorFlag bits latched since the previous STATE page */
    uint16_t boot_id;                    /* drawn by the firmware at boot: another value means it restarted */
    uint16_t session;                    /* session id of the last accepted CONFIG (0: none since boot) */
} omni_status_state_t;

/* Writes OMNI_LEN_STATUS_STATE bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_state(uint8_t data[OMNI_LEN_STATUS_STATE], const omni_status_state_t *m)
{
    data[0] = OMNI_KIND_STATE;
    omni_put_u8(&data[1], m->state);
    omni_put_u8(&data[2], m->status);
    omni_put_u8(&data[3], m->errors);
    omni_put_u16(&data[4], m->boot_id);
    omni_put_u16(&data[6], m->session);
    return OMNI_LEN_STATUS_STATE;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_STATE or byte 0 is not OMNI_KIND_STATE. */
static inline int omni_unpack_status_state(const uint8_t *data, uint8_t len, omni_status_state_t *m)
{
    if (len != OMNI_LEN_STATUS_STATE || data[0] != OMNI_KIND_STATE) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->status = omni_get_u8(&data[2]);
    m->errors = omni_get_u8(&data[3]);
    m->boot_id = omni_get_u16(&data[4]);
    m->session = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_LEN_STATUS_BUFFER 8u                        /* bytes of STATUS BUFFER, byte 0 included */

/* STATUS BUFFER (OMNI_KIND_BUFFER, 8 bytes): Buffered playback. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint16_t play;                       /* play index: seq of the next row to play */
    uint16_t level;                      /* rows queued ahead of the play index, holes included */
    uint16_t holes;                      /* rows not played at their tick (missing or busy; previous row held), since boot, mod 65536 */
} omni_status_buffer_t;

/* Writes OMNI_LEN_STATUS_BUFFER bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_buffer(uint8_t data[OMNI_LEN_STATUS_BUFFER], const omni_status_buffer_t *m)
{
    data[0] = OMNI_KIND_BUFFER;
    omni_put_u8(&data[1], m->state);
    omni_put_u16(&data[2], m->play);
    omni_put_u16(&data[4], m->level);
    omni_put_u16(&data[6], m->holes);
    return OMNI_LEN_STATUS_BUFFER;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_BUFFER or byte 0 is not OMNI_KIND_BUFFER. */
static inline int omni_unpack_status_buffer(const uint8_t *data, uint8_t len, omni_status_buffer_t *m)
{
    if (len != OMNI_LEN_STATUS_BUFFER || data[0] != OMNI_KIND_BUFFER) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->play = omni_get_u16(&data[2]);
    m->level = omni_get_u16(&data[4]);
    m->holes = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_LEN_STATUS_ECHO_A 8u                        /* bytes of STATUS ECHO_A, byte 0 included */

/* STATUS ECHO_A (OMNI_KIND_ECHO_A, 8 bytes): Handshake answer, first half: the firmware's own configuration. */
typedef struct {
    uint8_t version;                     /* OMNI_PROTOCOL_VERSION of the firmware */
    uint8_t wheels;                      /* the firmware's wheel count */
    uint8_t modes;                       /* Mode bits the firmware supports */
    uint32_t rate_mhz;                   /* the firmware's tick rate, mHz */
} omni_status_echo_a_t;

/* Writes OMNI_LEN_STATUS_ECHO_A bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_echo_a(uint8_t data[OMNI_LEN_STATUS_ECHO_A], const omni_status_echo_a_t *m)
{
    data[0] = OMNI_KIND_ECHO_A;
    omni_put_u8(&data[1], m->version);
    omni_put_u8(&data[2], m->wheels);
    omni_put_u8(&data[3], m->modes);
    omni_put_u32(&data[4], m->rate_mhz);
    return OMNI_LEN_STATUS_ECHO_A;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_ECHO_A or byte 0 is not OMNI_KIND_ECHO_A. */
static inline int omni_unpack_status_echo_a(const uint8_t *data, uint8_t len, omni_status_echo_a_t *m)
{
    if (len != OMNI_LEN_STATUS_ECHO_A || data[0] != OMNI_KIND_ECHO_A) {
        return -1;
    }
    m->version = omni_get_u8(&data[1]);
    m->wheels = omni_get_u8(&data[2]);
    m->modes = omni_get_u8(&data[3]);
    m->rate_mhz = omni_get_u32(&data[4]);
    return 0;
}

#define OMNI_LEN_STATUS_ECHO_B 8u                        /* bytes of STATUS ECHO_B, byte 0 included */

/* STATUS ECHO_B (OMNI_KIND_ECHO_B, 8 bytes): Handshake answer, second half. */
typedef struct {
    uint8_t result;                      /* ConfigResult bits; 0 = CONFIG accepted (mode switched, session taken) */
    uint16_t accel_step;                 /* the firmware's accel step, LSB per tick */
    float scale;                         /* the firmware's scale, rad/s per LSB */
} omni_status_echo_b_t;

/* Writes OMNI_LEN_STATUS_ECHO_B bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_echo_b(uint8_t data[OMNI_LEN_STATUS_ECHO_B], const omni_status_echo_b_t *m)
{
    data[0] = OMNI_KIND_ECHO_B;
    omni_put_u8(&data[1], m->result);
    omni_put_u16(&data[2], m->accel_step);
    omni_put_f32(&data[4], m->scale);
    return OMNI_LEN_STATUS_ECHO_B;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_ECHO_B or byte 0 is not OMNI_KIND_ECHO_B. */
static inline int omni_unpack_status_echo_b(const uint8_t *data, uint8_t len, omni_status_echo_b_t *m)
{
    if (len != OMNI_LEN_STATUS_ECHO_B || data[0] != OMNI_KIND_ECHO_B) {
        return -1;
    }
    m->result = omni_get_u8(&data[1]);
    m->accel_step = omni_get_u16(&data[2]);
    m->scale = omni_get_f32(&data[4]);
    return 0;
}

#define OMNI_LEN_STATUS_COUNTERS 8u                      /* bytes of STATUS COUNTERS, byte 0 included */

/* STATUS COUNTERS (OMNI_KIND_COUNTERS, 8 bytes): Version and error counters. */
typedef struct {
    uint8_t version;                     /* OMNI_PROTOCOL_VERSION of the firmware */
    uint16_t seq_gaps;                   /* applied seq not previous + 1, since boot, mod 65536 */
    uint16_t crc_errors;                 /* CAN ticks with a CRC-8 mismatch, since boot, mod 65536 */
    uint16_t missing_setpoint;           /* SYNC before every setpoint frame of its tick, since boot, mod 65536 */
} omni_status_counters_t;

/* Writes OMNI_LEN_STATUS_COUNTERS bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_counters(uint8_t data[OMNI_LEN_STATUS_COUNTERS], const omni_status_counters_t *m)
{
    data[0] = OMNI_KIND_COUNTERS;
    omni_put_u8(&data[1], m->version);
    omni_put_u16(&data[2], m->seq_gaps);
    omni_put_u16(&data[4], m->crc_errors);
    omni_put_u16(&data[6], m->missing_setpoint);
    return OMNI_LEN_STATUS_COUNTERS;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_COUNTERS or byte 0 is not OMNI_KIND_COUNTERS. */
static inline int omni_unpack_status_counters(const uint8_t *data, uint8_t len, omni_status_counters_t *m)
{
    if (len != OMNI_LEN_STATUS_COUNTERS || data[0] != OMNI_KIND_COUNTERS) {
        return -1;
    }
    m->version = omni_get_u8(&data[1]);
    m->seq_gaps = omni_get_u16(&data[2]);
    m->crc_errors = omni_get_u16(&data[4]);
    m->missing_setpoint = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_LEN_STATUS_CLOCK 8u                         /* bytes of STATUS CLOCK, byte 0 included */

/* STATUS CLOCK (OMNI_KIND_CLOCK, 8 bytes): The firmware's clock: one receive stamp pairs a firmware tick with the play position. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint16_t seq;                        /* buffered mode: the play index (that row plays at tick + 1 while playing); live mode: the seq of the last applied row */
    uint32_t tick;                       /* firmware ticks since boot, mod 2^32, at the end of which seq held */
} omni_status_clock_t;

/* Writes OMNI_LEN_STATUS_CLOCK bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_clock(uint8_t data[OMNI_LEN_STATUS_CLOCK], const omni_status_clock_t *m)
{
    data[0] = OMNI_KIND_CLOCK;
    omni_put_u8(&data[1], m->state);
    omni_put_u16(&data[2], m->seq);
    omni_put_u32(&data[4], m->tick);
    return OMNI_LEN_STATUS_CLOCK;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_CLOCK or byte 0 is not OMNI_KIND_CLOCK. */
static inline int omni_unpack_status_clock(const uint8_t *data, uint8_t len, omni_status_clock_t *m)
{
    if (len != OMNI_LEN_STATUS_CLOCK || data[0] != OMNI_KIND_CLOCK) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->seq = omni_get_u16(&data[2]);
    m->tick = omni_get_u32(&data[4]);
    return 0;
}

#define OMNI_LEN_STATUS_FAULTS 8u                        /* bytes of STATUS FAULTS, byte 0 included */

/* STATUS FAULTS (OMNI_KIND_FAULTS, 8 bytes): Faults. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint16_t watchdog_trips;             /* watchdog expiries, since boot, mod 65536 */
    uint16_t underruns;                  /* ring empty before LAST, since boot, mod 65536 */
    uint16_t rx_errors;                  /* frames and rows rejected (crc, missing, bad_frame, serial, wrong_count, rejected_rows, overflow), since boot, mod 65536 */
} omni_status_faults_t;

/* Writes OMNI_LEN_STATUS_FAULTS bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_faults(uint8_t data[OMNI_LEN_STATUS_FAULTS], const omni_status_faults_t *m)
{
    data[0] = OMNI_KIND_FAULTS;
    omni_put_u8(&data[1], m->state);
    omni_put_u16(&data[2], m->watchdog_trips);
    omni_put_u16(&data[4], m->underruns);
    omni_put_u16(&data[6], m->rx_errors);
    return OMNI_LEN_STATUS_FAULTS;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_FAULTS or byte 0 is not OMNI_KIND_FAULTS. */
static inline int omni_unpack_status_faults(const uint8_t *data, uint8_t len, omni_status_faults_t *m)
{
    if (len != OMNI_LEN_STATUS_FAULTS || data[0] != OMNI_KIND_FAULTS) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->watchdog_trips = omni_get_u16(&data[2]);
    m->underruns = omni_get_u16(&data[4]);
    m->rx_errors = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_LEN_STATUS_LINK 8u                          /* bytes of STATUS LINK, byte 0 included */

/* STATUS LINK (OMNI_KIND_LINK, 8 bytes): Link errors. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint16_t bad_frames;                 /* extended, remote, wrong-DLC or unknown frames of the block, since boot, mod 65536 */
    uint16_t serial_errors;              /* serial frames rejected (COBS, length, CRC, type, wheel count), since boot, mod 65536 */
    uint16_t overwritten;                /* live rows replaced by a newer one before a firmware tick, since boot, mod 65536 */
} omni_status_link_t;

/* Writes OMNI_LEN_STATUS_LINK bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_link(uint8_t data[OMNI_LEN_STATUS_LINK], const omni_status_link_t *m)
{
    data[0] = OMNI_KIND_LINK;
    omni_put_u8(&data[1], m->state);
    omni_put_u16(&data[2], m->bad_frames);
    omni_put_u16(&data[4], m->serial_errors);
    omni_put_u16(&data[6], m->overwritten);
    return OMNI_LEN_STATUS_LINK;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_LINK or byte 0 is not OMNI_KIND_LINK. */
static inline int omni_unpack_status_link(const uint8_t *data, uint8_t len, omni_status_link_t *m)
{
    if (len != OMNI_LEN_STATUS_LINK || data[0] != OMNI_KIND_LINK) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->bad_frames = omni_get_u16(&data[2]);
    m->serial_errors = omni_get_u16(&data[4]);
    m->overwritten = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_LEN_STATUS_ROWS 8u                          /* bytes of STATUS ROWS, byte 0 included */

/* STATUS ROWS (OMNI_KIND_ROWS, 8 bytes): Rows. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint16_t applied;                    /* rows that set the target at a tick, since boot, mod 65536 */
    uint16_t stale;                      /* live rows ignored for a seq not ahead of the last applied (duplicates included), since boot, mod 65536 */
    uint16_t slot_busy;                  /* ring slots being rewritten by the receive ISR at their tick (played as holes), since boot, mod 65536 */
} omni_status_rows_t;

/* Writes OMNI_LEN_STATUS_ROWS bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_rows(uint8_t data[OMNI_LEN_STATUS_ROWS], const omni_status_rows_t *m)
{
    data[0] = OMNI_KIND_ROWS;
    omni_put_u8(&data[1], m->state);
    omni_put_u16(&data[2], m->applied);
    omni_put_u16(&data[4], m->stale);
    omni_put_u16(&data[6], m->slot_busy);
    return OMNI_LEN_STATUS_ROWS;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_ROWS or byte 0 is not OMNI_KIND_ROWS. */
static inline int omni_unpack_status_rows(const uint8_t *data, uint8_t len, omni_status_rows_t *m)
{
    if (len != OMNI_LEN_STATUS_ROWS || data[0] != OMNI_KIND_ROWS) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->applied = omni_get_u16(&data[2]);
    m->stale = omni_get_u16(&data[4]);
    m->slot_busy = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_LEN_STATUS_PIECES 8u                        /* bytes of STATUS PIECES, byte 0 included */

/* STATUS PIECES (OMNI_KIND_PIECES, 8 bytes): Segments mode: pieces. */
typedef struct {
    uint8_t state;                       /* ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED */
    uint16_t queued;                     /* segments: pieces stored in a wheel's ring, since boot, mod 65536 */
    uint16_t refused;                    /* segments: pieces refused (mode, wheel, window, shape) or broken (CAN fragments lost or out of order), since boot, mod 65536 */
    uint16_t skipped;                    /* segments: pieces never played (all their ticks had passed, or a later piece was due), since boot, mod 65536 */
} omni_status_pieces_t;

/* Writes OMNI_LEN_STATUS_PIECES bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_status_pieces(uint8_t data[OMNI_LEN_STATUS_PIECES], const omni_status_pieces_t *m)
{
    data[0] = OMNI_KIND_PIECES;
    omni_put_u8(&data[1], m->state);
    omni_put_u16(&data[2], m->queued);
    omni_put_u16(&data[4], m->refused);
    omni_put_u16(&data[6], m->skipped);
    return OMNI_LEN_STATUS_PIECES;
}

/* Returns 0, or -1 if len is not OMNI_LEN_STATUS_PIECES or byte 0 is not OMNI_KIND_PIECES. */
static inline int omni_unpack_status_pieces(const uint8_t *data, uint8_t len, omni_status_pieces_t *m)
{
    if (len != OMNI_LEN_STATUS_PIECES || data[0] != OMNI_KIND_PIECES) {
        return -1;
    }
    m->state = omni_get_u8(&data[1]);
    m->queued = omni_get_u16(&data[2]);
    m->refused = omni_get_u16(&data[4]);
    m->skipped = omni_get_u16(&data[6]);
    return 0;
}

#define OMNI_CAN_OFFSET_CONTROL 7u                       /* CONTROL, host -> firmware */
#define OMNI_CAN_DLC_CONTROL 8u                          /* the longest; each variant has its own length */
#define OMNI_CAN_ID_CONTROL(base) ((uint32_t)(base) + OMNI_CAN_OFFSET_CONTROL)

#define OMNI_LEN_CONTROL_CONFIG_A 8u                     /* bytes of CONTROL CONFIG_A, byte 0 included */

/* CONTROL CONFIG_A (OMNI_OP_CONFIG_A, 8 bytes): Handshake, first half (host's robot). */
typedef struct {
    uint8_t token;                       /* any value, the same in CONFIG_A and CONFIG_B of one handshake */
    uint8_t wheels;                      /* wheel count 1..8 */
    uint8_t mode;                        /* Mode: exactly one bit, 1 live, 2 buffered or 4 segments */
    uint32_t rate_mhz;                   /* tick rate in mHz (1 kHz = 1000000) */
} omni_control_config_a_t;

/* Writes OMNI_LEN_CONTROL_CONFIG_A bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_config_a(uint8_t data[OMNI_LEN_CONTROL_CONFIG_A], const omni_control_config_a_t *m)
{
    data[0] = OMNI_OP_CONFIG_A;
    omni_put_u8(&data[1], m->token);
    omni_put_u8(&data[2], m->wheels);
    omni_put_u8(&data[3], m->mode);
    omni_put_u32(&data[4], m->rate_mhz);
    return OMNI_LEN_CONTROL_CONFIG_A;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_CONFIG_A or byte 0 is not OMNI_OP_CONFIG_A. */
static inline int omni_unpack_control_config_a(const uint8_t *data, uint8_t len, omni_control_config_a_t *m)
{
    if (len != OMNI_LEN_CONTROL_CONFIG_A || data[0] != OMNI_OP_CONFIG_A) {
        return -1;
    }
    m->token = omni_get_u8(&data[1]);
    m->wheels = omni_get_u8(&data[2]);
    m->mode = omni_get_u8(&data[3]);
    m->rate_mhz = omni_get_u32(&data[4]);
    return 0;
}

#define OMNI_LEN_CONTROL_CONFIG_B 8u                     /* bytes of CONTROL CONFIG_B, byte 0 included */

/* CONTROL CONFIG_B (OMNI_OP_CONFIG_B, 8 bytes): Handshake, second half: the firmware checks both halves and answers ECHO_A + ECHO_B. */
typedef struct {
    uint8_t token;                       /* any value, the same in CONFIG_A and CONFIG_B of one handshake */
    uint16_t accel_step;                 /* largest output change per tick, LSB (>= 1) */
    float scale;                         /* rad/s per setpoint LSB (IEEE-754 binary32) */
} omni_control_config_b_t;

/* Writes OMNI_LEN_CONTROL_CONFIG_B bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_config_b(uint8_t data[OMNI_LEN_CONTROL_CONFIG_B], const omni_control_config_b_t *m)
{
    data[0] = OMNI_OP_CONFIG_B;
    omni_put_u8(&data[1], m->token);
    omni_put_u16(&data[2], m->accel_step);
    omni_put_f32(&data[4], m->scale);
    return OMNI_LEN_CONTROL_CONFIG_B;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_CONFIG_B or byte 0 is not OMNI_OP_CONFIG_B. */
static inline int omni_unpack_control_config_b(const uint8_t *data, uint8_t len, omni_control_config_b_t *m)
{
    if (len != OMNI_LEN_CONTROL_CONFIG_B || data[0] != OMNI_OP_CONFIG_B) {
        return -1;
    }
    m->token = omni_get_u8(&data[1]);
    m->accel_step = omni_get_u16(&data[2]);
    m->scale = omni_get_f32(&data[4]);
    return 0;
}

#define OMNI_LEN_CONTROL_PLAY 1u                         /* bytes of CONTROL PLAY, byte 0 included */

/* CONTROL PLAY (OMNI_OP_PLAY, 1 byte): Buffered: play the ring from the play index, a row per tick. No fields. */

/* Writes OMNI_LEN_CONTROL_PLAY bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_play(uint8_t data[OMNI_LEN_CONTROL_PLAY])
{
    data[0] = OMNI_OP_PLAY;
    return OMNI_LEN_CONTROL_PLAY;
}

#define OMNI_LEN_CONTROL_HOLD 1u                         /* bytes of CONTROL HOLD, byte 0 included */

/* CONTROL HOLD (OMNI_OP_HOLD, 1 byte): Buffered: stop playing and ramp to zero; the queue is kept. No fields. */

/* Writes OMNI_LEN_CONTROL_HOLD bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_hold(uint8_t data[OMNI_LEN_CONTROL_HOLD])
{
    data[0] = OMNI_OP_HOLD;
    return OMNI_LEN_CONTROL_HOLD;
}

#define OMNI_LEN_CONTROL_CLEAR 3u                        /* bytes of CONTROL CLEAR, byte 0 included */

/* CONTROL CLEAR (OMNI_OP_CLEAR, 3 bytes): Buffered: discard the queue, stop playing (ramp to zero), play index = seq. */
typedef struct {
    uint16_t seq;                        /* seq of the first row to play */
} omni_control_clear_t;

/* Writes OMNI_LEN_CONTROL_CLEAR bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_clear(uint8_t data[OMNI_LEN_CONTROL_CLEAR], const omni_control_clear_t *m)
{
    data[0] = OMNI_OP_CLEAR;
    omni_put_u16(&data[1], m->seq);
    return OMNI_LEN_CONTROL_CLEAR;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_CLEAR or byte 0 is not OMNI_OP_CLEAR. */
static inline int omni_unpack_control_clear(const uint8_t *data, uint8_t len, omni_control_clear_t *m)
{
    if (len != OMNI_LEN_CONTROL_CLEAR || data[0] != OMNI_OP_CLEAR) {
        return -1;
    }
    m->seq = omni_get_u16(&data[1]);
    return 0;
}

#define OMNI_LEN_CONTROL_SESSION 4u                      /* bytes of CONTROL SESSION, byte 0 included */

/* CONTROL SESSION (OMNI_OP_SESSION, 4 bytes): Handshake, first frame (protocol 3): then CONFIG_A and CONFIG_B with the same token. */
typedef struct {
    uint8_t token;                       /* any value, the same in CONFIG_A and CONFIG_B of one handshake */
    uint16_t session;                    /* the session id the host drew for this handshake, 1..65535 */
} omni_control_session_t;

/* Writes OMNI_LEN_CONTROL_SESSION bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_session(uint8_t data[OMNI_LEN_CONTROL_SESSION], const omni_control_session_t *m)
{
    data[0] = OMNI_OP_SESSION;
    omni_put_u8(&data[1], m->token);
    omni_put_u16(&data[2], m->session);
    return OMNI_LEN_CONTROL_SESSION;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_SESSION or byte 0 is not OMNI_OP_SESSION. */
static inline int omni_unpack_control_session(const uint8_t *data, uint8_t len, omni_control_session_t *m)
{
    if (len != OMNI_LEN_CONTROL_SESSION || data[0] != OMNI_OP_SESSION) {
        return -1;
    }
    m->token = omni_get_u8(&data[1]);
    m->session = omni_get_u16(&data[2]);
    return 0;
}

#define OMNI_LEN_CONTROL_SEGMENT_HEAD 8u                 /* bytes of CONTROL SEGMENT_HEAD, byte 0 included */

/* CONTROL SEGMENT_HEAD (OMNI_OP_SEGMENT_HEAD, 8 bytes): Segments: the first frame of a piece; SEGMENT_DATA frames with its coefficients follow. */
typedef struct {
    uint8_t tag;                         /* bits 0..2 wheel (0..7), bits 3..7 the piece's number mod 32 (its index in the wheel's run of pieces, from 0 at CLEAR) */
    uint16_t start;                      /* the piece's first tick, in the row seq space (mod 65536) */
    uint32_t head;                       /* the piece's head word: bits 0..14 length, 15..16 degree d, 17..31 shifts */
} omni_control_segment_head_t;

/* Writes OMNI_LEN_CONTROL_SEGMENT_HEAD bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_segment_head(uint8_t data[OMNI_LEN_CONTROL_SEGMENT_HEAD], const omni_control_segment_head_t *m)
{
    data[0] = OMNI_OP_SEGMENT_HEAD;
    omni_put_u8(&data[1], m->tag);
    omni_put_u16(&data[2], m->start);
    omni_put_u32(&data[4], m->head);
    return OMNI_LEN_CONTROL_SEGMENT_HEAD;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_SEGMENT_HEAD or byte 0 is not OMNI_OP_SEGMENT_HEAD. */
static inline int omni_unpack_control_segment_head(const uint8_t *data, uint8_t len, omni_control_segment_head_t *m)
{
    if (len != OMNI_LEN_CONTROL_SEGMENT_HEAD || data[0] != OMNI_OP_SEGMENT_HEAD) {
        return -1;
    }
    m->tag = omni_get_u8(&data[1]);
    m->start = omni_get_u16(&data[2]);
    m->head = omni_get_u32(&data[4]);
    return 0;
}

#define OMNI_LEN_CONTROL_SEGMENT_DATA 8u                 /* bytes of CONTROL SEGMENT_DATA, byte 0 included */

/* CONTROL SEGMENT_DATA (OMNI_OP_SEGMENT_DATA, 8 bytes): Segments: coefficient bytes of the piece of the SEGMENT_HEAD just before (1 + d) x 4 bytes, in 1, 2, 2 or 3 frames. */
typedef struct {
    uint8_t tag;                         /* bits 0..2 wheel, bits 3..4 fragment 1..3, bits 5..7 piece number mod 8 */
    uint8_t data[6];                     /* the next 6 bytes of C0..Cd (int32 LE each, in order); past Cd: 0 */
} omni_control_segment_data_t;

/* Writes OMNI_LEN_CONTROL_SEGMENT_DATA bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_segment_data(uint8_t data[OMNI_LEN_CONTROL_SEGMENT_DATA], const omni_control_segment_data_t *m)
{
    data[0] = OMNI_OP_SEGMENT_DATA;
    omni_put_u8(&data[1], m->tag);
    omni_put_u8(&data[2], m->data[0]);
    omni_put_u8(&data[3], m->data[1]);
    omni_put_u8(&data[4], m->data[2]);
    omni_put_u8(&data[5], m->data[3]);
    omni_put_u8(&data[6], m->data[4]);
    omni_put_u8(&data[7], m->data[5]);
    return OMNI_LEN_CONTROL_SEGMENT_DATA;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_SEGMENT_DATA or byte 0 is not OMNI_OP_SEGMENT_DATA. */
static inline int omni_unpack_control_segment_data(const uint8_t *data, uint8_t len, omni_control_segment_data_t *m)
{
    if (len != OMNI_LEN_CONTROL_SEGMENT_DATA || data[0] != OMNI_OP_SEGMENT_DATA) {
        return -1;
    }
    m->tag = omni_get_u8(&data[1]);
    m->data[0] = omni_get_u8(&data[2]);
    m->data[1] = omni_get_u8(&data[3]);
    m->data[2] = omni_get_u8(&data[4]);
    m->data[3] = omni_get_u8(&data[5]);
    m->data[4] = omni_get_u8(&data[6]);
    m->data[5] = omni_get_u8(&data[7]);
    return 0;
}

#define OMNI_LEN_CONTROL_SEGMENT_END 3u                  /* bytes of CONTROL SEGMENT_END, byte 0 included */

/* CONTROL SEGMENT_END (OMNI_OP_SEGMENT_END, 3 bytes): Segments: where the table ends (the rows' LAST flag); repeat it freely. */
typedef struct {
    uint16_t end;                        /* the tick after the last one of the table (mod 65536): playing stops there */
} omni_control_segment_end_t;

/* Writes OMNI_LEN_CONTROL_SEGMENT_END bytes (a CAN payload, or the payload of a serial frame). */
static inline uint8_t omni_pack_control_segment_end(uint8_t data[OMNI_LEN_CONTROL_SEGMENT_END], const omni_control_segment_end_t *m)
{
    data[0] = OMNI_OP_SEGMENT_END;
    omni_put_u16(&data[1], m->end);
    return OMNI_LEN_CONTROL_SEGMENT_END;
}

/* Returns 0, or -1 if len is not OMNI_LEN_CONTROL_SEGMENT_END or byte 0 is not OMNI_OP_SEGMENT_END. */
static inline int omni_unpack_control_segment_end(const uint8_t *data, uint8_t len, omni_control_segment_end_t *m)
{
    if (len != OMNI_LEN_CONTROL_SEGMENT_END || data[0] != OMNI_OP_SEGMENT_END) {
        return -1;
    }
    m->end = omni_get_u16(&data[1]);
    return 0;
}

/* Serial CONTROL / STATUS: seq, then the payload of one CONTROL opcode or STATUS page
 * (unpack it with omni_unpack_control_* / omni_unpack_status_*). */
typedef struct {
    uint16_t seq;
    uint8_t len;                        /* payload bytes, 1..8 */
    uint8_t data[8];                    /* data[0]: opcode or kind */
} omni_serial_mux_t;

/* serial SETPOINT (type 0x01): Setpoints of all n wheels: live, applied at the next firmware tick; with QUEUE, stored. */
typedef struct {
    uint16_t seq;
    uint8_t flags;                       /* bit0 ENABLE, bit1 LAST (final table row), bit2 STOP (safe-stop ramp tick), bit3 QUEUE (buffered row); other bits 0 */
    uint8_t n;                           /* wheel count n (1..8) */
    int16_t wheel[OMNI_MAX_WHEELS];   /* speed setpoint of each wheel (LSB = scale, rad/s); n used */
} omni_serial_setpoint_t;

/* Frame m into out: 0x00, the COBS bytes, 0x00; returns the byte count. */
static inline size_t omni_serial_pack_setpoint(uint8_t out[OMNI_SERIAL_MAX_FRAME], const omni_serial_setpoint_t *m)
{
    uint8_t data[OMNI_SERIAL_MAX_DECODED];
    size_t len;
    data[0] = OMNI_SERIAL_TYPE_SETPOINT;
    omni_put_u16(&data[1], m->seq);
    omni_put_u8(&data[3], m->flags);
    omni_put_u8(&data[4], m->n);
    data[OMNI_SERIAL_FIXED_SETPOINT - 1u] = (m->n > OMNI_MAX_WHEELS) ? (uint8_t)OMNI_MAX_WHEELS : m->n;
    for (len = 0u; len < data[OMNI_SERIAL_FIXED_SETPOINT - 1u]; ++len) {
        omni_put_i16(&data[OMNI_SERIAL_FIXED_SETPOINT + 2u * len], m->wheel[len]);
    }
    len = OMNI_SERIAL_FIXED_SETPOINT + 2u * len;
    omni_put_u16(&data[len], omni_crc16_update(OMNI_CRC16_INIT, data, len));
    out[0] = 0u;
    len = omni_cobs_encode(data, len + 2u, out + 1);
    out[len + 1u] = 0u;
    return len + 2u;
}

/* data: a decoded frame whose length omni_serial_parse has checked. */
static inline void omni_serial_unpack_setpoint(const uint8_t *data, omni_serial_setpoint_t *m)
{
    size_t i;
    m->seq = omni_get_u16(&data[1]);
    m->flags = omni_get_u8(&data[3]);
    m->n = omni_get_u8(&data[4]);
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        m->wheel[i] = (i < m->n) ? omni_get_i16(&data[OMNI_SERIAL_FIXED_SETPOINT + 2u * i]) : 0;
    }
}

/* serial STOP (type 0x03): Ramp to zero now (the buffered queue is discarded); EMERGENCY latches. */
typedef struct {
    uint16_t seq;
    uint8_t reason;                      /* 0 end of table, 1 operator abort, 2 fault, 3 emergency */
} omni_serial_stop_t;

/* Frame m into out: 0x00, the COBS bytes, 0x00; returns the byte count. */
static inline size_t omni_serial_pack_stop(uint8_t out[OMNI_SERIAL_MAX_FRAME], const omni_serial_stop_t *m)
{
    uint8_t data[OMNI_SERIAL_MAX_DECODED];
    size_t len;
    data[0] = OMNI_SERIAL_TYPE_STOP;
    omni_put_u16(&data[1], m->seq);
    omni_put_u8(&data[3], m->reason);
    len = OMNI_SERIAL_FIXED_STOP;
    omni_put_u16(&data[len], omni_crc16_update(OMNI_CRC16_INIT, data, len));
    out[0] = 0u;
    len = omni_cobs_encode(data, len + 2u, out + 1);
    out[len + 1u] = 0u;
    return len + 2u;
}

/* data: a decoded frame whose length omni_serial_parse has checked. */
static inline void omni_serial_unpack_stop(const uint8_t *data, omni_serial_stop_t *m)
{
    m->seq = omni_get_u16(&data[1]);
    m->reason = omni_get_u8(&data[3]);
}

/* Frame a serial CONTROL (type 0x05) of seq and a 1..8 byte payload made by
 * omni_pack_control_*: 0x00, the COBS bytes, 0x00.  Returns the byte count. */
static inline size_t omni_serial_pack_control(uint8_t out[OMNI_SERIAL_MAX_FRAME], uint16_t seq,
                                            const uint8_t *payload, uint8_t len)
{
    uint8_t data[OMNI_SERIAL_MAX_DECODED];
    size_t n, i;
    data[0] = OMNI_SERIAL_TYPE_CONTROL;
    omni_put_u16(&data[1], seq);
    n = (len > 8u) ? 8u : len;
    for (i = 0u; i < n; ++i) {
        data[3u + i] = payload[i];
    }
    n += 3u;
    omni_put_u16(&data[n], omni_crc16_update(OMNI_CRC16_INIT, data, n));
    out[0] = 0u;
    n = omni_cobs_encode(data, n + 2u, out + 1);
    out[n + 1u] = 0u;
    return n + 2u;
}

static inline void omni_serial_unpack_control(const uint8_t *data, size_t len, omni_serial_mux_t *m)
{
    size_t i;
    m->seq = omni_get_u16(&data[1]);
    m->len = (uint8_t)(len - 5u);
    for (i = 0u; i < 8u; ++i) {
        m->data[i] = (i < m->len) ? data[3u + i] : 0u;
    }
}

/* serial SEGMENT (type 0x06): Segments: one whole piece of one wheel (the CAN SEGMENT_HEAD + SEGMENT_DATA frames in one). */
typedef struct {
    uint16_t seq;
    uint8_t tag;                         /* bits 0..2 wheel (0..7), bits 3..7 the piece's number mod 32 (its index in the wheel's run of pieces, from 0 at CLEAR) */
    uint32_t head;                       /* the piece's head word: bits 0..14 length, 15..16 degree d, 17..31 shifts */
    uint8_t n;                           /* coefficient count n = d + 1 (1..4) */
    int32_t coeff[OMNI_SEGMENT_MAX_COEFFS];   /* the coefficients C0 .. C(n-1); n used */
} omni_serial_segment_t;

/* Frame m into out: 0x00, the COBS bytes, 0x00; returns the byte count. */
static inline size_t omni_serial_pack_segment(uint8_t out[OMNI_SERIAL_MAX_FRAME], const omni_serial_segment_t *m)
{
    uint8_t data[OMNI_SERIAL_MAX_DECODED];
    size_t len;
    data[0] = OMNI_SERIAL_TYPE_SEGMENT;
    omni_put_u16(&data[1], m->seq);
    omni_put_u8(&data[3], m->tag);
    omni_put_u32(&data[4], m->head);
    omni_put_u8(&data[8], m->n);
    data[OMNI_SERIAL_FIXED_SEGMENT - 1u] = (m->n > OMNI_SEGMENT_MAX_COEFFS) ? (uint8_t)OMNI_SEGMENT_MAX_COEFFS : m->n;
    for (len = 0u; len < data[OMNI_SERIAL_FIXED_SEGMENT - 1u]; ++len) {
        omni_put_i32(&data[OMNI_SERIAL_FIXED_SEGMENT + 4u * len], m->coeff[len]);
    }
    len = OMNI_SERIAL_FIXED_SEGMENT + 4u * len;
    omni_put_u16(&data[len], omni_crc16_update(OMNI_CRC16_INIT, data, len));
    out[0] = 0u;
    len = omni_cobs_encode(data, len + 2u, out + 1);
    out[len + 1u] = 0u;
    return len + 2u;
}

/* data: a decoded frame whose length omni_serial_parse has checked. */
static inline void omni_serial_unpack_segment(const uint8_t *data, omni_serial_segment_t *m)
{
    size_t i;
    m->seq = omni_get_u16(&data[1]);
    m->tag = omni_get_u8(&data[3]);
    m->head = omni_get_u32(&data[4]);
    m->n = omni_get_u8(&data[8]);
    for (i = 0u; i < OMNI_SEGMENT_MAX_COEFFS; ++i) {
        m->coeff[i] = (i < m->n) ? omni_get_i32(&data[OMNI_SERIAL_FIXED_SEGMENT + 4u * i]) : 0;
    }
}

/* Frame a serial STATUS (type 0x81) of seq and a 1..8 byte payload made by
 * omni_pack_status_*: 0x00, the COBS bytes, 0x00.  Returns the byte count. */
static inline size_t omni_serial_pack_status(uint8_t out[OMNI_SERIAL_MAX_FRAME], uint16_t seq,
                                            const uint8_t *payload, uint8_t len)
{
    uint8_t data[OMNI_SERIAL_MAX_DECODED];
    size_t n, i;
    data[0] = OMNI_SERIAL_TYPE_STATUS;
    omni_put_u16(&data[1], seq);
    n = (len > 8u) ? 8u : len;
    for (i = 0u; i < n; ++i) {
        data[3u + i] = payload[i];
    }
    n += 3u;
    omni_put_u16(&data[n], omni_crc16_update(OMNI_CRC16_INIT, data, n));
    out[0] = 0u;
    n = omni_cobs_encode(data, n + 2u, out + 1);
    out[n + 1u] = 0u;
    return n + 2u;
}

static inline void omni_serial_unpack_status(const uint8_t *data, size_t len, omni_serial_mux_t *m)
{
    size_t i;
    m->seq = omni_get_u16(&data[1]);
    m->len = (uint8_t)(len - 5u);
    for (i = 0u; i < 8u; ++i) {
        m->data[i] = (i < m->len) ? data[3u + i] : 0u;
    }
}

/* serial FEEDBACK (type 0x82): Measured wheel speeds. */
typedef struct {
    uint16_t seq;
    uint8_t n;                           /* wheel count n (1..8) */
    int16_t wheel[OMNI_MAX_WHEELS];   /* measured speed of each wheel (LSB = scale, rad/s); n used */
} omni_serial_feedback_t;

/* Frame m into out: 0x00, the COBS bytes, 0x00; returns the byte count. */
static inline size_t omni_serial_pack_feedback(uint8_t out[OMNI_SERIAL_MAX_FRAME], const omni_serial_feedback_t *m)
{
    uint8_t data[OMNI_SERIAL_MAX_DECODED];
    size_t len;
    data[0] = OMNI_SERIAL_TYPE_FEEDBACK;
    omni_put_u16(&data[1], m->seq);
    omni_put_u8(&data[3], m->n);
    data[OMNI_SERIAL_FIXED_FEEDBACK - 1u] = (m->n > OMNI_MAX_WHEELS) ? (uint8_t)OMNI_MAX_WHEELS : m->n;
    for (len = 0u; len < data[OMNI_SERIAL_FIXED_FEEDBACK - 1u]; ++len) {
        omni_put_i16(&data[OMNI_SERIAL_FIXED_FEEDBACK + 2u * len], m->wheel[len]);
    }
    len = OMNI_SERIAL_FIXED_FEEDBACK + 2u * len;
    omni_put_u16(&data[len], omni_crc16_update(OMNI_CRC16_INIT, data, len));
    out[0] = 0u;
    len = omni_cobs_encode(data, len + 2u, out + 1);
    out[len + 1u] = 0u;
    return len + 2u;
}

/* data: a decoded frame whose length omni_serial_parse has checked. */
static inline void omni_serial_unpack_feedback(const uint8_t *data, omni_serial_feedback_t *m)
{
    size_t i;
    m->seq = omni_get_u16(&data[1]);
    m->n = omni_get_u8(&data[3]);
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        m->wheel[i] = (i < m->n) ? omni_get_i16(&data[OMNI_SERIAL_FIXED_FEEDBACK + 2u * i]) : 0;
    }
}

typedef struct {
    uint8_t type; /* OMNI_SERIAL_TYPE_* */
    union {
        omni_serial_setpoint_t setpoint;
        omni_serial_stop_t stop;
        omni_serial_mux_t control;
        omni_serial_segment_t segment;
        omni_serial_mux_t status;
        omni_serial_feedback_t feedback;
    } u;
} omni_serial_msg_t;

/* Check a decoded frame (length, then CRC-16, then type) and unpack it into *msg.
 * Returns OMNI_SERIAL_OK or the OMNI_SERIAL_ERR_* kind. */
static inline int omni_serial_parse(const uint8_t *frame, size_t len, omni_serial_msg_t *msg)
{
    size_t expected = 0u;
    int known = 1;
    if (len < 5u) {
        return OMNI_SERIAL_ERR_TRUNCATED;
    }
    switch (frame[0]) {
    case OMNI_SERIAL_TYPE_SETPOINT:
        if (len < OMNI_SERIAL_SIZE_SETPOINT(0u)) {
            return OMNI_SERIAL_ERR_TRUNCATED;
        }
        if (frame[OMNI_SERIAL_FIXED_SETPOINT - 1u] > OMNI_MAX_WHEELS) {
            return OMNI_SERIAL_ERR_OVERSIZE;
        }
        expected = OMNI_SERIAL_SIZE_SETPOINT(frame[OMNI_SERIAL_FIXED_SETPOINT - 1u]);
        break;
    case OMNI_SERIAL_TYPE_STOP:
        expected = OMNI_SERIAL_SIZE_STOP;
        break;
    case OMNI_SERIAL_TYPE_CONTROL:
        if (len < OMNI_SERIAL_FIXED_CONTROL + 1u + 2u) {
            return OMNI_SERIAL_ERR_TRUNCATED;
        }
        switch (frame[OMNI_SERIAL_FIXED_CONTROL]) {
        case OMNI_OP_CONFIG_A:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_CONFIG_A + 2u;
            break;
        case OMNI_OP_CONFIG_B:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_CONFIG_B + 2u;
            break;
        case OMNI_OP_PLAY:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_PLAY + 2u;
            break;
        case OMNI_OP_HOLD:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_HOLD + 2u;
            break;
        case OMNI_OP_CLEAR:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_CLEAR + 2u;
            break;
        case OMNI_OP_SESSION:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_SESSION + 2u;
            break;
        case OMNI_OP_SEGMENT_HEAD:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_SEGMENT_HEAD + 2u;
            break;
        case OMNI_OP_SEGMENT_DATA:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_SEGMENT_DATA + 2u;
            break;
        case OMNI_OP_SEGMENT_END:
            expected = OMNI_SERIAL_FIXED_CONTROL + OMNI_LEN_CONTROL_SEGMENT_END + 2u;
            break;
        default: /* unknown: checked after the CRC, as the type */
            if (len > 13u) {
                return OMNI_SERIAL_ERR_OVERSIZE;
            }
            expected = len;
            break;
        }
        break;
    case OMNI_SERIAL_TYPE_SEGMENT:
        if (len < OMNI_SERIAL_SIZE_SEGMENT(0u)) {
            return OMNI_SERIAL_ERR_TRUNCATED;
        }
        if (frame[OMNI_SERIAL_FIXED_SEGMENT - 1u] > OMNI_SEGMENT_MAX_COEFFS) {
            return OMNI_SERIAL_ERR_OVERSIZE;
        }
        expected = OMNI_SERIAL_SIZE_SEGMENT(frame[OMNI_SERIAL_FIXED_SEGMENT - 1u]);
        break;
    case OMNI_SERIAL_TYPE_STATUS:
        if (len < OMNI_SERIAL_FIXED_STATUS + 1u + 2u) {
            return OMNI_SERIAL_ERR_TRUNCATED;
        }
        switch (frame[OMNI_SERIAL_FIXED_STATUS]) {
        case OMNI_KIND_STATE:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_STATE + 2u;
            break;
        case OMNI_KIND_BUFFER:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_BUFFER + 2u;
            break;
        case OMNI_KIND_ECHO_A:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_ECHO_A + 2u;
            break;
        case OMNI_KIND_ECHO_B:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_ECHO_B + 2u;
            break;
        case OMNI_KIND_COUNTERS:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_COUNTERS + 2u;
            break;
        case OMNI_KIND_CLOCK:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_CLOCK + 2u;
            break;
        case OMNI_KIND_FAULTS:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_FAULTS + 2u;
            break;
        case OMNI_KIND_LINK:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_LINK + 2u;
            break;
        case OMNI_KIND_ROWS:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_ROWS + 2u;
            break;
        case OMNI_KIND_PIECES:
            expected = OMNI_SERIAL_FIXED_STATUS + OMNI_LEN_STATUS_PIECES + 2u;
            break;
        default: /* unknown: checked after the CRC, as the type */
            if (len > 13u) {
                return OMNI_SERIAL_ERR_OVERSIZE;
            }
            expected = len;
            break;
        }
        break;
    case OMNI_SERIAL_TYPE_FEEDBACK:
        if (len < OMNI_SERIAL_SIZE_FEEDBACK(0u)) {
            return OMNI_SERIAL_ERR_TRUNCATED;
        }
        if (frame[OMNI_SERIAL_FIXED_FEEDBACK - 1u] > OMNI_MAX_WHEELS) {
            return OMNI_SERIAL_ERR_OVERSIZE;
        }
        expected = OMNI_SERIAL_SIZE_FEEDBACK(frame[OMNI_SERIAL_FIXED_FEEDBACK - 1u]);
        break;
    default:
        known = 0;
        break;
    }
    if (known && len != expected) {
        return (len < expected) ? OMNI_SERIAL_ERR_TRUNCATED : OMNI_SERIAL_ERR_OVERSIZE;
    }
    if (omni_crc16_update(OMNI_CRC16_INIT, frame, len - 2u) != omni_get_u16(&frame[len - 2u])) {
        return OMNI_SERIAL_ERR_CRC;
    }
    msg->type = frame[0];
    switch (frame[0]) {
    case OMNI_SERIAL_TYPE_SETPOINT:
        omni_serial_unpack_setpoint(frame, &msg->u.setpoint);
        return OMNI_SERIAL_OK;
    case OMNI_SERIAL_TYPE_STOP:
        omni_serial_unpack_stop(frame, &msg->u.stop);
        return OMNI_SERIAL_OK;
    case OMNI_SERIAL_TYPE_CONTROL:
        if (!(frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_CONFIG_A ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_CONFIG_B ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_PLAY ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_HOLD ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_CLEAR ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_SESSION ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_SEGMENT_HEAD ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_SEGMENT_DATA ||
              frame[OMNI_SERIAL_FIXED_CONTROL] == OMNI_OP_SEGMENT_END)) {
            return OMNI_SERIAL_ERR_UNKNOWN_TYPE;
        }
        omni_serial_unpack_control(frame, len, &msg->u.control);
        return OMNI_SERIAL_OK;
    case OMNI_SERIAL_TYPE_SEGMENT:
        omni_serial_unpack_segment(frame, &msg->u.segment);
        return OMNI_SERIAL_OK;
    case OMNI_SERIAL_TYPE_STATUS:
        if (!(frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_STATE ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_BUFFER ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_ECHO_A ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_ECHO_B ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_COUNTERS ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_CLOCK ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_FAULTS ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_LINK ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_ROWS ||
              frame[OMNI_SERIAL_FIXED_STATUS] == OMNI_KIND_PIECES)) {
            return OMNI_SERIAL_ERR_UNKNOWN_TYPE;
        }
        omni_serial_unpack_status(frame, len, &msg->u.status);
        return OMNI_SERIAL_OK;
    case OMNI_SERIAL_TYPE_FEEDBACK:
        omni_serial_unpack_feedback(frame, &msg->u.feedback);
        return OMNI_SERIAL_OK;
    default:
        return OMNI_SERIAL_ERR_UNKNOWN_TYPE;
    }
}


/* ---- CAN latch: setpoints applied on a valid SYNC (frame level, v1 live ticks only;
 * the complete receiver state machine is omni_receiver.h) ------------------ */

typedef struct {
    uint32_t crc;              /* SYNC whose CRC-8 does not match the latched payload */
    uint32_t missing_setpoint; /* SYNC before every setpoint frame of its tick arrived */
    uint32_t bad_length;       /* a frame of the id block with the wrong DLC */
    uint32_t unknown_id;       /* an id of the block no message uses (none since v2) */
    uint32_t seq_gap;          /* applied seq != previous + 1 (the tick is still applied) */
} omni_latch_errors_t;

typedef struct {
    uint16_t seq;
    uint8_t flags;
    int16_t wheel[OMNI_MAX_WHEELS]; /* raw setpoints as received (n_wheels used) */
} omni_applied_t;

typedef struct {
    uint32_t base_id;
    uint8_t n_wheels;
    uint8_t banks;                  /* setpoint frames per tick: 1 or 2 */
    uint8_t latched[2][8];
    uint8_t received;               /* bit b: setpoint frame b arrived since the last SYNC */
    uint8_t have_last;
    uint16_t last_seq;
    uint8_t stopped;                /* a STOP arrived; cleared by a valid SYNC with ENABLE */
    uint8_t stop_reason;
    int16_t output[OMNI_MAX_WHEELS]; /* what the motors should get now */
    uint32_t applied_count;
    uint32_t stop_count;
    omni_latch_errors_t errors;
} omni_can_latch_t;

enum { OMNI_LATCH_NONE = 0, OMNI_LATCH_APPLIED = 1, OMNI_LATCH_STOP = 2 };

/* n_wheels: 1..OMNI_MAX_WHEELS (clamped). */
static inline void omni_can_latch_init(omni_can_latch_t *latch, uint32_t base_id, uint8_t n_wheels)
{
    size_t i;
    uint8_t *raw = (uint8_t *)latch;
    for (i = 0; i < sizeof *latch; ++i) {
        raw[i] = 0u;
    }
    if (n_wheels < 1u) {
        n_wheels = 1u;
    }
    if (n_wheels > OMNI_MAX_WHEELS) {
        n_wheels = OMNI_MAX_WHEELS;
    }
    latch->base_id = base_id;
    latch->n_wheels = n_wheels;
    latch->banks = (uint8_t)((n_wheels + OMNI_WHEELS_PER_CAN_FRAME - 1u) / OMNI_WHEELS_PER_CAN_FRAME);
}

static inline void omni_can_latch_zero(omni_can_latch_t *latch)
{
    uint8_t i;
    for (i = 0; i < OMNI_MAX_WHEELS; ++i) {
        latch->output[i] = 0;
    }
}

static inline int omni_can_latch_sync(omni_can_latch_t *latch, const uint8_t *data, uint8_t dlc,
                                      omni_applied_t *out)
{
    uint8_t complete = (uint8_t)(latch->received == (uint8_t)((1u << latch->banks) - 1u));
    uint8_t crc = OMNI_CRC8_INIT;
    uint8_t b, i;
    latch->received = 0u;
    if (dlc != OMNI_CAN_DLC_SYNC) {
        latch->errors.bad_length++;
        return OMNI_LATCH_NONE;
    }
    if (!complete) {
        latch->errors.missing_setpoint++;
        return OMNI_LATCH_NONE;
    }
    for (b = 0; b < latch->banks; ++b) {
        crc = omni_crc8_update(crc, latch->latched[b], 8u);
    }
    if (omni_crc8_update(crc, data, 3u) != data[3]) {
        latch->errors.crc++;
        return OMNI_LATCH_NONE;
    }
    out->seq = omni_get_u16(data);
    out->flags = data[2];
    if (latch->have_last && !latch->stopped && out->seq != (uint16_t)(latch->last_seq + 1u)) {
        latch->errors.seq_gap++;
    }
    for (i = 0; i < OMNI_MAX_WHEELS; ++i) {
        out->wheel[i] = (i < latch->n_wheels) ? omni_get_i16(&latch->latched[i / 4u][2u * (i % 4u)]) : 0;
    }
    if (out->flags & OMNI_FLAG_ENABLE) {
        latch->stopped = 0u;
    }
    latch->have_last = 1u;
    latch->last_seq = out->seq;
    latch->applied_count++;
    for (i = 0; i < OMNI_MAX_WHEELS; ++i) {
        latch->output[i] = (latch->stopped || !(out->flags & OMNI_FLAG_ENABLE)) ? 0 : out->wheel[i];
    }
    return OMNI_LATCH_APPLIED;
}

/* Feed one received CAN frame.  Returns OMNI_LATCH_APPLIED (and fills *out) on a
 * valid SYNC, OMNI_LATCH_STOP on any STOP frame (motors zeroed; an unknown reason or
 * a wrong DLC still stops, reason = EMERGENCY when absent), else OMNI_LATCH_NONE.
 * Frames outside the id block are ignored.  After APPLIED, drive latch->output. */
static inline int omni_can_latch_feed(omni_can_latch_t *latch, uint32_t id, const uint8_t *data,
                                      uint8_t dlc, omni_applied_t *out)
{
    uint32_t offset = id - latch->base_id;
    if (id < latch->base_id || offset >= OMNI_CAN_ID_BLOCK) {
        return OMNI_LATCH_NONE;
    }
    switch (offset) {
    case OMNI_CAN_OFFSET_SETPOINT_0_3:
    case OMNI_CAN_OFFSET_SETPOINT_4_7:
        if (dlc != OMNI_CAN_DLC_SETPOINT_0_3) {
            latch->errors.bad_length++;
        } else if (offset < latch->banks) {
            uint8_t i;
            for (i = 0; i < 8u; ++i) {
                latch->latched[offset][i] = data[i];
            }
            latch->received = (uint8_t)(latch->received | (1u << offset));
        }
        return OMNI_LATCH_NONE;
    case OMNI_CAN_OFFSET_SYNC:
        return omni_can_latch_sync(latch, data, dlc, out);
    case OMNI_CAN_OFFSET_STOP:
        if (dlc != OMNI_CAN_DLC_STOP) {
            latch->errors.bad_length++;
        }
        latch->stop_reason = dlc ? data[0] : (uint8_t)OMNI_STOP_EMERGENCY;
        latch->stopped = 1u;
        latch->stop_count++;
        omni_can_latch_zero(latch);
        return OMNI_LATCH_STOP;
    case OMNI_CAN_OFFSET_FEEDBACK_0_3:
    case OMNI_CAN_OFFSET_FEEDBACK_4_7:
    case OMNI_CAN_OFFSET_STATUS:
        return OMNI_LATCH_NONE; /* firmware-to-host traffic */
    case OMNI_CAN_OFFSET_CONTROL:
        return OMNI_LATCH_NONE; /* handshake and buffered control: omni_receiver.h handles them */
    default:
        latch->errors.unknown_id++;
        return OMNI_LATCH_NONE;
    }
}

/* ---- Serial stream decoder ----------------------------------------------- */

typedef struct {
    uint32_t cobs;         /* a COBS code byte runs past the end of the frame */
    uint32_t truncated;    /* shorter than its type and wheel count require */
    uint32_t oversize;     /* longer than required, or no 0x00 within OMNI_SERIAL_MAX_ENCODED */
    uint32_t crc;          /* CRC-16 mismatch */
    uint32_t unknown_type; /* valid CRC, type not defined */
} omni_serial_errors_t;

typedef struct {
    uint8_t buf[OMNI_SERIAL_MAX_ENCODED];
    size_t len;
    uint8_t discarding;    /* an over-long run is dropped up to the next 0x00 */
    uint32_t frames;       /* valid frames delivered */
    omni_serial_errors_t errors;
} omni_serial_decoder_t;

static inline void omni_serial_decoder_init(omni_serial_decoder_t *dec)
{
    size_t i;
    uint8_t *raw = (uint8_t *)dec;
    for (i = 0; i < sizeof *dec; ++i) {
        raw[i] = 0u;
    }
}

static inline void omni_serial_count(omni_serial_decoder_t *dec, int status)
{
    switch (status) {
    case OMNI_SERIAL_ERR_COBS: dec->errors.cobs++; break;
    case OMNI_SERIAL_ERR_TRUNCATED: dec->errors.truncated++; break;
    case OMNI_SERIAL_ERR_OVERSIZE: dec->errors.oversize++; break;
    case OMNI_SERIAL_ERR_CRC: dec->errors.crc++; break;
    case OMNI_SERIAL_ERR_UNKNOWN_TYPE: dec->errors.unknown_type++; break;
    default: break;
    }
}

/* Feed one received byte.  Returns 1 when it completed a valid frame (in *msg),
 * else 0; bad frames are counted in dec->errors and skipped up to the next 0x00. */
static inline int omni_serial_feed(omni_serial_decoder_t *dec, uint8_t byte, omni_serial_msg_t *msg)
{
    uint8_t frame[OMNI_SERIAL_MAX_ENCODED];
    long n;
    int status;
    if (byte != 0u) {
        if (dec->discarding) {
            return 0;
        }
        if (dec->len == OMNI_SERIAL_MAX_ENCODED) {
            dec->errors.oversize++;
            dec->discarding = 1u;
            dec->len = 0u;
            return 0;
        }
        dec->buf[dec->len++] = byte;
        return 0;
    }
    if (dec->discarding || dec->len == 0u) { /* end of a dropped run, or idle fill */
        dec->discarding = 0u;
        dec->len = 0u;
        return 0;
    }
    n = omni_cobs_decode(dec->buf, dec->len, frame, sizeof frame);
    dec->len = 0u;
    status = (n < 0) ? OMNI_SERIAL_ERR_COBS : omni_serial_parse(frame, (size_t)n, msg);
    if (status != OMNI_SERIAL_OK) {
        omni_serial_count(dec, status);
        return 0;
    }
    dec->frames++;
    return 1;
}

#ifdef __cplusplus
}
#endif

#endif /* OMNI_PROTOCOL_H */
