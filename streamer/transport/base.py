"""Transport base class: the only layer that touches a bus or a port.

Backends implement three hooks (``_open``, ``_send_tick``, ``_close``); the base
class validates state, counts frames and bytes, turns every failure into a
:class:`~streamer.errors.TransportError` with one clear line, and closes exactly
once.  A *tick* is the tuple of frames sent together at one
deadline; what a frame is depends on the backend (for CAN a ``can.Message`` or a
16-byte ``struct can_frame`` record, ``bytes`` for serial), and the protocol
adapters produce matching frames.
"""

from __future__ import annotations

import abc
from types import TracebackType
from typing import Any, ClassVar, Sequence

from ..errors import InputError, TransportError


class Transport(abc.ABC):
    """A bus or port that sends precomputed frames.

    ``kind`` names the frame type the backend takes (``"can"`` or ``"serial"``);
    protocol adapters use it to precompute frames of the right type.
    """

    kind: ClassVar[str] = ""

    def __init__(self, *, description: str) -> None:
        self.description = description
        self.frames_sent = 0
        self.ticks_sent = 0
        self._is_open = False
        self._closed = False

    @property
    def bitrate(self) -> int | None:
        """The link's rate in bit/s (baud on a serial line), or None when unknown."""
        return None

    # ------------------------------------------------------------------ hooks

    @abc.abstractmethod
    def _open(self) -> None:
        """Open the device; raise any exception (the base wraps it)."""

    @abc.abstractmethod
    def _send_tick(self, frames: Sequence[Any]) -> None:
        """Send the frames of one tick in order; raise on any refusal."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the device; must not block for long."""

    def _open_fix(self, err: BaseException) -> str:
        """What a person can do when :meth:`open` fails with ``err`` ('' when the description
        of the error already says it; backends say more)."""
        return "check the device, that it is connected and not in use"

    def _describe_error(self, err: BaseException) -> str:
        """One line for a send/open failure (backends may say more)."""
        return f"{type(err).__name__}: {err}" if str(err) else type(err).__name__

    # ------------------------------------------------------------------ public

    @property
    def is_open(self) -> bool:
        return self._is_open

    def open(self) -> "Transport":
        """Open the device.  Raises :class:`TransportError` if it cannot be opened."""
        if self._closed:
            raise TransportError(f"{self.description}: cannot reopen a closed transport")
        if not self._is_open:
            try:
                self._open()
            except InputError:  # the backend found the option itself wrong
                raise
            except Exception as err:
                fix = self._open_fix(err)
                raise TransportError(f"{self.description}: cannot open: "
                                     f"{self._describe_error(err)}"
                                     + (f" (fix: {fix})" if fix else "")) from err
            self._is_open = True
        return self

    def send_tick(self, frames: Sequence[Any]) -> None:
        """Send one tick's frames, in order.

        Raises :class:`TransportError` if the device refuses any frame (buffer
        full past the send timeout, bus-off, device gone) or is not open.
        """
        if not self._is_open:
            raise TransportError(f"{self.description}: not open")
        try:
            self._send_tick(frames)
        except Exception as err:
            raise TransportError(f"{self.description}: send failed: "
                                 f"{self._describe_error(err)}") from err
        self.ticks_sent += 1
        self.frames_sent += len(frames)

    def _receive(self, timeout_s: float) -> Any:
        """Wait up to ``timeout_s`` for what the device received (backends that can listen)."""
        raise TransportError(f"{self.description}: this link cannot receive")

    def receive_only(self, can_ids: Sequence[int]) -> None:
        """From now on deliver only the standard-id frames of ``can_ids`` (a CAN bus: the
        kernel's filter where it has one; other links carry one device's bytes: nothing to do)."""

    def receive(self, timeout_s: float) -> Any:
        """What arrived from the device within ``timeout_s`` (a ``can.Message``, or ``bytes`` on
        serial), or None.  Safe to call from one reader thread while another thread sends.

        Raises :class:`TransportError` if the device fails or is not open.
        """
        if not self._is_open:
            raise TransportError(f"{self.description}: not open")
        try:
            return self._receive(timeout_s)
        except TransportError:
            raise
        except Exception as err:
            raise TransportError(f"{self.description}: receive failed: "
                                 f"{self._describe_error(err)}") from err

    def send(self, frame: Any) -> None:
        """Send a single frame (a tick of one frame); see :meth:`send_tick`."""
        self.send_tick((frame,))

    def close(self) -> None:
        """Close the device (idempotent; never raises)."""
        if self._closed:
            return
        self._closed = True
        was_open, self._is_open = self._is_open, False
        if was_open:
            try:
                self._close()
            except Exception:  # closing a broken device must not mask the real error
                pass

    def __enter__(self) -> "Transport":
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.description} open={self._is_open}>"
