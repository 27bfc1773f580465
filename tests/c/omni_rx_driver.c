/* Event-script driver of omni_receiver.h for tests/test_receiver_cross.py.
 *
 * usage: omni_rx_driver WHEELS BASE_ID ACCEL_STEP RATE_MHZ SCALE_BITS MODES BOOT_ID < script
 * script lines:  can ID EXT RTR DLC HEX   (HEX "-" when empty; DLC is the code as received)
 *                serial HEX               (raw UART bytes)
 *                err BITS                 (omni_rx_report_errors)
 *                boot ID                  (a restart: omni_rx_init again, with boot id ID)
 *                tick
 * After each tick: "T ticks state seq mode status playing play level session | w... | counters...",
 * then one "TXC id hex" per CAN STATUS frame due and one "TXS hex" per serial STATUS frame due.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define OMNI_RECEIVER_IMPLEMENTATION /* this file holds the one definition of the receiver */
#include "omni_receiver.h"

static omni_rx_t rx;

static size_t parse_hex(const char *text, uint8_t *out, size_t cap)
{
    size_t n = 0u;
    if (strcmp(text, "-") == 0) {
        return 0u;
    }
    while (text[0] && text[1] && n < cap) {
        char pair[3];
        pair[0] = text[0];
        pair[1] = text[1];
        pair[2] = 0;
        out[n++] = (uint8_t)strtoul(pair, NULL, 16);
        text += 2;
    }
    return n;
}

static void print_hex(const uint8_t *data, size_t len)
{
    size_t i;
    for (i = 0u; i < len; ++i) {
        printf("%02x", data[i]);
    }
    printf("\n");
}

static void trace(void)
{
    omni_rx_output_t o;
    const uint32_t *c;
    size_t i, n;
    uint32_t id;
    uint8_t dlc, data[8], frame[OMNI_SERIAL_MAX_FRAME];
    omni_rx_snapshot(&rx, &o);
    printf("T %lu %s %u %u %u %u %u %u %u |", (unsigned long)o.ticks, omni_rx_state_name(o.state), o.seq,
           o.mode, o.status, o.playing, o.play, o.level, o.session);
    for (i = 0u; i < rx.cfg.wheels; ++i) {
        printf(" %d", o.wheel_lsb[i]);
    }
    printf(" |");
    c = (const uint32_t *)&o.counters;
    n = sizeof o.counters / sizeof(uint32_t);
    for (i = 0u; i < n; ++i) {
        printf(" %lu", (unsigned long)c[i]);
    }
    printf("\n");
    while (omni_rx_poll_can_tx(&rx, &id, &dlc, data)) {
        printf("TXC %lx ", (unsigned long)id);
        print_hex(data, dlc);
    }
    while ((n = omni_rx_poll_serial_tx(&rx, frame, sizeof frame)) != 0u) {
        printf("TXS ");
        print_hex(frame, n);
    }
}

int main(int argc, char **argv)
{
    omni_rx_config_t cfg;
    uint32_t bits;
    char line[2048], hex[1100];
    uint8_t data[520];
    if (argc != 8) {
        fprintf(stderr, "usage: omni_rx_driver WHEELS BASE_ID ACCEL_STEP RATE_MHZ SCALE_BITS MODES BOOT_ID\n");
        return 2;
    }
    cfg.wheels = (uint8_t)strtoul(argv[1], NULL, 0);
    cfg.base_id = (uint16_t)strtoul(argv[2], NULL, 0);
    cfg.accel_step_lsb = (uint16_t)strtoul(argv[3], NULL, 0);
    cfg.rate_mhz = (uint32_t)strtoul(argv[4], NULL, 0);
    bits = (uint32_t)strtoul(argv[5], NULL, 0);
    memcpy(&cfg.scale_radps_per_lsb, &bits, sizeof bits);
    cfg.modes = (uint8_t)strtoul(argv[6], NULL, 0);
    cfg.boot_id = (uint16_t)strtoul(argv[7], NULL, 0);
    omni_rx_init(&rx, &cfg);
    while (fgets(line, sizeof line, stdin) != NULL) {
        unsigned long id, ext, rtr, dlc;
        if (strncmp(line, "tick", 4) == 0) {
            omni_rx_tick(&rx);
            trace();
        } else if (sscanf(line, "can %lx %lu %lu %lu %1099s", &id, &ext, &rtr, &dlc, hex) == 5) {
            size_t n = parse_hex(hex, data, 8u);
            (void)n;
            omni_rx_feed_can(&rx, (uint32_t)id, ext != 0u, rtr != 0u, (uint8_t)dlc, data);
        } else if (sscanf(line, "serial %1099s", hex) == 1) {
            omni_rx_feed_serial(&rx, data, parse_hex(hex, data, sizeof data));
        } else if (sscanf(line, "err %lu", &id) == 1) {
            omni_rx_report_errors(&rx, (uint8_t)id);
        } else if (sscanf(line, "boot %lu", &id) == 1) {
            cfg.boot_id = (uint16_t)id;
            omni_rx_init(&rx, &cfg);
        } else {
            fprintf(stderr, "bad script line: %s", line);
            return 2;
        }
    }
    return 0;
}
