/* Plays an exported c-segments header (omnistream export --format c-segments) on the host.
 *
 * Built by tests/test_segments_c.py with gcc -std=c99 -Wall -Wextra -Werror ... -I DIR, where DIR
 * holds the header as omni_segments_table.h.
 *   test_segments values         "check C start S crc 0x... output 0x..." then one line per tick:
 *                                the values omni_seg_next gives, wheel by wheel; then "end N"
 *                                (ticks played) and the values held after the end
 *   test_segments player STOP    the player from standstill, stopped at tick STOP (-1: never): one
 *                                line per tick "tick state out0 out1 ..." until DONE
 *   test_segments cursor W       wheel W's pieces fed one by one to an omni_seg_wheel_t, with
 *                                (piece index % 3) ticks of no piece (hold) after each: one value
 *                                per line, then "end" (the seam a queue of received pieces uses)
 * Exit status 0, or 1 when the CRC check or the start fails.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define OMNI_SEGMENTS_IMPLEMENTATION /* this file holds the one definition of omni_segments */
#include "omni_segments_table.h"

static void print_values(const int16_t *v)
{
    for (unsigned w = 0u; w < (unsigned)OMNI_SEGMENTS_WHEELS; ++w) {
        printf(w ? " %d" : "%d", v[w]);
    }
    printf("\n");
}

static int values(void)
{
    omni_seg_state_t s;
    int16_t v[OMNI_SEGMENTS_WHEELS];
    unsigned long n = 0u;
    int started = omni_segments_start(&s);
    printf("check %d start %d crc 0x%08lx output 0x%08lx\n", (int)omni_segments_check(), started,
           (unsigned long)omni_segments_crc32(), (unsigned long)omni_segments_output_crc32());
    if (started != OMNI_SEG_OK || !omni_segments_check()) {
        return 1;
    }
    while (omni_seg_next(&s, v)) {
        print_values(v);
        n++;
    }
    printf("end %lu\n", n);
    (void)omni_seg_next(&s, v);
    print_values(v);
    return 0;
}

static int player(long stop_tick)
{
    static omni_segments_player_t p;
    long tick = 0;
    omni_segments_player_start(&p, NULL);
    while (p.state != OMNI_TABLE_PLAYER_DONE && tick < 10L * OMNI_SEGMENTS_ROWS + 100000L) {
        if (tick == stop_tick) {
            omni_segments_player_stop(&p);
        }
        printf("%ld %u ", tick, (unsigned)omni_segments_player_tick(&p));
        print_values(p.out_lsb);
        tick++;
    }
    return p.state == OMNI_TABLE_PLAYER_DONE ? 0 : 1;
}

static int cursor(unsigned wheel)
{
    const uint32_t *at = omni_segments;
    omni_seg_wheel_t w;
    uint32_t count;
    int16_t v;
    for (unsigned i = 0u; i < wheel; ++i) {   /* skip the wheels before */
        count = *at++;
        for (uint32_t p = 0u; p < count; ++p) {
            at += omni_seg_piece_words(*at);
        }
    }
    count = *at++;
    memset(&w, 0, sizeof w);
    for (uint32_t p = 0u; p < count; ++p) {
        omni_seg_wheel_load(&w, at);
        while (!omni_seg_wheel_tick(&w, &v)) {
            printf("%d\n", v);
        }
        printf("%d\n", v);   /* the piece's last tick */
        omni_seg_wheel_load(&w, NULL);
        for (uint32_t gap = 0u; gap < p % 3u; ++gap) {
            (void)omni_seg_wheel_tick(&w, &v);
            printf("%d\n", v);
        }
        at += omni_seg_piece_words(*at);
    }
    printf("end\n");
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 2 && strcmp(argv[1], "cursor") == 0) {
        return cursor((unsigned)strtoul(argv[2], NULL, 10));
    }
    if (argc > 1 && strcmp(argv[1], "player") == 0) {
        return player(argc > 2 ? strtol(argv[2], NULL, 10) : -1L);
    }
    return values();
}
