/* The ramp/playback primitives of omni_player.h alone, as a table-playing firmware uses them:
 * row at the firmware tick, then a ramp to zero after the end.  For arm-none-eabi-size. */
#include "omni_player.h"

int16_t player_out[8];
void player_tick(const int16_t *table, uint32_t rows, unsigned wheels, uint64_t tick, uint16_t step);

void player_tick(const int16_t *table, uint32_t rows, unsigned wheels, uint64_t tick, uint16_t step)
{
    static const int16_t zero[8] = {0};
    uint32_t row = omni_player_row(tick, rows);
    const int16_t *target = (tick >= rows) ? zero : &table[row * wheels];
    if (omni_within_step(player_out, target, wheels, step)) {
        unsigned i;
        for (i = 0u; i < wheels; ++i) {
            player_out[i] = target[i];
        }
    } else {
        (void)omni_ramp_vec(player_out, target, wheels, step);
    }
}
