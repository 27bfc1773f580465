/* Cross-language test driver for firmware_protocol/c/omni_protocol.h.
 *
 *   omni_cross can N_WHEELS BASE_ID < frames.txt   lines "ID_HEX DATA_HEX|-": prints each frame
 *                                                   decoded, what the latch did, then counters
 *   omni_cross serial < stream.bin                  prints each accepted frame, then counters
 *   omni_cross crc < bytes.bin                      prints CRC-8 and CRC-16 of the input
 *   omni_cross pack < messages.txt                  packs firmware-side messages, prints hex
 *   omni_cross watchdog LAST_MS NOW_MS              prints 1 if the watchdog has expired, else 0
 *
 * tests/test_protocol_c.py compiles it with gcc -std=c99 -Wall -Wextra -Werror and
 * compares its output with Python's decoding of the same input.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "omni_protocol.h"

static void print_wheels(const int16_t *wheel, unsigned n)
{
    unsigned i;
    for (i = 0; i < n; ++i) {
        printf(" %d", (int)wheel[i]);
    }
}

static int print_bank(const char *name, unsigned first, const int16_t *wheel)
{
    printf("FRAME %s %u", name, first);
    print_wheels(wheel, 4u);
    printf("\n");
    return 0;
}

static void print_hex(const uint8_t *data, size_t len)
{
    size_t i;
    for (i = 0; i < len; ++i) {
        printf("%02x", data[i]);
    }
    printf("\n");
}

/* The length a STATUS page / CONTROL opcode must have, 0 if its kind / opcode is unknown. */
static uint8_t mux_length(uint32_t offset, const uint8_t *data, uint8_t dlc)
{
    if (dlc == 0u) {
        return 0u;
    }
    if (offset == OMNI_CAN_OFFSET_STATUS) {
        switch (data[0]) {
        case OMNI_KIND_STATE: return OMNI_LEN_STATUS_STATE;
        case OMNI_KIND_BUFFER: return OMNI_LEN_STATUS_BUFFER;
        case OMNI_KIND_ECHO_A: return OMNI_LEN_STATUS_ECHO_A;
        case OMNI_KIND_ECHO_B: return OMNI_LEN_STATUS_ECHO_B;
        case OMNI_KIND_COUNTERS: return OMNI_LEN_STATUS_COUNTERS;
        case OMNI_KIND_CLOCK: return OMNI_LEN_STATUS_CLOCK;
        case OMNI_KIND_FAULTS: return OMNI_LEN_STATUS_FAULTS;
        case OMNI_KIND_LINK: return OMNI_LEN_STATUS_LINK;
        case OMNI_KIND_ROWS: return OMNI_LEN_STATUS_ROWS;
        case OMNI_KIND_PIECES: return OMNI_LEN_STATUS_PIECES;
        default: return 0u;
        }
    }
    switch (data[0]) {
    case OMNI_OP_CONFIG_A: return OMNI_LEN_CONTROL_CONFIG_A;
    case OMNI_OP_CONFIG_B: return OMNI_LEN_CONTROL_CONFIG_B;
    case OMNI_OP_PLAY: return OMNI_LEN_CONTROL_PLAY;
    case OMNI_OP_HOLD: return OMNI_LEN_CONTROL_HOLD;
    case OMNI_OP_CLEAR: return OMNI_LEN_CONTROL_CLEAR;
    case OMNI_OP_SESSION: return OMNI_LEN_CONTROL_SESSION;
    case OMNI_OP_SEGMENT_HEAD: return OMNI_LEN_CONTROL_SEGMENT_HEAD;
    case OMNI_OP_SEGMENT_DATA: return OMNI_LEN_CONTROL_SEGMENT_DATA;
    case OMNI_OP_SEGMENT_END: return OMNI_LEN_CONTROL_SEGMENT_END;
    default: return 0u;
    }
}

static void print_frame(uint32_t offset, const uint8_t *data, uint8_t dlc)
{
    omni_can_setpoint_0_3_t sp0;
    omni_can_setpoint_4_7_t sp4;
    omni_can_feedback_0_3_t fb0;
    omni_can_feedback_4_7_t fb4;
    omni_can_sync_t sync;
    omni_can_stop_t stop;
    int bad = -1;
    switch (offset) {
    case OMNI_CAN_OFFSET_SETPOINT_0_3:
        bad = omni_can_unpack_setpoint_0_3(data, dlc, &sp0);
        bad = bad ? bad : print_bank("SETPOINT", 0u, sp0.wheel);
        break;
    case OMNI_CAN_OFFSET_SETPOINT_4_7:
        bad = omni_can_unpack_setpoint_4_7(data, dlc, &sp4);
        bad = bad ? bad : print_bank("SETPOINT", 4u, sp4.wheel);
        break;
    case OMNI_CAN_OFFSET_FEEDBACK_0_3:
        bad = omni_can_unpack_feedback_0_3(data, dlc, &fb0);
        bad = bad ? bad : print_bank("FEEDBACK", 0u, fb0.wheel);
        break;
    case OMNI_CAN_OFFSET_FEEDBACK_4_7:
        bad = omni_can_unpack_feedback_4_7(data, dlc, &fb4);
        bad = bad ? bad : print_bank("FEEDBACK", 4u, fb4.wheel);
        break;
    case OMNI_CAN_OFFSET_SYNC:
        bad = omni_can_unpack_sync(data, dlc, &sync);
        if (!bad) {
            printf("FRAME SYNC %u %u %u\n", sync.seq, sync.flags, sync.crc8);
        }
        break;
    case OMNI_CAN_OFFSET_STOP:
        bad = omni_can_unpack_stop(data, dlc, &stop);
        if (!bad) {
            printf("FRAME STOP %u\n", stop.reason);
        }
        break;
    case OMNI_CAN_OFFSET_STATUS:
    case OMNI_CAN_OFFSET_CONTROL:
        bad = mux_length(offset, data, dlc) == dlc ? 0 : -1;
        if (!bad) {
            printf("FRAME %s ", offset == OMNI_CAN_OFFSET_STATUS ? "STATUS" : "CONTROL");
            print_hex(data, dlc);
        }
        break;
    default:
        break;
    }
    if (bad) {
        printf("FRAME ERROR\n");
    }
}

static int parse_hex(const char *text, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (strcmp(text, "-") == 0) {
        return 0;
    }
    while (text[0] && text[1] && n < cap) {
        char pair[3] = {text[0], text[1], 0};
        out[n++] = (uint8_t)strtoul(pair, NULL, 16);
        text += 2;
    }
    return (int)n;
}

static int run_can(unsigned n_wheels, uint32_t base_id)
{
    omni_can_latch_t latch;
    omni_applied_t applied;
    char id_text[32], data_text[64];
    omni_can_latch_init(&latch, base_id, (uint8_t)n_wheels);
    while (scanf("%31s %63s", id_text, data_text) == 2) {
        uint8_t data[8] = {0};
        uint32_t id = (uint32_t)strtoul(id_text, NULL, 16);
        uint8_t dlc = (uint8_t)parse_hex(data_text, data, sizeof data);
        int result;
        if (id >= base_id && id - base_id < OMNI_CAN_ID_BLOCK) {
            print_frame(id - base_id, data, dlc);
        } else {
            printf("FRAME ERROR\n");
        }
        result = omni_can_latch_feed(&latch, id, data, dlc, &applied);
        if (result == OMNI_LATCH_APPLIED) {
            printf("APPLIED %u %u", applied.seq, applied.flags);
            print_wheels(applied.wheel, n_wheels);
            printf(" OUT");
            print_wheels(latch.output, n_wheels);
            printf("\n");
        } else if (result == OMNI_LATCH_STOP) {
            printf("STOPPED %u\n", latch.stop_reason);
        }
    }
    printf("LATCH crc=%lu missing_setpoint=%lu bad_length=%lu unknown_id=%lu seq_gap=%lu applied=%lu stops=%lu\n",
           (unsigned long)latch.errors.crc, (unsigned long)latch.errors.missing_setpoint,
           (unsigned long)latch.errors.bad_length, (unsigned long)latch.errors.unknown_id,
           (unsigned long)latch.errors.seq_gap, (unsigned long)latch.applied_count,
           (unsigned long)latch.stop_count);
    return 0;
}

static void print_serial(const omni_serial_msg_t *msg)
{
    const omni_serial_setpoint_t *sp = &msg->u.setpoint;
    const omni_serial_feedback_t *fb = &msg->u.feedback;
    switch (msg->type) {
    case OMNI_SERIAL_TYPE_SETPOINT:
        printf("SETPOINT %u %u %u", sp->seq, sp->flags, sp->n);
        print_wheels(sp->wheel, sp->n);
        break;
    case OMNI_SERIAL_TYPE_STOP:
        printf("STOP %u %u", msg->u.stop.seq, msg->u.stop.reason);
        break;
    case OMNI_SERIAL_TYPE_FEEDBACK:
        printf("FEEDBACK %u %u", fb->seq, fb->n);
        print_wheels(fb->wheel, fb->n);
        break;
    case OMNI_SERIAL_TYPE_STATUS:
    case OMNI_SERIAL_TYPE_CONTROL:
        printf("%s %u ", msg->type == OMNI_SERIAL_TYPE_STATUS ? "STATUS" : "CONTROL", msg->u.status.seq);
        print_hex(msg->u.status.data, msg->u.status.len);
        return;
    default:
        printf("UNEXPECTED %u", msg->type);
        break;
    }
    printf("\n");
}

static int run_serial(void)
{
    omni_serial_decoder_t dec;
    omni_serial_msg_t msg;
    int c;
    omni_serial_decoder_init(&dec);
    while ((c = getchar()) != EOF) {
        if (omni_serial_feed(&dec, (uint8_t)c, &msg)) {
            print_serial(&msg);
        }
    }
    printf("ERRORS cobs=%lu truncated=%lu oversize=%lu crc=%lu unknown_type=%lu frames=%lu\n",
           (unsigned long)dec.errors.cobs, (unsigned long)dec.errors.truncated,
           (unsigned long)dec.errors.oversize, (unsigned long)dec.errors.crc,
           (unsigned long)dec.errors.unknown_type, (unsigned long)dec.frames);
    return 0;
}

static int run_crc(void)
{
    uint8_t crc8 = OMNI_CRC8_INIT;
    uint16_t crc16 = OMNI_CRC16_INIT;
    int c;
    while ((c = getchar()) != EOF) {
        uint8_t byte = (uint8_t)c;
        crc8 = omni_crc8_update(crc8, &byte, 1u);
        crc16 = omni_crc16_update(crc16, &byte, 1u);
    }
    printf("%02X %04X\n", crc8, crc16);
    return 0;
}

/* "STATE state status errors boot_id session seq" -> the serial STATUS frame (header seq = seq) hex,
 * then the CAN page hex; "ECHO version wheels modes rate_mhz result accel scale_bits" -> ECHO_A and ECHO_B
 * page hex; "FEEDBACK w0 w1 w2 w3" -> CAN FEEDBACK_0_3 data hex. */
static int run_pack(void)
{
    char kind[16];
    while (scanf("%15s", kind) == 1) {
        unsigned long v[8];
        unsigned i;
        uint8_t out[OMNI_SERIAL_MAX_FRAME], data[8];
        int w[OMNI_MAX_WHEELS];
        if (strcmp(kind, "STATE") == 0) {
            omni_status_state_t st;
            uint8_t len;
            if (scanf("%lu %lu %lu %lu %lu %lu", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5]) != 6) {
                return 1;
            }
            st.state = (uint8_t)v[0]; st.status = (uint8_t)v[1]; st.errors = (uint8_t)v[2];
            st.boot_id = (uint16_t)v[3]; st.session = (uint16_t)v[4];
            len = omni_pack_status_state(data, &st);
            print_hex(out, omni_serial_pack_status(out, (uint16_t)v[5], data, len));
            print_hex(data, len);
        } else if (strcmp(kind, "ECHO") == 0) {
            omni_status_echo_a_t a;
            omni_status_echo_b_t b;
            uint32_t bits;
            if (scanf("%lu %lu %lu %lu %lu %lu %lu", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &v[6]) != 7) {
                return 1;
            }
            a.version = (uint8_t)v[0]; a.wheels = (uint8_t)v[1]; a.modes = (uint8_t)v[2];
            a.rate_mhz = (uint32_t)v[3];
            b.result = (uint8_t)v[4]; b.accel_step = (uint16_t)v[5];
            bits = (uint32_t)v[6];
            memcpy(&b.scale, &bits, sizeof bits);
            print_hex(data, omni_pack_status_echo_a(data, &a));
            print_hex(data, omni_pack_status_echo_b(data, &b));
        } else if (strcmp(kind, "FEEDBACK") == 0) {
            omni_can_feedback_0_3_t fb;
            for (i = 0; i < 4u; ++i) {
                if (scanf("%d", &w[i]) != 1) {
                    return 1;
                }
                fb.wheel[i] = (int16_t)w[i];
            }
            omni_can_pack_feedback_0_3(data, &fb);
            print_hex(data, OMNI_CAN_DLC_FEEDBACK_0_3);
        } else {
            return 1;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 4 && strcmp(argv[1], "can") == 0) {
        return run_can((unsigned)strtoul(argv[2], NULL, 10), (uint32_t)strtoul(argv[3], NULL, 0));
    }
    if (argc == 2 && strcmp(argv[1], "serial") == 0) {
        return run_serial();
    }
    if (argc == 2 && strcmp(argv[1], "crc") == 0) {
        return run_crc();
    }
    if (argc == 2 && strcmp(argv[1], "pack") == 0) {
        return run_pack();
    }
    if (argc == 4 && strcmp(argv[1], "watchdog") == 0) {
        printf("%d\n", omni_watchdog_expired((uint32_t)strtoul(argv[2], NULL, 0),
                                             (uint32_t)strtoul(argv[3], NULL, 0)));
        return 0;
    }
    fprintf(stderr, "usage: omni_cross can N BASE | serial | crc | pack | watchdog LAST NOW\n");
    return 2;
}
