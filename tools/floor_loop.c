/* The C floor loop of tools/bench_loop.py: the streamer's deadline rule in C, on absolute
 * clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) wake-ups with the thread's timer slack at
 * 1 ns, writing the same precomputed frames to the same kind of pty.  What a compiled host
 * loop reaches on this machine; the Python loop is measured against it in the same run.
 *
 *   floor_loop RATE_HZ SPIN_NS FRAMES TTY OUT
 *
 * FRAMES: u32 row count, then per row a u16 length and that many bytes (little endian); TTY:
 * the pty slave to write to, or "-" to send nothing.  The rule: tick k is due at
 * t0 + (k + 1) * period; the earliest send is half a period after the clock read that follows
 * the previous write; a late tick sends the row for the current time (the rows between are
 * skipped, the last row is always sent).  OUT gets the lateness of every tick sent (int64 ns)
 * then its send time (int64 ns, CLOCK_MONOTONIC); stdout one JSON line: rows, sent, skipped,
 * cpu_s (getrusage of this process over the loop), elapsed_s, the timer slack before/during.
 * Exit 1 on an I/O error, 2 on bad arguments.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static int64_t now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static void sleep_until(int64_t t_ns) {
    struct timespec t = {(time_t)(t_ns / 1000000000LL), (long)(t_ns % 1000000000LL)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL) == EINTR) {
    }
}

static double cpu_s(void) {
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    return (double)(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
           (double)(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
}

typedef struct {
    uint32_t rows;
    uint8_t *data;
    size_t *offset; /* rows + 1 entries */
} Frames;

static int load_frames(const char *path, Frames *f) {
    FILE *in = fopen(path, "rb");
    if (!in) return -1;
    uint8_t head[4];
    if (fread(head, 1, 4, in) != 4) return fclose(in), -1;
    f->rows = (uint32_t)head[0] | (uint32_t)head[1] << 8 | (uint32_t)head[2] << 16 | (uint32_t)head[3] << 24;
    fseek(in, 0, SEEK_END);
    long size = ftell(in) - 4;
    fseek(in, 4, SEEK_SET);
    uint8_t *raw = malloc((size_t)size + 1);
    f->data = malloc((size_t)size + 1);
    f->offset = malloc(sizeof(size_t) * (f->rows + 1));
    if (!raw || !f->data || !f->offset || f->rows == 0) return fclose(in), -1;
    if (fread(raw, 1, (size_t)size, in) != (size_t)size) return fclose(in), -1;
    fclose(in);
    size_t at = 0, out = 0;
    for (uint32_t r = 0; r < f->rows; r++) {
        if (at + 2 > (size_t)size) return -1;
        size_t len = (size_t)raw[at] | (size_t)raw[at + 1] << 8;
        at += 2;
        if (at + len > (size_t)size) return -1;
        f->offset[r] = out;
        memcpy(f->data + out, raw + at, len);
        at += len, out += len;
    }
    f->offset[f->rows] = out;
    free(raw);
    return 0;
}

static int open_tty(const char *path) {
    int fd = open(path, O_WRONLY | O_NOCTTY);
    if (fd < 0) return -1;
    struct termios t;
    if (tcgetattr(fd, &t) == 0) { /* raw bytes, as pyserial leaves the port */
        cfmakeraw(&t);
        tcsetattr(fd, TCSANOW, &t);
    }
    return fd;
}

static int write_all(int fd, const uint8_t *p, size_t n) {
    while (n) {
        ssize_t w = write(fd, p, n);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return -1;
        p += w, n -= (size_t)w;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 6) {
        fprintf(stderr, "usage: floor_loop RATE_HZ SPIN_NS FRAMES TTY|- OUT\n");
        return 2;
    }
    double rate = atof(argv[1]);
    int64_t spin = atoll(argv[2]);
    Frames f;
    if (rate <= 0 || spin < 0 || load_frames(argv[3], &f) != 0) {
        fprintf(stderr, "floor_loop: bad rate, spin or frames file %s\n", argv[3]);
        return 2;
    }
    int fd = strcmp(argv[4], "-") ? open_tty(argv[4]) : -1;
    if (strcmp(argv[4], "-") && fd < 0) {
        fprintf(stderr, "floor_loop: %s: %s\n", argv[4], strerror(errno));
        return 1;
    }
    int64_t n = f.rows, period = (int64_t)(1e9 / rate + 0.5), half = period / 2;
    int64_t *late = calloc((size_t)n, sizeof(int64_t)), *stamp = calloc((size_t)n, sizeof(int64_t));
    int slack_before = prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0);
    prctl(PR_SET_TIMERSLACK, 1UL, 0, 0, 0);
    int slack_during = prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0);
    double cpu0 = cpu_s();
    int64_t t0 = now_ns(), now = t0, last_done = INT64_MIN / 2, k = 0, sent = 0, skipped = 0;
    while (k < n) {
        int64_t deadline = t0 + (k + 1) * period;
        int64_t target = deadline - last_done >= half ? deadline : last_done + half;
        if (target - now > spin) sleep_until(target - spin);
        now = now_ns();
        while (now < target) now = now_ns();
        int64_t j = k + (now - deadline) / period;
        if (j >= n) j = n - 1;
        skipped += j - k;
        late[sent] = now - deadline, stamp[sent] = now, sent++;
        if (fd >= 0 && write_all(fd, f.data + f.offset[j], f.offset[j + 1] - f.offset[j]) != 0) {
            fprintf(stderr, "floor_loop: write: %s\n", strerror(errno));
            return 1;
        }
        last_done = now = now_ns();
        k = j + 1;
    }
    double elapsed = (double)(now_ns() - t0) * 1e-9, cpu = cpu_s() - cpu0;
    prctl(PR_SET_TIMERSLACK, (unsigned long)slack_before, 0, 0, 0);
    FILE *out = fopen(argv[5], "wb");
    if (!out || fwrite(late, sizeof(int64_t), (size_t)sent, out) != (size_t)sent ||
        fwrite(stamp, sizeof(int64_t), (size_t)sent, out) != (size_t)sent || fclose(out) != 0) {
        fprintf(stderr, "floor_loop: %s: cannot write\n", argv[5]);
        return 1;
    }
    if (fd >= 0) close(fd);
    printf("{\"rows\": %lld, \"sent\": %lld, \"skipped\": %lld, \"cpu_s\": %.6f, \"elapsed_s\": %.6f, "
           "\"slack_before_ns\": %d, \"slack_during_ns\": %d}\n",
           (long long)n, (long long)sent, (long long)skipped, cpu, elapsed, slack_before, slack_during);
    return 0;
}
