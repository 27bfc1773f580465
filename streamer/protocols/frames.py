"""Precomputed ticks held as raw frames: one array for CAN, one buffer for serial.

A whole table's frames are encoded before streaming into ONE numpy array of
16-byte Linux ``struct can_frame`` records (CAN) or ONE bytes buffer with
offsets (serial); indexing a tick returns zero-copy ``memoryview`` slices of
the CAN array, or ``bytes`` slices of the serial buffer.  The CAN transport
sends the records as they are on python-can's socketcan bus and builds a
``can.Message`` from a record only for the other interfaces (per tick, when it
is sent), so no per-frame Python object exists before the stream starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import overload

import numpy as np

import firmware_protocol as fp

from .base import Tick


class _TickSequence(Sequence[Tick]):
    """What both layouts share: length, slices, negative indices, bounds; ``_tick`` does the rest."""

    _count: int

    def __len__(self) -> int:
        return self._count

    @overload
    def __getitem__(self, index: int) -> Tick: ...

    @overload
    def __getitem__(self, index: slice) -> list[Tick]: ...

    def __getitem__(self, index: int | slice) -> Tick | list[Tick]:
        if isinstance(index, slice):
            return [self[k] for k in range(*index.indices(self._count))]
        if index < 0:
            index += self._count
        if not 0 <= index < self._count:
            raise IndexError(f"tick {index} of {self._count}")
        return self._tick(index)

    def _tick(self, index: int) -> Tick:
        raise NotImplementedError


class CanRecordTicks(_TickSequence):
    """Ticks of CAN frames: ``records`` is (ticks, frames_per_tick, 16) uint8 ``struct can_frame``.

    ``ticks[k]`` is a tuple of ``frames_per_tick`` 16-byte ``memoryview``s into the
    array (no copy).
    """

    def __init__(self, records: np.ndarray) -> None:
        if records.ndim != 3 or records.shape[2] != fp.CAN_FRAME_RECORD_SIZE:
            raise ValueError(f"records of shape {records.shape}; expected (ticks, frames, 16)")
        self.records = np.ascontiguousarray(records, dtype=np.uint8)
        self._view: memoryview = self.records.reshape(-1).data  # one byte per item, no copy
        self._count, per_tick = int(records.shape[0]), int(records.shape[1])
        size = fp.CAN_FRAME_RECORD_SIZE
        self._step = per_tick * size
        self._bounds = tuple((j * size, (j + 1) * size) for j in range(per_tick))

    @property
    def nbytes(self) -> int:
        """Bytes of the frames (the array)."""
        return int(self.records.nbytes)

    def _tick(self, index: int) -> Tick:
        view, at = self._view, index * self._step
        if self._step == 32:  # SETPOINT_0_3 + SYNC: the common case, no generator
            return (view[at:at + 16], view[at + 16:at + 32])
        return tuple(view[at + a:at + b] for a, b in self._bounds)


class SerialBufferTicks(_TickSequence):
    """Ticks of one serial frame each: frame k is ``buffer[offsets[k]:offsets[k + 1]]``."""

    def __init__(self, buffer: bytes, offsets: np.ndarray) -> None:
        if offsets.ndim != 1 or offsets.size < 1 or int(offsets[-1]) != len(buffer):
            raise ValueError("offsets must be (ticks + 1,) and end at the buffer's length")
        self.buffer = buffer
        self.offsets = offsets
        self._count = int(offsets.size) - 1
        widths = np.diff(offsets)
        # frames of one width (every SETPOINT of a table): slice by arithmetic, not by lookups
        self._width = int(widths[0]) if widths.size and bool(np.all(widths == widths[0])) else 0

    @property
    def nbytes(self) -> int:
        """Bytes of the frames (the buffer and its offsets)."""
        return len(self.buffer) + int(self.offsets.nbytes)

    def _tick(self, index: int) -> Tick:
        if self._width:
            at = index * self._width
            return (self.buffer[at:at + self._width],)
        offsets = self.offsets
        return (self.buffer[int(offsets[index]):int(offsets[index + 1])],)
