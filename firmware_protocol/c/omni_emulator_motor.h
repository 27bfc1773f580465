/* omni_emulator_motor.h -- the emulator's motor model: what it reports in FEEDBACK.
 *
 * Part of omni_emulator.c (one translation unit, included after omni_receiver.h).  The emulator
 * drives no motor; each output goes through the model of firmware_protocol/motor.py (the simulated
 * base's, same rules): a first-order lag of time constant tau, exact for an output held one tick
 * period T (y <- u + (y - u) exp(-T / tau)); a per-wheel scale on what is reported (a wheel radius
 * error or slip); Gaussian noise (Box-Muller on a splitmix64 generator seeded by --feedback-seed,
 * in LSB); FEEDBACK on the ticks where floor(k x feedback_mhz / rate_mhz) goes up (tick 0 first),
 * reporting the speed at that tick, before the tick's output moves it.  The receiver itself stays
 * integer-only: this is the emulator's host code (doubles are fine here).
 *
 * The tick stores the report (the latest, if the link has not taken the previous one yet: a late
 * wake-up runs ticks back to back, and only the newest measurement is worth sending); the main loop
 * sends it with the receiver's own FEEDBACK builders (omni_rx_feedback_can / _serial). */
#ifndef OMNI_EMULATOR_MOTOR_H
#define OMNI_EMULATOR_MOTOR_H

#include <math.h>
#include <stdbool.h>
#include <stdint.h>

typedef struct {
    double keep;                         /* exp(-T / tau); 0 without a lag */
    double gain[OMNI_MAX_WHEELS];        /* --wheel-scale */
    double noise_lsb;                    /* standard deviation, LSB */
    double speed[OMNI_MAX_WHEELS];       /* the motors' speed now, LSB */
    uint64_t rng;                        /* splitmix64 state */
    uint32_t rate_mhz, feedback_mhz;     /* feedback_mhz 0: no FEEDBACK */
    unsigned wheels;
    unsigned long long tick;
    bool pending;                        /* a report the link has not taken yet */
    int16_t report[OMNI_MAX_WHEELS];
    unsigned long long reports, superseded; /* made; replaced before they were sent */
} motor_t;

static void motor_init(motor_t *m, unsigned wheels, uint32_t rate_mhz, double lag_s,
                       const double *gain, double noise_lsb, uint64_t seed, uint32_t feedback_mhz)
{
    double period_s = 1000.0 / (double)rate_mhz;
    memset(m, 0, sizeof *m);
    m->keep = lag_s > 0.0 ? exp(-period_s / lag_s) : 0.0;
    for (unsigned i = 0; i < OMNI_MAX_WHEELS; ++i) {
        m->gain[i] = gain[i];
    }
    m->noise_lsb = noise_lsb;
    m->rng = seed;
    m->rate_mhz = rate_mhz;
    m->feedback_mhz = feedback_mhz;
    m->wheels = wheels;
}

static uint64_t motor_next(motor_t *m)
{
    uint64_t z = (m->rng += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

/* A standard normal value (Box-Muller; u1 in (0, 1]). */
static double motor_gauss(motor_t *m)
{
    double u1 = ((double)(motor_next(m) >> 11) + 1.0) / 9007199254740992.0;
    double u2 = (double)(motor_next(m) >> 11) / 9007199254740992.0;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

static int16_t motor_saturate(double v)
{
    double r = nearbyint(v);
    return (int16_t)(r > 32767.0 ? 32767.0 : r < -32768.0 ? -32768.0 : r);
}

static bool motor_due(const motor_t *m)
{
    unsigned __int128 k = m->tick;
    if (m->feedback_mhz == 0u) {
        return false;
    }
    return k == 0u || (k * m->feedback_mhz) / m->rate_mhz != ((k - 1u) * m->feedback_mhz) / m->rate_mhz;
}

/* One tick with `out` applied from now (after omni_rx_tick): the report if one is due, then the
 * motors move. */
static void motor_step(motor_t *m, const int16_t *out)
{
    if (motor_due(m)) {
        for (unsigned i = 0; i < m->wheels; ++i) {
            double noise = m->noise_lsb > 0.0 ? m->noise_lsb * motor_gauss(m) : 0.0;
            m->report[i] = motor_saturate(m->gain[i] * m->speed[i] + noise);
        }
        m->superseded += m->pending ? 1u : 0u;
        m->pending = true;
        m->reports++;
    }
    for (unsigned i = 0; i < m->wheels; ++i) {
        m->speed[i] = (double)out[i] + (m->speed[i] - (double)out[i]) * m->keep;
    }
    m->tick++;
}

/* Send the pending report (after the ticks of a wake-up, before STATUS): CAN frames written at once,
 * a serial frame queued behind what waits for the port (a full link drops it and counts it, as it
 * drops STATUS: the emulator never blocks on a peer that does not read). */
static int send_feedback(int fd, int can, const omni_rx_t *rx, motor_t *m, link_stats_t *st, tx_queue_t *q)
{
    if (!m->pending) {
        return 0;
    }
    m->pending = false;
    if (can) {
        uint32_t ids[2];
        uint8_t data[2][8];
        uint8_t n = omni_rx_feedback_can(rx, m->report, ids, data);
        for (uint8_t i = 0; i < n; ++i) {
            struct can_frame f;
            memset(&f, 0, sizeof f);
            f.can_id = ids[i] & CAN_SFF_MASK;
            f.len = 8;
            memcpy(f.data, data[i], 8);
            if (write(fd, &f, sizeof f) == (ssize_t)sizeof f) {
                st->tx_frames++;
            } else if (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS || errno == ENETDOWN) {
                st->tx_dropped++;
            } else {
                return -1;
            }
        }
        return 0;
    }
    uint8_t frame[OMNI_SERIAL_MAX_FRAME];
    size_t len = omni_rx_feedback_serial(rx, m->report, frame);
    if (len > 0u && q->len + len <= sizeof q->buf) {
        memcpy(q->buf + q->len, frame, len);
        q->len += len;
        st->tx_frames++;
    } else {
        st->tx_dropped++;
    }
    return 0;
}

#endif /* OMNI_EMULATOR_MOTOR_H */
