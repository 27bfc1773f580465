/* Plays the exported table (omni_table.h) with its player helpers and prints every tick.
 *
 *   test_table_player STOP_TICK [W0 W1 ...]
 * STOP_TICK: the tick at which omni_table_player_stop() is called (-1: never); W...: the output the
 * motors have at the start (default standstill).  Prints one line per tick, "tick state w0 w1 ...",
 * until the player is DONE (at most rows + 70000 ticks), then "done TICKS".
 * Exit 1 if the CRC check fails or the player does not finish.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#define OMNI_TABLE_IMPLEMENTATION
#include "omni_table.h"

int main(int argc, char **argv)
{
    static omni_table_player_t player;
    int16_t from[OMNI_TABLE_WHEELS] = {0};
    long stop_tick = argc > 1 ? strtol(argv[1], NULL, 10) : -1;
    long tick;
    int i;

    if (!omni_table_check()) {
        fprintf(stderr, "table CRC-32 mismatch\n");
        return 1;
    }
    for (i = 0; i < OMNI_TABLE_WHEELS && i + 2 < argc; ++i) {
        from[i] = (int16_t)strtol(argv[i + 2], NULL, 10);
    }
    omni_table_player_start(&player, argc > 2 ? from : NULL);
    for (tick = 0; tick < (long)OMNI_TABLE_ROWS + 70000L; ++tick) {
        uint8_t state;
        if (tick == stop_tick) {
            omni_table_player_stop(&player);
        }
        state = omni_table_player_tick(&player);
        printf("%ld %u", tick, (unsigned)state);
        for (i = 0; i < OMNI_TABLE_WHEELS; ++i) {
            printf(" %d", player.out_lsb[i]);
        }
        printf("\n");
        if (state == OMNI_TABLE_PLAYER_DONE) {
            printf("done %ld\n", tick + 1);
            return 0;
        }
    }
    fprintf(stderr, "the player did not finish\n");
    return 1;
}
