/* omni_emulator_link.h -- the emulator's links: a SocketCAN raw socket, a termios serial port (pty,
 * UART) or a pty of its own whose other end is linked at a path; read into an inbox, fed to the
 * receiver as its receive ISR would, and the receiver's due frames sent without ever blocking.
 * Part of omni_emulator.c (one translation unit, included after omni_receiver.h); Linux only. */
#ifndef OMNI_EMULATOR_LINK_H
#define OMNI_EMULATOR_LINK_H

#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

static speed_t baud_code(long baud)
{
    static const struct { long baud; speed_t code; } codes[] = {
        {9600, B9600}, {19200, B19200}, {38400, B38400}, {57600, B57600}, {115200, B115200},
        {230400, B230400}, {460800, B460800}, {500000, B500000}, {921600, B921600},
        {1000000, B1000000}, {2000000, B2000000}, {3000000, B3000000}, {4000000, B4000000}};
    for (size_t i = 0; i < sizeof codes / sizeof codes[0]; ++i) {
        if (codes[i].baud == baud) {
            return codes[i].code;
        }
    }
    return 0;
}

static int open_serial(const char *path, long baud)
{
    struct termios tio;
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        return -1;
    }
    if (tcgetattr(fd, &tio) == 0) {  /* a pty or a UART; a plain FIFO/socket has no termios */
        cfmakeraw(&tio);
        tio.c_cflag |= CLOCAL | CREAD;
        cfsetispeed(&tio, baud_code(baud));
        cfsetospeed(&tio, baud_code(baud));
        if (tcsetattr(fd, TCSANOW, &tio) != 0) {
            close(fd);
            return -1;
        }
    }
    return fd;
}

/* A pty of the emulator's own (`--link pty`): the emulator's end is the master; the slave's name
 * (/dev/pts/N) is linked at `path` for the host to open by name (a symlink made beside it and
 * renamed over it: a link left by an emulator that was killed is replaced atomically).  The
 * emulator holds the slave open too, in raw mode, so the master never reports a hang-up while no
 * host has the port open (what it sends then waits in the pty; a host that opens the port flushes
 * it).  Returns the master, or -1; `*slave` is the held slave, `name` its path. */
static int open_pty(const char *path, int *slave, char *name, size_t name_len)
{
    struct termios tio;
    char tmp[4096];
    int mfd = open("/dev/ptmx", O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (mfd < 0) {
        return -1;
    }
    if (grantpt(mfd) != 0 || unlockpt(mfd) != 0 || ptsname_r(mfd, name, name_len) != 0) {
        close(mfd);
        return -1;
    }
    *slave = open(name, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (*slave < 0 || tcgetattr(*slave, &tio) != 0) {
        close(mfd);
        return -1;
    }
    cfmakeraw(&tio);
    tio.c_cflag |= CLOCAL | CREAD;
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    unlink(tmp);
    if (tcsetattr(*slave, TCSANOW, &tio) != 0 || symlink(name, tmp) != 0) {
        close(*slave);
        close(mfd);
        return -1;
    }
    if (rename(tmp, path) != 0) {
        unlink(tmp);
        close(*slave);
        close(mfd);
        return -1;
    }
    return mfd;
}

/* Remove the link `open_pty` made at `path`, if it is still ours (it names our slave). */
static void unlink_pty(const char *path, const char *name)
{
    char target[4096];
    ssize_t n = readlink(path, target, sizeof target - 1);
    if (n > 0) {
        target[n] = '\0';
        if (strcmp(target, name) == 0) {
            unlink(path);
        }
    }
}

static int open_can(const char *ifname)
{
    struct ifreq ifr;
    struct sockaddr_can addr;
    int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
        return -1;
    }
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", ifname);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        close(fd);
        return -1;
    }
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        close(fd);
        return -1;
    }
    return fd;
}

typedef struct {
    unsigned long long rx_frames, rx_bytes, tx_frames, tx_dropped, link_errors, hangups;
} link_stats_t;

/* A serial link's pace: at most baud / 10 bytes per second each way (8N1: what a UART at that rate
 * moves), so a pty, which has no baud rate, behaves like a UART of that speed.  Credit accrues with
 * CLOCK_MONOTONIC time, up to a second's worth (an emulator that woke late takes what a UART would
 * have delivered meanwhile, as its receive ISR would have); the bytes beyond wait in the pty. */
typedef struct {
    unsigned long long bytes_per_s;   /* 0: no pace (CAN) */
    unsigned long long credit;        /* bytes x 1e9 */
    int64_t last_ns;
} pace_t;

#define PACE_UNIT 1000000000ull

static void pace_init(pace_t *p, long baud, int64_t now)
{
    p->bytes_per_s = baud > 0 ? (unsigned long long)baud / 10u : 0u;
    p->credit = 0u;
    p->last_ns = now;
}

/* Bytes the link may move now (SIZE_MAX without a pace). */
static size_t pace_allow(pace_t *p, int64_t now)
{
    unsigned long long cap = p->bytes_per_s * PACE_UNIT;
    if (p->bytes_per_s == 0u) {
        return SIZE_MAX;
    }
    if (now > p->last_ns) {
        unsigned long long add = (unsigned long long)(now - p->last_ns) * p->bytes_per_s;
        p->credit = (add > cap - p->credit) ? cap : p->credit + add;
        p->last_ns = now;
    }
    return (size_t)(p->credit / PACE_UNIT);
}

static void pace_take(pace_t *p, size_t n)
{
    unsigned long long cost = (unsigned long long)n * PACE_UNIT;
    if (p->bytes_per_s != 0u) {
        p->credit = cost > p->credit ? 0u : p->credit - cost;
    }
}

/* What the link delivered since the last wake-up, not yet fed to the receiver. */
#define IN_FRAMES 4096u
typedef struct {
    struct can_frame can[IN_FRAMES];
    size_t can_len;
    uint8_t bytes[65536];
    size_t len;
} inbox_t;

/* Read what the link has now into the inbox (as a receive FIFO would hold it); serial: at most what
 * its pace allows.  Returns 0, 1 when the peer is gone for now (pty closed, EIO, hang-up), -1 on
 * another error. */
static int read_link(int fd, int can, inbox_t *in, link_stats_t *st, pace_t *pace)
{
    for (;;) {
        ssize_t n;
        if (can) {
            if (in->can_len == IN_FRAMES) {
                return 0;
            }
            n = read(fd, &in->can[in->can_len], sizeof in->can[0]);
            if (n == (ssize_t)sizeof in->can[0]) {
                in->can_len++;
                continue;
            }
            if (n >= 0) {
                st->link_errors++;  /* a short frame: not classic CAN */
                continue;
            }
        } else {
            size_t room = sizeof in->bytes - in->len, allow = pace_allow(pace, now_ns());
            if (room == 0u || allow == 0u) {
                return 0;
            }
            n = read(fd, in->bytes + in->len, allow < room ? allow : room);
            if (n > 0) {
                in->len += (size_t)n;
                st->rx_bytes += (unsigned long long)n;
                pace_take(pace, (size_t)n);
                continue;
            }
            if (n == 0) {
                return 1;
            }
        }
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
            return 0;
        }
        return (errno == EIO || errno == ENETDOWN) ? 1 : -1;
    }
}

/* One CAN frame to the receiver, as the receive ISR would; true when it ends a host tick (SYNC or
 * STOP of the block). */
static bool feed_can_frame(omni_rx_t *rx, const struct can_frame *f, unsigned base_id, link_stats_t *st)
{
    if (f->can_id & CAN_ERR_FLAG) {
        st->link_errors++;
        return false;
    }
    uint8_t dlc = (f->len == 8 && f->len8_dlc > 8 && f->len8_dlc <= 15) ? f->len8_dlc : f->len;
    bool ext = (f->can_id & CAN_EFF_FLAG) != 0;
    bool rtr = (f->can_id & CAN_RTR_FLAG) != 0;
    uint32_t id = f->can_id & (ext ? CAN_EFF_MASK : CAN_SFF_MASK);
    omni_rx_feed_can(rx, id, ext, rtr, dlc, f->data);
    st->rx_frames++;
    return !ext && !rtr && (id == base_id + 2u || id == base_id + 3u);
}

/* Feed the inbox and run the `due` ticks.  The frames arrived while ticks were due: when the host
 * woke late (due > 1) they are spread over those ticks in order, one host tick (serial: a COBS frame;
 * CAN: up to a SYNC or STOP) before each tick, as a receive ISR would have seen them on time; the
 * last due tick comes after everything.  Without this a late wake-up of the emulator itself would
 * look to the receiver like a host that sent nothing for that long. */
static void feed_and_tick(omni_rx_t *rx, int can, unsigned base_id, inbox_t *in,
                          unsigned long long due, link_stats_t *st, void (*tick)(void *), void *arg)
{
    unsigned long long ran = 0;
    size_t start = 0;
    if (can) {
        for (size_t i = 0; i < in->can_len; ++i) {
            if (feed_can_frame(rx, &in->can[i], base_id, st) && ran + 1u < due) {
                tick(arg);
                ran++;
            }
        }
        in->can_len = 0;
    } else {
        for (size_t i = 0; i < in->len; ++i) {
            if (in->bytes[i] == 0u) {
                omni_rx_feed_serial(rx, in->bytes + start, i + 1u - start);
                start = i + 1u;
                st->rx_frames++;
                if (ran + 1u < due) {
                    tick(arg);
                    ran++;
                }
            }
        }
        if (start < in->len) {
            omni_rx_feed_serial(rx, in->bytes + start, in->len - start);  /* a frame still arriving */
        }
        in->len = 0;
    }
    while (ran < due) {
        tick(arg);
        ran++;
    }
}

/* Serial bytes waiting for the port (a partial write keeps its rest here: frames stay whole). */
typedef struct {
    uint8_t buf[8192];
    size_t len;
} tx_queue_t;

static int flush_serial(int fd, tx_queue_t *q, pace_t *pace)
{
    while (q->len > 0) {
        size_t allow = pace_allow(pace, now_ns());
        ssize_t n;
        if (allow == 0u) {
            return 0;                    /* the rest goes at the next wake-up */
        }
        n = write(fd, q->buf, allow < q->len ? allow : q->len);
        if (n < 0) {
            if (errno == EIO) {  /* the other side of the pty is gone: what is queued is lost */
                q->len = 0;
                return 1;
            }
            return (errno == EAGAIN || errno == EWOULDBLOCK) ? 0 : -1;
        }
        memmove(q->buf, q->buf + n, q->len - (size_t)n);
        q->len -= (size_t)n;
        pace_take(pace, (size_t)n);
    }
    return 0;
}

/* Everything the receiver has to send; a full link drops whole frames and counts them (the
 * emulator never blocks on a peer that does not read: STATUS is best effort). */
static int send_due(int fd, int can, omni_rx_t *rx, link_stats_t *st, tx_queue_t *q, pace_t *pace)
{
    if (can) {
        struct can_frame f;
        uint32_t id;
        uint8_t dlc;
        memset(&f, 0, sizeof f);
        while (omni_rx_poll_can_tx(rx, &id, &dlc, f.data)) {
            f.can_id = id & CAN_SFF_MASK;
            f.len = dlc;
            if (write(fd, &f, sizeof f) == (ssize_t)sizeof f) {
                st->tx_frames++;
            } else if (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS
                       || errno == ENETDOWN) {
                st->tx_dropped++;
            } else {
                return -1;
            }
        }
        return 0;
    }
    uint8_t frame[512];
    size_t len;
    while ((len = omni_rx_poll_serial_tx(rx, frame, sizeof frame)) > 0) {
        if (q->len + len <= sizeof q->buf) {
            memcpy(q->buf + q->len, frame, len);
            q->len += len;
            st->tx_frames++;
        } else {
            st->tx_dropped++;
        }
    }
    return flush_serial(fd, q, pace);
}

#endif /* OMNI_EMULATOR_LINK_H */
