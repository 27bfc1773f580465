"""Serial backend: ``serial.serial_for_url(...)``.

Device paths (``/dev/ttyACM0``, ``/dev/pts/3``) and pyserial's URLs
(``loop://``, ``spy://...`` for a hex trace, ``socket://host:port``) all work.
Writes are bounded by ``write_timeout_s``: a port that stops draining (a reader
that went away, a full pty) is an error, never a hang.  Frames are ``bytes``.
"""

from __future__ import annotations

import select
import time
from typing import Any, Sequence

from firmware_protocol import DEFAULT_SERIAL_BAUD

from .base import Transport

DEFAULT_BAUD = DEFAULT_SERIAL_BAUD  # the native protocol's default line rate
DEFAULT_WRITE_TIMEOUT_S = 0.05
RECEIVE_CHUNK = 4096  # bytes read at once by receive()
RECEIVE_POLL_S = 0.002  # receive()'s poll interval on a port without a file descriptor


def _import_serial() -> Any:
    import serial  # lazily: importing streamer.transport needs no driver
    return serial


class SerialTransport(Transport):
    """A pyserial port opened by URL."""

    kind = "serial"

    def __init__(self, url: str, *, baud: int = DEFAULT_BAUD,
                 write_timeout_s: float = DEFAULT_WRITE_TIMEOUT_S) -> None:
        super().__init__(description=f"serial {url}")
        self.url = url
        self.baud = baud
        self.write_timeout_s = write_timeout_s
        self._port: Any = None

    @property
    def bitrate(self) -> int:
        """Line rate in baud (for the load estimate)."""
        return self.baud

    def _open(self) -> None:
        serial = _import_serial()
        self._port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0,
                                           write_timeout=self.write_timeout_s)

    def _send_tick(self, frames: Sequence[bytes]) -> None:
        write = self._port.write
        for frame in frames:
            if write(frame) != len(frame):
                raise OSError(f"short write of {len(frame)} bytes")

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
        self._port.close()

    def _describe_error(self, err: BaseException) -> str:
        serial = _import_serial()
        if isinstance(err, serial.SerialTimeoutException):
            return (f"write timed out after {self.write_timeout_s * 1000:.0f} ms "
                    "(the port stopped draining: is the reader gone?)")
        return super()._describe_error(err)
