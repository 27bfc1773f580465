"""What the off-the-shelf controller adapters (odrive, vesc, canopen) share.

Each of them drives one controller (or axis, or node) per wheel over CAN, so
they share: the per-wheel id list of the mission's ``[stream.<protocol>]`` table
(defaulted and checked against the wheel count here), the bit rate assumed for
the bus-load check when the bus does not report one (each protocol's factory
default), the load of the frames the controllers send back, and the building of
``can.Message`` ticks from arrays encoded up front (the loop only indexes them).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Sequence

import numpy as np

import firmware_protocol as fp

from ..errors import InputError
from ..mission import StreamConfig
from ..protocolconf import protocol_config, protocol_entry
from ..tableview import StreamTable
from .base import ProtocolAdapter, Tick

TWO_PI = 2.0 * np.pi


class ControllerAdapter(ProtocolAdapter):
    """Base of the CAN controller adapters: ids, bit rate hint, load, frame building."""

    extended_id: ClassVar[bool] = False

    def __init__(self, table: StreamTable, transport_kind: str, stream: StreamConfig) -> None:
        """Raises :class:`InputError` for a non-CAN transport or ids that do not fit the robot."""
        super().__init__(table, transport_kind, stream)
        self.config = protocol_config(self.name, stream.config)  # [stream.<name>], or defaults
        entry = protocol_entry(self.name)
        assert entry.ids_key is not None  # each controller has an id per wheel
        self.ids_key, self.first_id = entry.ids_key, entry.first_id
        self.rate_hz = float(table.rate_hz)

    # ------------------------------------------------------------ ids

    def wheel_ids(self) -> tuple[int, ...]:
        """The per-wheel ids of ``[stream.<name>] <ids_key>``, or ``first_id + i`` for wheel i
        (the registry's entry)."""
        ids = tuple(getattr(self.config, self.ids_key))
        n = self.table.n_wheels
        default = tuple(self.first_id + i for i in range(n))
        if not ids:
            return default
        if len(ids) != n:
            raise self.input_error(self.ids_key, f"lists {len(ids)} ids for {n} wheels",
                                   f"give one id per wheel, e.g. {list(default)}")
        return ids

    def input_error(self, key: str, message: str, fix: str) -> InputError:
        """An :class:`InputError` naming the mission and the ``[stream.<name>]`` key."""
        return InputError(message, source=getattr(self.table, "source", "") or None, option="protocol",
                          field=f"stream.{self.name}.{key}", fix=fix)

    def ticks_for(self, duration_s: float) -> int:
        """Ticks at the stream rate covering ``duration_s`` (0 for 0)."""
        return int(np.ceil(duration_s * self.rate_hz - 1e-9)) if duration_s > 0 else 0

    # ------------------------------------------------------------ load

    def link_bitrate(self, bitrate: int | None) -> int:
        """The bit rate the load is computed for: the bus's, else the mission's / factory default."""
        return int(bitrate) if bitrate else int(self.config.bitrate)

    @abc.abstractmethod
    def tick_dlcs(self) -> tuple[int, ...]:
        """DLCs of the frames of one table tick."""

    def feedback_dlcs_hz(self) -> Sequence[tuple[int, float]]:
        """(DLC, frames per second) of what the controllers send on the same bus."""
        return ()

    def load(self, bitrate: int | None) -> fp.BusLoad:
        """Worst-case load of the table phase plus the controllers' own frames.

        Raises ``firmware_protocol.ParameterError`` for a non-positive rate.
        """
        rate = self.link_bitrate(bitrate)
        total = fp.can_load(self.tick_dlcs(), self.rate_hz, rate, self.extended_id, link=self.name)
        worst, nominal, frames = total.worst_bits_per_s, total.nominal_bits_per_s, total.frames_per_s
        for dlc, hz in self.feedback_dlcs_hz():
            if hz > 0:
                extra = fp.can_load((dlc,), hz, rate, self.extended_id)
                worst += extra.worst_bits_per_s
                nominal += extra.nominal_bits_per_s
                frames += extra.frames_per_s
        return fp.BusLoad(f"{self.name} CAN", frames, worst, nominal, float(rate))

    def bus_load(self, bitrate: int | None) -> float | None:
        return float(self.load(bitrate).load)


# ---------------------------------------------------------------- frames


def message(arbitration_id: int, data: bytes, extended: bool = False) -> Any:
    """One ``can.Message`` (built before streaming)."""
    import can
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended,
                       check=False)


def array_ticks(ids: Sequence[int], data: np.ndarray, extended: bool = False,
                trailer: Tick = ()) -> list[Tick]:
    """Ticks from encoded payloads: ``data`` (rows, frames, dlc) uint8 -> one tuple per row.

    Frame f of every row goes to ``ids[f]``; ``trailer`` (e.g. a SYNC message)
    ends every tick.  Built once; the loop only indexes the list.
    """
    import can
    rows, per_tick = data.shape[0], data.shape[1]
    ids = [int(i) for i in ids]
    buf = np.ascontiguousarray(data, dtype=np.uint8)
    ticks: list[Tick] = []
    for r in range(rows):
        frames = tuple(can.Message(arbitration_id=ids[f], data=buf[r, f].tobytes(),
                                   is_extended_id=extended, check=False)
                       for f in range(per_tick))
        ticks.append(frames + trailer)
    return ticks


def motor_revps(adapter: ProtocolAdapter, wheel_radps: np.ndarray) -> np.ndarray:
    """rad/s at the wheel (m, n) -> motor revolutions per second (gear ratio, directions)."""
    return adapter.controller_units(np.atleast_2d(wheel_radps)) / TWO_PI
