"""Serial backend: ``serial.serial_for_url(...)``.

Device paths (``/dev/ttyACM0``, ``/dev/pts/3``) and pyserial's URLs
(``loop://``, ``spy://...`` for a hex trace, ``socket://host:port``) all work.
Writes are bounded by ``write_timeout_s``: a port that stops draining (a reader
that went away, a full pty) is an error, never a hang.  Frames are ``bytes``.  On a
plain device port a frame is first written with one ``os.write`` on the port's
(non-blocking) descriptor, the whole cost of a send when the device takes it all; what
it does not take (a full buffer, an error) goes through pyserial's ``write``, which
waits up to the timeout or says why.
"""

from __future__ import annotations

import errno
import importlib.util
import os
import select
import stat
import time
from typing import Any, Sequence

from firmware_protocol import DEFAULT_SERIAL_BAUD

from ..errors import InputError
from .base import Transport

DEFAULT_BAUD = DEFAULT_SERIAL_BAUD  # the native protocol's default line rate
DEFAULT_WRITE_TIMEOUT_S = 0.05
RECEIVE_CHUNK = 4096  # bytes read at once by receive()
RECEIVE_POLL_S = 0.002  # receive()'s poll interval on a port without a file descriptor


class PortInUse(Exception):
    """Another process holds the port's exclusive lock."""


def _import_serial() -> Any:
    import serial  # lazily: importing streamer.transport needs no driver
    return serial


class SerialTransport(Transport):
    """A pyserial port opened by URL."""

    kind = "serial"

    def __init__(self, url: str, *, baud: int = DEFAULT_BAUD,
                 write_timeout_s: float = DEFAULT_WRITE_TIMEOUT_S) -> None:
        super().__init__(description=f"serial {url}")
        _check_url(url)
        self.url = url
        self.baud = baud
        self.write_timeout_s = write_timeout_s
        self._port: Any = None
        self._fd: int | None = None  # the device's descriptor for the direct write, if any

    @property
    def bitrate(self) -> int:
        """Line rate in baud (for the load estimate)."""
        return self.baud

    def _open(self) -> None:
        serial = _import_serial()
        try:
            # exclusive: one host per link; the lock is taken before the port is configured, so
            # a second streamer is refused before it changes, reads or writes anything
            self._port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0,
                                               write_timeout=self.write_timeout_s, exclusive=True)
        except serial.SerialException as err:
            if getattr(err, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                raise PortInUse(f"{self.url} is in use by another program (another streamer?): "
                                "one host per link") from err
            _check_terminal(self.url)  # /dev/null, /dev/full: a device, but not a serial port
            raise
        # a device opened by path only: URL handlers (spy:// traces, loop://) keep their write
        self._fd = self._port.fileno() if type(self._port) is serial.Serial else None

    def _send_tick(self, frames: Sequence[bytes]) -> None:
        fd, write = self._fd, self._port.write
        for frame in frames:
            rest: bytes | memoryview = frame
            if fd is not None:
                try:
                    done = os.write(fd, frame)
                except OSError:
                    done = 0  # full, interrupted or failed: pyserial's write waits or says why
                if done == len(frame):
                    continue
                rest = memoryview(frame)[done:]
            if write(rest) != len(rest):
                raise OSError(f"short write of {len(rest)} bytes")

    def _receive(self, timeout_s: float) -> bytes | None:
        """The bytes waiting on the port (select on its descriptor when it has one, else a short
        poll), or None after ``timeout_s``."""
        port = self._port
        data = port.read(RECEIVE_CHUNK)
        if data:
            return bytes(data)
        fileno = getattr(port, "fileno", None)
        try:
            fd = fileno() if fileno is not None else None
        except Exception:  # pyserial URL handlers (loop://, socket://) may have none
            fd = None
        if fd is not None:
            select.select([fd], [], [], timeout_s)
        else:
            time.sleep(min(timeout_s, RECEIVE_POLL_S))
        data = port.read(RECEIVE_CHUNK)
        return bytes(data) if data else None

    def _close(self) -> None:
        self._fd = None
        self._port.close()

    def _open_fix(self, err: BaseException) -> str:
        if isinstance(err, PortInUse):
            return "wait for the other stream to end, or stop it; nothing was sent"
        return ("check that the device is plugged in (ls /dev/serial/by-id) and that no other "
                "program holds it")

    def _describe_error(self, err: BaseException) -> str:
        if isinstance(err, PortInUse):
            return str(err)
        serial = _import_serial()
        if isinstance(err, serial.SerialTimeoutException):
            return (f"write timed out after {self.write_timeout_s * 1000:.0f} ms "
                    "(the port stopped draining: is the reader gone?)")
        return super()._describe_error(err)


def _check_url(url: str) -> None:
    """Raises :class:`InputError` for what cannot be a serial port: an empty name, a URL scheme
    pyserial does not know, an existing path that is a regular file or a directory.  A path
    that does not exist (yet) is left to :meth:`open`: a port that is not there is a runtime
    failure (a USB adapter unplugged), not a typo we can tell apart."""
    fix = "give the serial device (e.g. /dev/ttyACM0) or a pyserial URL (loop://, socket://h:p)"
    if not url:
        raise InputError("is empty", option="serial", fix=fix)
    scheme, sep, _ = url.partition("://")
    if sep:
        if not scheme.isidentifier() or \
                importlib.util.find_spec(f"serial.urlhandler.protocol_{scheme}") is None:
            raise InputError(f"{url!r}: pyserial knows no URL scheme {scheme!r}", option="serial",
                             fix=fix)
        return
    try:
        mode = os.stat(url).st_mode
    except OSError:
        return
    if not stat.S_ISCHR(mode):
        what = "a directory" if stat.S_ISDIR(mode) else "a regular file" if stat.S_ISREG(mode) \
            else "not a character device"
        raise InputError(f"{url} is {what}, not a serial port", option="serial", fix=fix)


def _check_terminal(path: str) -> None:
    """After pyserial failed on ``path``: an existing device that is not a terminal is bad input
    (an option naming the wrong device), not a port failure."""
    if "://" in path:
        return
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError:
        return
    try:
        is_tty = os.isatty(fd)
    finally:
        os.close(fd)
    if not is_tty:
        raise InputError(f"{path} is a device but not a serial port (it takes no line settings)",
                         option="serial",
                         fix="give the serial device, e.g. /dev/ttyACM0 or /dev/ttyUSB0")
