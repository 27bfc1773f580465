"""``--log``: every frame a stream sent, written to a python-can log file as it goes.

The real-time loop does no logging work: per tick it stores the index of the
tick it sent and the send time in preallocated arrays (``Streamer.phases``).
A writer thread of its own turns the new entries into ``can.Message`` records
about every ``FLUSH_EVERY_S`` and hands them to python-can's ``Logger`` (the
format follows the suffix: ``.log`` candump, ``.asc``, ``.blf``, ...), a chunk at a
time, flushing the file after each round: a crash loses at most the last round
(for ``.blf``, whose writer compresses in containers, up to its container).

The file is opened before the first frame (an unwritable path is bad input,
exit 2, before anything is sent) and written in place, not by temp + rename: a
log is a record of what went out, and a process that dies must leave it behind.
"""

from __future__ import annotations

import contextlib
import os
import stat
import struct
import threading
import time
from pathlib import Path
from typing import Any, Iterable, Protocol, Sequence

from .errors import InputError
from .loop import PhaseRecord

FLUSH_EVERY_S = 0.05
CHUNK_TICKS = 64  # ticks converted per step; the GIL is free between steps
_CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: raw SocketCAN records
_CAN_EFF_FLAG, _CAN_EFF_MASK = 0x80000000, 0x1FFFFFFF


def _can() -> Any:
    import can  # lazily, like the transports
    return can


def check_log_path(path: str | Path, inputs: Sequence[str | Path] = ()) -> None:
    """Raises :class:`InputError` (exit 2) for a ``--log`` path that cannot be a log file:
    a suffix python-can cannot write, a directory, a device, a FIFO, one of the command's
    inputs, or a place that cannot be written."""
    target = Path(path)
    fix = "give a new file name ending in .log (candump), .asc or .blf"
    try:
        _can().io.logger._get_logger_for_suffix(target.suffix.lower())
    except (ValueError, AttributeError) as err:
        raise InputError(f"cannot write CAN log format {target.suffix or '(no suffix)'!r}",
                         source=str(path), field="{log}", fix=fix) from err
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as err:
        raise InputError(f"cannot be written: {err.strerror}", source=str(path), field="{log}",
                         fix=fix) from err
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            raise InputError(f"is {kind}", source=str(path), field="{log}", fix=fix)
        for source in inputs:
            with contextlib.suppress(OSError):
                if os.path.samefile(source, target):
                    raise InputError("is the stream's own input", source=str(path),
                                     field="{log}", fix=fix)
        if not os.access(target, os.W_OK):
            raise InputError("cannot be written: permission denied", source=str(path),
                             field="{log}", fix=fix)
    directory = target.parent if str(target.parent) else Path(".")
    if not os.access(directory, os.W_OK | os.X_OK):
        why = "no such directory" if not directory.is_dir() else "directory not writable"
        raise InputError(f"cannot be written: {why}", source=str(path), field="{log}",
                         fix=f"create {directory} or choose a log path in a writable directory")


def frame_messages(frames: Iterable[Any], timestamp_s: float, channel: Any = None) -> list[Any]:
    """One tick's frames as ``can.Message`` (from messages, or raw 16-byte ``can_frame``s)."""
    can = _can()
    out = []
    for frame in frames:
        if isinstance(frame, can.Message):
            out.append(can.Message(timestamp=timestamp_s, arbitration_id=frame.arbitration_id,
                                   data=frame.data, dlc=frame.dlc,
                                   is_extended_id=frame.is_extended_id, is_rx=False,
                                   channel=frame.channel if frame.channel is not None else channel))
        else:
            can_id, dlc, data = _CAN_FRAME.unpack(bytes(frame))
            extended = bool(can_id & _CAN_EFF_FLAG)
            out.append(can.Message(timestamp=timestamp_s, arbitration_id=can_id & (
                _CAN_EFF_MASK if extended else 0x7FF), data=data[:dlc], dlc=dlc,
                is_extended_id=extended, is_rx=False, channel=channel))
    return out


class Sending(Protocol):
    """What the log follows: every phase sent so far, in order (the loop's, a player's, the
    session's record), each (ticks, record) with a count raised after each entry."""

    @property
    def phases(self) -> Sequence[tuple[Sequence[Any], PhaseRecord]]: ...


class SentLog:
    """Writes what ``streamer`` sends to ``path`` from a thread, while it streams.

    ``open()`` before the first frame (raises :class:`InputError` if the file
    cannot be created), ``start(streamer)`` before ``streamer.run()``,
    ``close()`` after it: the rest is written, the file closed.  ``error`` holds a
    write failure met while streaming (the stream itself goes on).
    """

    def __init__(self, path: str | Path, channel: Any = None) -> None:
        self.path = Path(path)
        self.channel = channel
        self.error: str | None = None
        self.frames_written = 0
        self._writer: Any = None
        self._streamer: Sending | None = None
        self._cursor = (0, 0)  # (phase, entries of that phase written)
        self._offset_ns = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> "SentLog":
        try:
            self._writer = _can().Logger(str(self.path))
        except OSError as err:
            raise InputError(f"cannot be written: {err.strerror}", source=str(self.path),
                             field="{log}", fix="choose a writable log path") from err
        return self

    def __enter__(self) -> "SentLog":
        return self.open()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        """Close the log; remove it when bad input ends what it was opened for."""
        if exc_type is not None and issubclass(exc_type, InputError):
            self.discard()
        else:
            self.close()

    def start(self, streamer: Sending) -> "SentLog":
        """Follow ``streamer``'s phases (its clock is ``time.perf_counter_ns``; stamps are wall
        time): a loop, a player, or the session's record of both."""
        self._streamer = streamer
        self._offset_ns = time.time_ns() - time.perf_counter_ns()
        self._thread = threading.Thread(target=self._run, name="sent-log", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(FLUSH_EVERY_S):
            if not self._write_new():
                return

    def _write_new(self) -> bool:
        """Write the entries sent since the last call; False after a write error."""
        if self._streamer is None or self._writer is None or self.error is not None:
            return False
        phases = self._streamer.phases
        phase, done = self._cursor
        try:
            while phase < len(phases):
                ticks, rec = phases[phase]
                later_phase = phase < len(phases) - 1  # read before the count: then it is final
                count = rec.count
                while done < count:
                    end = min(count, done + CHUNK_TICKS)
                    for c in range(done, end):
                        stamp_s = (int(rec.sent_ns[c]) + self._offset_ns) * 1e-9
                        for msg in frame_messages(ticks[int(rec.index[c])], stamp_s, self.channel):
                            self._writer.on_message_received(msg)
                            self.frames_written += 1
                    done = end
                    self._cursor = (phase, done)
                if not later_phase:
                    break  # the phase was being played when its count was read: more may come
                phase, done = phase + 1, 0
                self._cursor = (phase, done)
            file = getattr(self._writer, "file", None)
            if file is not None and not file.closed:
                file.flush()
        except (OSError, ValueError) as err:
            self.error = f"{self.path}: log incomplete: {err}"
            return False
        return True

    def close(self) -> None:
        """Write what is left and close the file (idempotent; never raises)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._writer is None:
            return
        self._write_new()
        try:
            self._writer.stop()
        except (OSError, ValueError) as err:
            self.error = self.error or f"{self.path}: log incomplete: {err}"
        self._writer = None

    def discard(self) -> None:
        """Close and remove the file (bad input found after it was opened)."""
        self.close()
        with contextlib.suppress(OSError):
            self.path.unlink()
