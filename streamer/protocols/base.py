"""Protocol adapters: a SetpointTable becomes precomputed per-tick frames.

An adapter is built once per stream, before the first tick, for one transport
kind (``"can"``: ``can.Message`` frames or 16-byte ``struct can_frame`` records,
see :mod:`.frames`; ``"serial"``: ``bytes``).  Everything
the loop sends comes from it, as *ticks*: a tuple of frames sent together at
one deadline (the number of frames per tick is the adapter's business).

* ``start_ticks()`` — sent at the stream rate before row 0 (e.g. NMT start,
  set axis state); empty for the native protocol.
* ``table_ticks()`` — one tick per table row, all encoded up front.
* ``ramp_ticks(from_row, ramp_wheel_radps)`` — the safe-stop ramp computed at
  stop time from rad/s at the wheel (``streamer.safestop.ramp_to_zero``).
* ``stop_ticks(cause, from_row, ramp_len)`` — the STOP sequence after the ramp;
  its first tick alone must be a meaningful stop (it is what a broken transport
  gets, once).
* ``bus_load(bitrate)`` — the fraction of the link the table phase uses.

The links a protocol runs on are its registry entry's ``transports``
(:mod:`streamer.protocolconf`); asking for another transport is bad input (exit 2)
raised by the constructor.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Sequence

import numpy as np

from ..errors import InputError
from ..kinematics import controller_radps
from ..mission import StreamConfig
from ..protocolconf import PROTOCOLS
from ..safestop import StopCause
from ..tableview import StreamTable

Tick = tuple[Any, ...]
STOP_REPEATS = 3  # STOP ticks sent: a lost frame must not leave a receiver waiting for its watchdog


class ProtocolAdapter(abc.ABC):
    """Turns one SetpointTable into frames for one transport kind."""

    name: ClassVar[str] = ""
    transport_kinds: ClassVar[frozenset[str]] = frozenset()  # only for an adapter outside the registry

    def __init__(self, table: StreamTable, transport_kind: str, stream: StreamConfig) -> None:
        """Raises :class:`InputError` when this protocol cannot run on ``transport_kind``."""
        entry = PROTOCOLS.get(self.name)
        allowed = frozenset(entry.transports) if entry is not None else self.transport_kinds
        if transport_kind not in allowed:
            kinds = " or ".join(sorted(allowed))
            raise InputError(f"protocol {self.name!r} runs on {kinds}, not {transport_kind}",
                             option="protocol", fix=f"use a {kinds} transport or another protocol")
        self.table = table
        self.transport_kind = transport_kind
        self.stream = stream

    # ------------------------------------------------------------ conversions

    def wheel_radps_at(self, row: int) -> np.ndarray:
        """Wheel speeds (n,) rad/s at the wheel of table row ``row``; zero before row 0."""
        if row < 0:
            return np.zeros(self.table.n_wheels)
        return np.asarray(self.table.wheel_radps[row], dtype=np.float64)

    def controller_units(self, wheel_radps: np.ndarray) -> np.ndarray:
        """rad/s at the wheel -> motor rad/s: gear ratio and mounting directions applied."""
        return controller_radps(wheel_radps, self.table.robot)

    # ------------------------------------------------------------ frames

    def start_ticks(self) -> list[Tick]:
        """Ticks sent before row 0 (default: none)."""
        return []

    @abc.abstractmethod
    def table_ticks(self) -> Sequence[Tick]:
        """One tick per table row, in row order, fully encoded."""

    @abc.abstractmethod
    def ramp_ticks(self, from_row: int, ramp_wheel_radps: np.ndarray) -> list[Tick]:
        """Ticks for the ramp rows (m, n) rad/s at the wheel, after table row ``from_row``."""

    @abc.abstractmethod
    def stop_ticks(self, cause: StopCause, from_row: int, ramp_len: int) -> list[Tick]:
        """STOP ticks after a ramp of ``ramp_len`` ticks that followed ``from_row``."""

    @abc.abstractmethod
    def bus_load(self, bitrate: int | None) -> float | None:
        """Fraction (0..1+) of the link the table phase needs, or None if unknown."""
