"""The native protocol (firmware_protocol/PROTOCOL.md) on CAN or serial: live and buffered rows.

Seq is the row index while the table plays and continues +1 per tick through
the safe-stop ramp and the STOP ticks, so firmware sees skipped rows as seq
gaps.  Flags: ENABLE on every table tick, LAST on the final row, ENABLE|STOP on
the ramp ticks (the motors are still driven while they decelerate).  The STOP
frame is sent on ``STOP_REPEATS`` consecutive ticks, so one lost frame does not
leave the firmware waiting for its watchdog.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

import firmware_protocol as fp
from firmware_protocol.definition import frames_per_tick

from ..errors import InputError
from ..safestop import StopCause
from ..tableview import StreamTable
from .base import STOP_REPEATS, ProtocolAdapter, Tick
from .frames import CanRecordTicks, SerialBufferTicks

if TYPE_CHECKING:
    from ..feedback.readers import FeedbackSource



class NativeAdapter(ProtocolAdapter):
    """The native protocol: SETPOINT frame(s) + SYNC per tick on CAN, one COBS frame on serial.

    CAN frames are raw 16-byte ``struct can_frame`` records (:mod:`.frames`), serial
    frames ``bytes``: the whole table is one array or one buffer.
    """

    name = "native"

    def __init__(self, table: StreamTable, transport_kind: str, stream: Any) -> None:
        super().__init__(table, transport_kind, stream)
        if table.n_wheels > fp.MAX_WHEELS:
            raise InputError(f"the native protocol carries at most {fp.MAX_WHEELS} wheels, "
                             f"this robot has {table.n_wheels}", option="protocol",
                             fix="use a robot with fewer wheels or another protocol")
        self.base_id = int(stream.base_id)
        self.scale_radps_per_lsb = float(table.scale_radps_per_lsb)

    # ------------------------------------------------------------ helpers

    def to_lsb(self, wheel_radps: np.ndarray) -> np.ndarray:
        """rad/s at the wheel (m, n) -> int16 controller units, saturated (ramp values only shrink)."""
        lsb = np.rint(self.controller_units(wheel_radps) / self.scale_radps_per_lsb)
        return np.clip(lsb, fp.INT16_MIN, fp.INT16_MAX).astype(np.int16)

    def _encode(self, lsb: np.ndarray, seq0: int, flags: np.ndarray) -> Sequence[Tick]:
        """All ticks of ``lsb`` as one array of raw frames (CAN) or one buffer (serial)."""
        seq0 %= 65536
        if self.transport_kind == "serial":
            return SerialBufferTicks(*fp.encode_serial_buffer(lsb, seq0, flags))
        return CanRecordTicks(fp.encode_can_ticks(lsb, seq0, flags, base_id=self.base_id).records())

    # ------------------------------------------------------------ frames

    def table_ticks(self) -> Sequence[Tick]:
        lsb = self.table.payload_lsb()
        flags = np.full(lsb.shape[0], int(fp.Flag.ENABLE), dtype=np.uint8)
        flags[-1] |= int(fp.Flag.LAST)
        return self._encode(lsb, 0, flags)

    def queued_table_ticks(self) -> Sequence[Tick]:
        """The table as buffered rows (QUEUE | ENABLE, LAST on the final row), keyed by seq = row."""
        lsb = self.table.payload_lsb()
        flags = np.full(lsb.shape[0], int(fp.Flag.ENABLE | fp.Flag.QUEUE), dtype=np.uint8)
        flags[-1] |= int(fp.Flag.LAST)
        return self._encode(lsb, 0, flags)

    def control_tick(self, op: Any, seq: int = 0) -> Tick:
        """One CONTROL frame (CONFIG_A/B, PLAY, HOLD, CLEAR) as a tick of this link."""
        if self.transport_kind == "serial":
            return (fp.encode_serial_multiplexed(seq % 65536, op),)
        return (fp.can_frame_record(*fp.encode_can_frame(op, self.base_id)),)

    def ramp_ticks(self, from_row: int, ramp_wheel_radps: np.ndarray) -> list[Tick]:
        lsb = self.to_lsb(np.atleast_2d(ramp_wheel_radps))
        flags = np.full(lsb.shape[0], int(fp.Flag.ENABLE | fp.Flag.STOP), dtype=np.uint8)
        return list(self._encode(lsb, from_row + 1, flags))

    def stop_ticks(self, cause: StopCause, from_row: int, ramp_len: int) -> list[Tick]:
        reason = fp.StopReason(int(cause))
        seq0 = from_row + 1 + ramp_len
        if self.transport_kind == "serial":
            return [(fp.encode_serial_stop((seq0 + i) % 65536, reason),)
                    for i in range(STOP_REPEATS)]
        record = fp.can_frame_record(*fp.encode_can_stop(reason, base_id=self.base_id))
        return [(record,) for _ in range(STOP_REPEATS)]

    def bus_load(self, bitrate: int | None) -> float | None:
        if not bitrate:
            return None
        n, rate_hz = self.table.n_wheels, self.table.rate_hz
        if self.transport_kind == "serial":
            return float(fp.serial_load(n, rate_hz, bitrate).load)
        return float(fp.native_can_load(n, rate_hz, bitrate).load) + self.feedback_load(bitrate)

    def feedback_load(self, bitrate: int | None) -> float:
        """The load of the firmware's FEEDBACK frames on a CAN bus (``[stream] feedback_rate_hz``
        of them a second, a frame per bank of four wheels); 0 on serial, where they travel the
        other way, or without a bit rate."""
        rate_hz = float(getattr(self.stream, "feedback_rate_hz", 0.0))
        if self.transport_kind == "serial" or not bitrate or rate_hz <= 0:
            return 0.0
        banks = frames_per_tick(self.table.n_wheels)
        return float(fp.can_load((CAN_FEEDBACK_DLC,) * banks, rate_hz, bitrate).load)


CAN_FEEDBACK_DLC = 8


def feedback_source(adapter: NativeAdapter) -> FeedbackSource:
    """The registry's read-back slot: native FEEDBACK of the firmware, in rad/s at the wheel
    (the setpoints' scale, gear ratio and directions); read whenever it arrives."""
    from ..feedback.readers import FeedbackSource, NativeCanReader, native_message_speeds
    from ..feedback.units import native_conversion
    robot = adapter.table.robot
    conversion = native_conversion(adapter.scale_radps_per_lsb, robot.gear_ratio, robot.directions)
    rate_hz = float(getattr(adapter.stream, "feedback_rate_hz", 0.0))
    if adapter.transport_kind == "serial":
        return FeedbackSource("native FEEDBACK", messages=functools.partial(
            native_message_speeds, conversion=conversion), samples_per_s=rate_hz)
    banks = frames_per_tick(adapter.table.n_wheels)
    return FeedbackSource("native FEEDBACK", frames=NativeCanReader(conversion, adapter.base_id),
                          samples_per_s=rate_hz * banks)
