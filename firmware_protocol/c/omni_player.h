/* omni_player.h -- ramp and playback primitives shared by the receiver state machine
 * (omni_receiver) and by firmware that plays an exported table or the buffered-playback ring.
 *
 * Hand-written (not generated).  C99 (also valid C++), header-only, no allocation, no floating
 * point, no dependencies beyond <stdint.h> and <stdbool.h>.  Every function is pure (it touches
 * only its arguments), so it may run in any context, an ISR included.
 */
#ifndef OMNI_PLAYER_H
#define OMNI_PLAYER_H

#include <stdbool.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* One output moved towards target by at most step LSB (step 0 = no movement). */
static inline int16_t omni_step_toward(int16_t out, int16_t target, uint16_t step)
{
    int32_t diff = (int32_t)target - (int32_t)out;
    if (diff > (int32_t)step) {
        return (int16_t)((int32_t)out + (int32_t)step);
    }
    if (diff < -(int32_t)step) {
        return (int16_t)((int32_t)out - (int32_t)step);
    }
    return target;
}

/* Every out[i] moved towards target[i] by at most step; true when out equals target afterwards. */
static inline bool omni_ramp_vec(int16_t *out, const int16_t *target, unsigned n, uint16_t step)
{
    bool reached = true;
    for (unsigned i = 0; i < n; ++i) {
        out[i] = omni_step_toward(out[i], target[i], step);
        if (out[i] != target[i]) {
            reached = false;
        }
    }
    return reached;
}

/* true when every target[i] is within step of out[i] (a tick that can be applied without a ramp). */
static inline bool omni_within_step(const int16_t *out, const int16_t *target, unsigned n, uint16_t step)
{
    for (unsigned i = 0; i < n; ++i) {
        int32_t diff = (int32_t)target[i] - (int32_t)out[i];
        if (diff > (int32_t)step || diff < -(int32_t)step) {
            return false;
        }
    }
    return true;
}

/* The table row to play at firmware tick `tick` (0 = first row), clamped to the last row. */
static inline uint32_t omni_player_row(uint64_t tick, uint32_t rows)
{
    if (rows == 0u) {
        return 0u;
    }
    return tick >= (uint64_t)rows ? rows - 1u : (uint32_t)tick;
}

#ifdef __cplusplus
}
#endif

#endif /* OMNI_PLAYER_H */
