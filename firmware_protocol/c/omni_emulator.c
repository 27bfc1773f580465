/* omni_emulator.c -- the omnistream receiver (omni_receiver.h) run as a firmware on a Linux host.
 *
 * Built and started by `python -m firmware_protocol emulate ...` (firmware_protocol/emulator.py),
 * which checks the arguments; run by hand only with the canonical options below.  Linux only
 * (timerfd, signalfd, SocketCAN), C11 + POSIX, one extra thread for the CSV log.
 *
 *   omni_emulator --link can|serial|pty --path IFNAME|DEVICE|LINK [--baud N] --wheels N --rate-mhz N
 *                 --accel-step LSB --scale RADPS_PER_LSB --base-id ID --mode live|buffered|segments
 *                 [--ticks N] [--log FILE.csv] [--clock-ppm P] [--motor-lag-ms MS]
 *                 [--wheel-scale W=S ...] [--feedback-noise-lsb LSB] [--feedback-seed N] [--feedback-mhz N]
 *
 * Files: this one (options, clock, main loop), omni_emulator_link.h (CAN, serial and own-pty links,
 * the receive "ISR" feed, the transmit side), omni_emulator_log.h (the CSV ring and writer thread),
 * omni_emulator_motor.h (the motor model behind FEEDBACK).
 *
 * FEEDBACK: there is no motor, so each output goes through a model (a first-order lag of
 * --motor-lag-ms, a per-wheel --wheel-scale, Gaussian --feedback-noise-lsb seeded by --feedback-seed;
 * firmware_protocol/motor.py describes it) and the result is sent as FEEDBACK --feedback-mhz / 1000
 * times a second (0: never), built by the receiver's omni_rx_feedback_can / omni_rx_feedback_serial.
 *
 * Its own clock: a timerfd on CLOCK_MONOTONIC armed at absolute times start + k x period (exact
 * integer arithmetic in mHz, no drift); a late wake-up runs every tick that is due, so the receiver
 * counts ticks in real time, and counts the expirations it missed.  --clock-ppm P makes that period
 * (1 + P / 1e6) times the nominal one while the receiver reports the nominal rate: a crystal P ppm
 * slow (P > 0) or fast (P < 0), for testing a host that follows the firmware's clock.
 *
 * Each start draws a boot id from the kernel's random source (getrandom): a restarted emulator is a
 * new boot to the host, as a reset MCU is.  Between ticks it feeds what the
 * link delivers (the receive "ISR"); after every wake-up it sends what the receiver has due (the
 * handshake echo, STATUS).
 *
 * Log: one CSV row per firmware tick, `t_ns,state,seq,w0,...,w{n-1}`: t_ns = CLOCK_MONOTONIC time the
 * tick ran, in ns since the first tick; state by name; seq of the last applied tick; w in LSB as
 * applied.  The tick only copies a fixed-size record into a lock-free ring; a writer thread formats
 * the records and writes them to FILE in place every 20 ms, flushed (a kill -9 leaves the rows up to
 * then: a log is a record of what ran).
 *
 * --link pty: the emulator opens a pty itself and links LINK (a symlink) to its other end for the
 * host to open; the link is removed at the end (a killed emulator's stale link is replaced by the
 * next one).
 *
 * Ends after --ticks ticks (exit 0) or on SIGINT/SIGTERM/SIGHUP/SIGQUIT (exit 128 + the signal),
 * the log flushed and a one-line summary on stderr in both cases.  Exit 1 on a link or system error,
 * 2 on bad options.  A failed log write is exit 1 too, the rows written until then left in FILE.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <inttypes.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/signalfd.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

/* A pty behind socat, or any link on a loaded host, can deliver hundreds of frames at once where a
 * UART delivers one per tick: a deeper receive-to-tick event FIFO than the firmware default (16)
 * keeps such a burst (the receiver then applies the newest row, counting the others as
 * overwritten) instead of counting it as overflow. */
#define OMNI_RX_EVENTS 1024u
#define OMNI_RX_SEGMENTS 16u         /* segments mode: 16 pieces per wheel (offered with --mode segments) */
#define OMNI_RECEIVER_IMPLEMENTATION /* this program's one definition of the receiver */
#include "omni_receiver.h"
static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

#include "omni_emulator_link.h"
#include "omni_emulator_log.h"
#include "omni_emulator_motor.h"

#define MAX_W OMNI_EMULATOR_MAX_WHEELS

typedef struct {
    const char *link;
    const char *path;
    const char *log_path;
    long baud;
    unsigned wheels;
    uint32_t rate_mhz;
    unsigned accel_step;
    float scale;
    unsigned base_id;
    int modes;                     /* OMNI_MODE_* bits offered (--mode) */
    unsigned long long ticks;      /* 0 = until a signal */
    long long clock_ppb;           /* the tick period is (1 + clock_ppb / 1e9) x nominal */
    double lag_s;                  /* the motors' first-order lag */
    double gain[MAX_W];            /* reported speed = gain x motor speed */
    double noise_lsb;
    unsigned long long seed;
    uint32_t feedback_mhz;         /* FEEDBACK rate; 0: none */
} options_t;

static int fail(int code, const char *what)
{
    fprintf(stderr, "omni_emulator: %s: %s\n", what, errno ? strerror(errno) : "failed");
    return code;
}

/* ------------------------------------------------------------------ clock */


/* The clock: nominal period 1e12 / rate_mhz ns, scaled by (1e9 + ppb) / 1e9 (--clock-ppm). */
typedef struct {
    uint32_t rate_mhz;
    unsigned long long scale;      /* 1e9 + clock_ppb, > 0 */
} clock_t_;

/* Start time of tick k: start + k x 1e12 x scale / (rate_mhz x 1e9) ns, exact (no accumulated
 * rounding). */
static int64_t tick_time_ns(int64_t start_ns, unsigned long long k, const clock_t_ *c)
{
    unsigned __int128 offset = (unsigned __int128)k * 1000000000000ull * c->scale
                               / ((unsigned __int128)c->rate_mhz * 1000000000ull);
    return start_ns + (int64_t)offset;
}

/* The number of ticks due by `t` (tick 0 is due at the start). */
static unsigned long long ticks_due(int64_t start_ns, int64_t t, const clock_t_ *c)
{
    if (t < start_ns) {
        return 0;
    }
    return (unsigned long long)((unsigned __int128)(t - start_ns) * c->rate_mhz * 1000000000ull
                                / ((unsigned __int128)1000000000000ull * c->scale)) + 1u;
}

/* A boot id from the kernel's random source (a real MCU: a hardware RNG or a boot counter). */
static uint16_t draw_boot_id(void)
{
    uint16_t id = 0;
    if (getrandom(&id, sizeof id, 0) != (ssize_t)sizeof id) {
        id = (uint16_t)(now_ns() ^ (getpid() << 4));
    }
    return id;
}

static int arm_timer(int tfd, int64_t at_ns)
{
    struct itimerspec its;
    memset(&its, 0, sizeof its);
    its.it_value.tv_sec = at_ns / 1000000000;
    its.it_value.tv_nsec = at_ns % 1000000000;
    return timerfd_settime(tfd, TFD_TIMER_ABSTIME, &its, NULL);
}

/* ------------------------------------------------------------------ the control tick */

typedef struct {
    omni_rx_t *rx;
    int64_t start_ns;
    bool log;
    unsigned wheels;
    motor_t *motor;
} tick_ctx_t;

/* One firmware tick: the receiver's control tick, its output logged and applied to the motors. */
static void run_tick(void *arg)
{
    tick_ctx_t *ctx = arg;
    omni_rx_output_t out;
    omni_rx_tick(ctx->rx);
    omni_rx_snapshot(ctx->rx, &out);
    if (ctx->log) {
        log_push(now_ns() - ctx->start_ns, &out, ctx->wheels);
    }
    motor_step(ctx->motor, out.wheel_lsb);
}

/* --wheel-scale W=S: wheel W reports S times its speed; -1 if the text is not that. */
static int parse_wheel_scale(const char *text, double *gain)
{
    char *end;
    unsigned long w = strtoul(text, &end, 10);
    if (end == text || *end != '=' || w >= MAX_W) {
        return -1;
    }
    double s = strtod(end + 1, &end);
    if (*end != '\0' || !(s > 0.0) || s > 10.0) {
        return -1;
    }
    gain[w] = s;
    return 0;
}

/* ------------------------------------------------------------------ options */

static int parse_options(int argc, char **argv, options_t *o)
{
    static const struct option longs[] = {
        {"link", required_argument, 0, 'l'}, {"path", required_argument, 0, 'p'},
        {"baud", required_argument, 0, 'b'}, {"wheels", required_argument, 0, 'w'},
        {"rate-mhz", required_argument, 0, 'r'}, {"accel-step", required_argument, 0, 'a'},
        {"scale", required_argument, 0, 's'}, {"base-id", required_argument, 0, 'i'},
        {"mode", required_argument, 0, 'm'}, {"ticks", required_argument, 0, 't'},
        {"log", required_argument, 0, 'o'}, {"clock-ppm", required_argument, 0, 'c'},
        {"motor-lag-ms", required_argument, 0, 'L'}, {"wheel-scale", required_argument, 0, 'W'},
        {"feedback-noise-lsb", required_argument, 0, 'N'}, {"feedback-seed", required_argument, 0, 'S'},
        {"feedback-mhz", required_argument, 0, 'F'}, {0, 0, 0, 0}};
    int c;
    memset(o, 0, sizeof *o);
    o->baud = 1000000;
    o->modes = OMNI_MODE_LIVE;
    o->base_id = 0x100;
    o->feedback_mhz = 100000u;
    for (unsigned i = 0; i < MAX_W; ++i) {
        o->gain[i] = 1.0;
    }
    while ((c = getopt_long(argc, argv, "", longs, NULL)) != -1) {
        switch (c) {
        case 'l': o->link = optarg; break;
        case 'p': o->path = optarg; break;
        case 'b': o->baud = strtol(optarg, NULL, 10); break;
        case 'w': o->wheels = (unsigned)strtoul(optarg, NULL, 10); break;
        case 'r': o->rate_mhz = (uint32_t)strtoul(optarg, NULL, 10); break;
        case 'a': o->accel_step = (unsigned)strtoul(optarg, NULL, 10); break;
        case 's': o->scale = strtof(optarg, NULL); break;
        case 'i': o->base_id = (unsigned)strtoul(optarg, NULL, 0); break;
        case 'm':
            o->modes = !strcmp(optarg, "segments") ? (OMNI_MODE_LIVE | OMNI_MODE_BUFFERED | OMNI_MODE_SEGMENTS)
                : !strcmp(optarg, "buffered") ? (OMNI_MODE_LIVE | OMNI_MODE_BUFFERED) : OMNI_MODE_LIVE;
            break;
        case 't': o->ticks = strtoull(optarg, NULL, 10); break;
        case 'o': o->log_path = optarg; break;
        case 'c': {
            double ppm = strtod(optarg, NULL);
            o->clock_ppb = (long long)(ppm * 1000.0 + (ppm < 0 ? -0.5 : 0.5));
            break;
        }
        case 'L': o->lag_s = strtod(optarg, NULL) / 1000.0; break;
        case 'W':
            if (parse_wheel_scale(optarg, o->gain) != 0) {
                return -1;
            }
            break;
        case 'N': o->noise_lsb = strtod(optarg, NULL); break;
        case 'S': o->seed = strtoull(optarg, NULL, 10); break;
        case 'F': o->feedback_mhz = (uint32_t)strtoul(optarg, NULL, 10); break;
        default: return -1;
        }
    }
    if (!(o->lag_s >= 0.0) || o->lag_s > 10.0 || !(o->noise_lsb >= 0.0) || o->noise_lsb > 1e6) {
        return -1;
    }
    if (!o->link || !o->path || (strcmp(o->link, "can") && strcmp(o->link, "serial") && strcmp(o->link, "pty"))
        || o->wheels < 1 || o->wheels > MAX_W || o->rate_mhz == 0 || o->accel_step < 1
        || o->accel_step > 0xFFFF || !(o->scale > 0) || (!strcmp(o->link, "serial") && !baud_code(o->baud))
        || o->clock_ppb <= -500000000ll || o->clock_ppb > 1000000000ll) {
        return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------ main */

/* Open the log in place with its header (flushed at once) and start its writer thread; NULL, or
 * what failed. */
static const char *start_log(writer_t *wr, const char *path, pthread_t *writer)
{
    wr->file = fopen(path, "w");
    if (!wr->file) {
        return path;
    }
    fprintf(wr->file, "t_ns,state,seq");
    for (unsigned i = 0; i < wr->wheels; ++i) {
        fprintf(wr->file, ",w%u", i);
    }
    fputc('\n', wr->file);
    if (fflush(wr->file) != 0) {
        fclose(wr->file);
        return path;
    }
    if (pthread_create(writer, NULL, writer_main, wr) != 0) {
        fclose(wr->file);
        return "writer thread";
    }
    return NULL;
}

/* The one-line summary on stderr: tick and link counts, then the receiver's error counters by kind. */
static void print_summary(const omni_rx_output_t *out, const link_stats_t *st, unsigned long long ticks,
                          unsigned long long missed, unsigned long long rows, const motor_t *motor)
{
    const omni_rx_counters_t *c = &out->counters;
    fprintf(stderr,
            "emulator: ticks %llu, applied %lu, ramp ticks %lu, watchdog trips %lu, stops %lu, "
            "emergencies %lu, state %s, missed expirations %llu, log rows %llu, dropped rows %llu, "
            "rx frames %llu, rx bytes %llu, tx frames %llu, tx dropped %llu, link errors %llu, "
            "hangups %llu, "
            "errors: crc %lu, missing %lu, bad_frame %lu, serial %lu, wrong_count %lu, "
            "rejected_rows %lu, overflow %lu, seq_gaps %lu, duplicates %lu, overwritten %lu, "
            "ignored %lu, holes %lu, underruns %lu, config_errors %lu, queued_pieces %lu, "
            "rejected_pieces %lu, broken_pieces %lu, skipped_pieces %lu; feedback reports %llu, "
            "feedback superseded %llu\n",
            ticks, (unsigned long)c->applied, (unsigned long)c->ramp_ticks,
            (unsigned long)c->watchdog_trips, (unsigned long)c->stops, (unsigned long)c->emergencies,
            omni_rx_state_name(out->state), missed, rows, rows_dropped, st->rx_frames, st->rx_bytes,
            st->tx_frames, st->tx_dropped, st->link_errors, st->hangups, (unsigned long)c->crc,
            (unsigned long)c->missing, (unsigned long)c->bad_frame, (unsigned long)c->serial,
            (unsigned long)c->wrong_count, (unsigned long)c->rejected_rows, (unsigned long)c->overflow,
            (unsigned long)c->seq_gaps, (unsigned long)c->duplicates, (unsigned long)c->overwritten,
            (unsigned long)c->ignored, (unsigned long)c->holes, (unsigned long)c->underruns,
            (unsigned long)c->config_errors, (unsigned long)c->queued_pieces,
            (unsigned long)c->rejected_pieces, (unsigned long)c->broken_pieces,
            (unsigned long)c->skipped_pieces, motor->reports, motor->superseded);
}

int main(int argc, char **argv)
{
    options_t o;
    static omni_rx_t rx;
    omni_rx_config_t cfg;
    omni_rx_output_t out;
    link_stats_t st;
    static tx_queue_t txq;
    static inbox_t inbox;
    static motor_t motor;
    writer_t wr;
    pthread_t writer;
    char pty_name[256] = "";
    int pty_slave = -1;
    sigset_t signals;
    int signo = 0, failed = 0;
    unsigned long long done = 0, missed = 0;

    if (parse_options(argc, argv, &o) != 0) {
        fprintf(stderr, "omni_emulator: bad options (run it through python -m firmware_protocol emulate)\n");
        return 2;
    }
    memset(&st, 0, sizeof st);
    memset(&wr, 0, sizeof wr);
    wr.wheels = o.wheels;
    memset(&cfg, 0, sizeof cfg);
    cfg.wheels = (uint8_t)o.wheels;
    cfg.base_id = (uint16_t)o.base_id;
    cfg.accel_step_lsb = (uint16_t)o.accel_step;
    cfg.rate_mhz = o.rate_mhz;
    cfg.scale_radps_per_lsb = o.scale;
    /* live: a v1 firmware (live only); buffered: one that also plays a buffered table; segments:
     * live, buffered and segments (it boots live; the host's CONFIG selects) */
    cfg.modes = (uint8_t)o.modes;
    cfg.boot_id = draw_boot_id();
    omni_rx_init(&rx, &cfg);
    clock_t_ clk = {o.rate_mhz, (unsigned long long)(1000000000ll + o.clock_ppb)};
    motor_init(&motor, o.wheels, o.rate_mhz, o.lag_s, o.gain, o.noise_lsb, o.seed, o.feedback_mhz);

    int can = strcmp(o.link, "can") == 0;
    int own_pty = strcmp(o.link, "pty") == 0;
    int lfd = can ? open_can(o.path)
        : own_pty ? open_pty(o.path, &pty_slave, pty_name, sizeof pty_name)
        : open_serial(o.path, o.baud);
    if (lfd < 0) {
        return fail(1, o.path);
    }
    int tfd = timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC);
    sigemptyset(&signals);
    sigaddset(&signals, SIGINT);
    sigaddset(&signals, SIGTERM);
    sigaddset(&signals, SIGHUP);
    sigaddset(&signals, SIGQUIT);
    int sfd = tfd < 0 || sigprocmask(SIG_BLOCK, &signals, NULL) != 0 ? -1
        : signalfd(-1, &signals, SFD_CLOEXEC | SFD_NONBLOCK);
    const char *log_failed = o.log_path ? start_log(&wr, o.log_path, &writer) : NULL;
    if (sfd < 0 || log_failed) {
        if (own_pty) {
            unlink_pty(o.path, pty_name);
        }
        return fail(1, sfd < 0 ? "timerfd/signals" : log_failed);
    }

    fprintf(stderr, "omni_emulator: running on %s %s%s%s, %u wheels at %" PRIu32 " mHz, accel step %u LSB, "
            "%s mode, log %s, boot id 0x%04x, clock %+.3f ppm, motor lag %g ms, FEEDBACK %g Hz\n", o.link, o.path, own_pty ? " -> " : "",
            pty_name, o.wheels, o.rate_mhz, o.accel_step,
            (o.modes & OMNI_MODE_SEGMENTS) ? "segments" : (o.modes & OMNI_MODE_BUFFERED) ? "buffered" : "live",
            o.log_path ? o.log_path : "none", (unsigned)cfg.boot_id, (double)o.clock_ppb / 1000.0, o.lag_s * 1000.0,
            (double)o.feedback_mhz / 1000.0);
    fflush(stderr);
    int64_t start = now_ns();
    if (arm_timer(tfd, start) != 0) {
        failed = fail(1, "timerfd_settime");
    }
    tick_ctx_t ctx = {&rx, start, o.log_path != NULL, o.wheels, &motor};
    pace_t rx_pace, tx_pace;       /* serial: at most --baud / 10 bytes a second each way */
    pace_init(&rx_pace, can ? 0 : o.baud, start);
    pace_init(&tx_pace, can ? 0 : o.baud, start);
    /* the link is left out of the poll set for a while after a hang-up (a pty whose other side is
     * not open reports POLLHUP at once, forever): a firmware's UART does not stop either */
    unsigned long long link_retry = 0;
    struct pollfd fds[3] = {{tfd, POLLIN, 0}, {lfd, POLLIN, 0}, {sfd, POLLIN, 0}};
    while (!failed && !signo && (o.ticks == 0 || done < o.ticks)) {
        int64_t t_poll = now_ns();
        fds[1].fd = done >= link_retry ? lfd : -1;
        fds[1].events = (short)((pace_allow(&rx_pace, t_poll) ? POLLIN : 0)
                                | ((!can && txq.len && pace_allow(&tx_pace, t_poll)) ? POLLOUT : 0));
        if (poll(fds, 3, -1) < 0) {
            if (errno == EINTR) {
                continue;
            }
            failed = fail(1, "poll");
            break;
        }
        int link = 0;
        if (fds[1].fd >= 0 && (fds[1].revents & (POLLIN | POLLHUP | POLLERR))) {
            link = read_link(lfd, can, &inbox, &st, &rx_pace);
            if (link < 0) {
                failed = fail(1, o.path);
                break;
            }
            if (link > 0 || ((fds[1].revents & POLLHUP) && !(fds[1].revents & POLLIN))) {
                st.hangups++;
                link_retry = done + ticks_due(0, 100000000, &clk);  /* look again in 100 ms */
            }
        }
        unsigned long long due = 0;
        if (fds[0].revents & POLLIN) {
            uint64_t expirations;
            if (read(tfd, &expirations, sizeof expirations) < 0 && errno != EAGAIN) {
                failed = fail(1, "timerfd read");
                break;
            }
            unsigned long long now_due = ticks_due(start, now_ns(), &clk);
            if (o.ticks && now_due > o.ticks) {
                now_due = o.ticks;
            }
            due = now_due > done ? now_due - done : 0;
            if (due > 1u) {
                missed += due - 1u;  /* the host woke late: those ticks run back to back */
            }
        }
        feed_and_tick(&rx, can, o.base_id, &inbox, due, &st, run_tick, &ctx);
        done += due;
        if ((fds[0].revents & POLLIN) && arm_timer(tfd, tick_time_ns(start, done, &clk)) != 0) {
            failed = fail(1, "timerfd_settime");
            break;
        }
        if (done >= link_retry && (send_feedback(lfd, can, &rx, &motor, &st, &txq) < 0
                                   || send_due(lfd, can, &rx, &st, &txq, &tx_pace) < 0)) {
            failed = fail(1, o.path);
            break;
        }
        if (fds[2].revents & POLLIN) {
            struct signalfd_siginfo info;
            if (read(sfd, &info, sizeof info) == (ssize_t)sizeof info) {
                signo = (int)info.ssi_signo;
            }
        }
    }

    if (o.log_path) {
        atomic_store_explicit(&ring_closed, true, memory_order_release);
        pthread_join(writer, NULL);
        if (fclose(wr.file) != 0 && !wr.error) {
            wr.error = errno;
        }
        if (wr.error) {
            errno = wr.error;
            failed = fail(1, o.log_path);  /* the rows written until then stay in the file */
        }
    }
    if (own_pty) {
        unlink_pty(o.path, pty_name);
        close(pty_slave);
    }
    omni_rx_snapshot(&rx, &out);
    print_summary(&out, &st, done, missed, wr.rows, &motor);
    close(lfd);
    if (failed) {
        return 1;
    }
    return signo ? 128 + signo : 0;
}
