"""The host side of the lm3s6965evb firmware's UART0 (the omnistream link) and UART1 (the trace).

UART0: a pty this process opens (``--pty PATH``: PATH links to its slave) or the serial device
``--serial PATH`` (raw, at ``--baud``), relayed to QEMU's UART0 over a socket pair.  QEMU's own pty
back end notices a newly opened pty only once a second, which a host's 500 ms handshake misses;
here the relay sees the other side open and close (``hangups``) at once, and drops what the
firmware sends while no one has the port open (``tx dropped``, in COBS frames), as an unplugged
cable would.  UART1, the trace port: two FIFOs in a private directory (QEMU's ``pipe`` back
end), opened here before QEMU starts; the firmware's 16-byte records come a byte per write, which a
pipe (1 MB here) packs into pages where a socket would spend a buffer on each byte.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import shutil
import socket
import tempfile
import termios
import tty
from dataclasses import dataclass

from .emulator import EmulatorError

RETRY_S = 0.05  # a hung-up port is looked at again after this long (it reports POLLHUP at once)
DOWN = select.POLLHUP | select.POLLERR | select.POLLNVAL
F_SETPIPE_SZ = 1031  # fcntl: a pipe's capacity (Linux; an unprivileged process may ask for 1 MB)
TRACE_PIPE_BYTES = 1 << 20


@dataclass
class LinkStats:
    hangups: int = 0
    tx_dropped: int = 0       # firmware frames (0x00 delimiters) dropped while the port was closed
    host_bytes: int = 0       # bytes relayed host -> firmware


class Uart0Relay:
    """``fd`` (the port) <-> ``sock`` (QEMU's UART0), one :meth:`service` per poll wake-up."""

    def __init__(self, link: str, path: str, baud: int) -> None:
        self.path = path
        self.pts: str | None = None
        if link == "pty":
            self.fd, slave = os.openpty()
            tty.setraw(slave)
            self.pts = os.ttyname(slave)
            os.close(slave)
            self._link(path, self.pts)
        else:
            self.fd = _open_serial(path, baud)
        os.set_blocking(self.fd, False)
        self.sock, self.guest = socket.socketpair()
        self.sock.setblocking(False)
        self.up = False
        self.retry_at = 0.0
        self.stats = LinkStats()

    @staticmethod
    def _link(path: str, pts: str) -> None:
        tmp = f"{path}.tmp.{os.getpid()}"
        os.symlink(pts, tmp)
        os.replace(tmp, path)

    def poll_fds(self, now: float) -> list[int]:
        """QEMU's socket, and the port unless it hung up less than RETRY_S ago."""
        return [self.sock.fileno()] + ([self.fd] if now >= self.retry_at else [])

    def service(self, events: dict[int, int], polled: list[int], now: float) -> None:
        """After a poll of ``polled`` that returned ``events``: a port polled without POLLHUP has
        its other side open (a pty master reports POLLHUP exactly while no slave is open)."""
        if self.fd in polled:
            ev = events.get(self.fd, 0)
            if ev & select.POLLIN:
                self._from_host(now)
            elif ev & DOWN:
                self._hangup(now)
            else:
                self.up = True
        if events.get(self.sock.fileno(), 0) & select.POLLIN:
            self._from_firmware()

    def _from_host(self, now: float) -> None:
        try:
            data = os.read(self.fd, 4096)
        except OSError as err:
            if err.errno != errno.EIO:
                raise
            data = b""
        if not data:
            self._hangup(now)
            return
        self.up = True
        self.stats.host_bytes += len(data)
        self.sock.sendall(data)

    def _hangup(self, now: float) -> None:
        if self.up:
            self.stats.hangups += 1
        self.up = False
        self.retry_at = now + RETRY_S

    def _from_firmware(self) -> None:
        try:
            data = self.sock.recv(4096)
        except BlockingIOError:
            return
        sent = 0
        if self.up:
            try:
                sent = os.write(self.fd, data)
            except OSError as err:
                if err.errno not in (errno.EAGAIN, errno.EIO):
                    raise
        self.stats.tx_dropped += data[sent:].count(0)

    def close(self) -> None:
        for s in (self.sock, self.guest):
            s.close()
        os.close(self.fd)
        if self.pts and os.path.islink(self.path) and os.readlink(self.path) == self.pts:
            os.unlink(self.path)


class TracePort:
    """The FIFOs ``trace.out`` (firmware -> here, read end ``fd``) and ``trace.in`` (here ->
    firmware, ``write``); ``chardev`` is QEMU's ``-chardev`` option for them."""

    def __init__(self) -> None:
        self.dir = tempfile.mkdtemp(prefix="omni-lm3s-")
        base = os.path.join(self.dir, "trace")
        os.mkfifo(base + ".in", 0o600)
        os.mkfifo(base + ".out", 0o600)
        self.fd = os.open(base + ".out", os.O_RDONLY | os.O_NONBLOCK)  # before QEMU's writer
        try:
            fcntl.fcntl(self.fd, F_SETPIPE_SZ, TRACE_PIPE_BYTES)
        except OSError:
            pass  # the default 64 KB: 4 s of records at 1 kHz
        self._in = os.open(base + ".in", os.O_RDWR | os.O_NONBLOCK)
        self.chardev = f"pipe,id=u1,path={base}"

    def write(self, data: bytes) -> None:
        os.write(self._in, data)

    def forget_paths(self) -> None:
        """Once QEMU has opened the FIFOs their names are no longer needed: nothing is left on
        disk however this process ends."""
        shutil.rmtree(self.dir, ignore_errors=True)

    def read(self) -> bytes | None:
        """What the firmware sent; b"" when nothing is there, None when QEMU closed its end."""
        try:
            return os.read(self.fd, TRACE_PIPE_BYTES) or None
        except BlockingIOError:
            return b""

    def close(self) -> None:
        os.close(self.fd)
        os.close(self._in)
        shutil.rmtree(self.dir, ignore_errors=True)


def _open_serial(path: str, baud: int) -> int:
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as err:
        raise EmulatorError(f"emulate: {path}: --serial: {err.strerror}", code=1) from err
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{baud}", None)
        if speed is not None:
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error as err:
        os.close(fd)
        raise EmulatorError(f"emulate: {path}: --serial: not a terminal ({err})", code=1) from err
    return fd
