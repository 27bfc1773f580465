"""VESC CAN (CONTROLLERS.md): CAN_PACKET_SET_RPM per controller and tick, in ERPM.

Extended (29-bit) id ``controller_id | (command << 8)``; payload a big-endian
int32 (VESC's ``buffer_append_int32``).  ERPM = motor rpm x pole pairs, where
motor rpm = wheel rad/s x gear ratio x direction x 60 / 2 pi.  No start
sequence (a VESC follows SET_RPM as soon as it arrives).  Stop: after the ramp
to 0 ERPM, ``end_state`` "release" sends CAN_PACKET_SET_CURRENT 0 (motor
released), "brake" CAN_PACKET_SET_CURRENT_BRAKE with ``brake_current_a``,
"none" keeps SET_RPM 0; the STOP tick is repeated.  ``[stream.vesc]``:
:class:`VescConfig`.  The controllers' CAN_PACKET_STATUS is read back while
``status_rate_hz`` > 0 (the registry's ``feedback``: :func:`feedback_source`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..protocolconf.common import MAX_FEEDBACK_RATE_HZ, can_bitrate
from ..safestop import StopCause
from ..tableview import StreamTable
from ..tomltable import TomlTable
from .base import STOP_REPEATS, Tick
from .controller import ControllerAdapter, array_ticks, message, motor_revps

if TYPE_CHECKING:
    from ..feedback.readers import FeedbackSource

# CAN_PACKET_ID values of the VESC firmware (vedderb/bldc documentation/comm_can.md)
CAN_PACKET_SET_CURRENT = 1
CAN_PACKET_SET_CURRENT_BRAKE = 2
CAN_PACKET_SET_RPM = 3
CAN_PACKET_STATUS = 9
CURRENT_SCALE = 1000.0  # SET_CURRENT / SET_CURRENT_BRAKE: mA on the wire
FRAME_DLC = 4
STATUS_DLC = 8
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def arbitration_id(controller_id: int, packet: int) -> int:
    """Extended id of ``packet`` for ``controller_id`` (0..255)."""
    return controller_id | (packet << 8)


def erpm(motor_revps: np.ndarray, pole_pairs: int) -> np.ndarray:
    """Motor rev/s -> electrical rpm, rounded to int32 (saturated)."""
    value = np.rint(np.asarray(motor_revps, dtype=np.float64) * 60.0 * pole_pairs)
    return np.clip(value, INT32_MIN, INT32_MAX).astype(np.int32)


def encode_int32_be(values: np.ndarray) -> np.ndarray:
    """(m, n) int32 -> (m, n, 4) uint8 payloads, big-endian."""
    be = np.ascontiguousarray(np.atleast_2d(values), dtype=">i4")
    return be.view(np.uint8).reshape(be.shape + (4,))


@dataclass(frozen=True)
class VescConfig:
    """``[stream.vesc]``: VESC CAN (streamer/protocols/CONTROLLERS.md)."""

    controller_ids: tuple[int, ...] = ()    # default: wheel i -> controller i
    pole_pairs: int = 7
    end_state: str = "release"              # release | brake | none
    brake_current_a: float = 0.0            # for end_state = "brake" (required there)
    bitrate: int = 500_000                  # assumed when the bus does not report its bit rate
    status_rate_hz: float = 50.0            # CAN_PACKET_STATUS per controller (counted in the load)
    # no effect any more (STATUS is read whenever status_rate_hz > 0); kept so that older
    # missions and tables load
    listen: bool = field(default=False, metadata={"table_omit_default": True})


MAX_BRAKE_CURRENT_A = 1000.0  # sent as int32 mA; no VESC brakes harder than this


def parse(t: TomlTable) -> VescConfig:
    """Read ``[stream.vesc]``; raises MissionError naming the key and the fix."""
    d = VescConfig()  # the defaults
    end_state = t.choice("end_state", ("release", "brake", "none"), d.end_state)
    brake_a = t.number("brake_current_a", d.brake_current_a, nonneg=True, unit="A",
                       max_abs=MAX_BRAKE_CURRENT_A)
    if end_state == "brake" and brake_a <= 0:
        raise t.error("brake_current_a", 'must be > 0 with end_state = "brake"',
                      fix="set brake_current_a = the braking current in A, e.g. 5.0")
    cfg = VescConfig(controller_ids=t.int_list("controller_ids", lo=0, hi=255),
                     pole_pairs=t.integer("pole_pairs", d.pole_pairs, lo=1, hi=100),
                     end_state=end_state, brake_current_a=brake_a,
                     bitrate=can_bitrate(t, d.bitrate),
                     status_rate_hz=t.number("status_rate_hz", d.status_rate_hz, nonneg=True,
                                             unit="Hz", max_abs=MAX_FEEDBACK_RATE_HZ),
                     listen=t.boolean("listen", d.listen))
    t.finish()
    return cfg


class VescAdapter(ControllerAdapter):
    """VESC: one CAN_PACKET_SET_RPM per controller per tick."""

    name = "vesc"
    extended_id = True

    def __init__(self, table: StreamTable, transport_kind: str, stream: Any) -> None:
        super().__init__(table, transport_kind, stream)
        self.controller_ids = self.wheel_ids()
        self.rpm_ids = [arbitration_id(c, CAN_PACKET_SET_RPM) for c in self.controller_ids]

    def erpm_of(self, wheel_radps: np.ndarray) -> np.ndarray:
        """rad/s at the wheel (m, n) -> ERPM (m, n) int32 as sent."""
        return erpm(motor_revps(self, wheel_radps), self.config.pole_pairs)

    def _rpm_ticks(self, wheel_radps: np.ndarray) -> list[Tick]:
        return array_ticks(self.rpm_ids, encode_int32_be(self.erpm_of(wheel_radps)), extended=True)

    def _per_controller(self, packet: int, value: int) -> Tick:
        data = encode_int32_be(np.array([[value]]))[0, 0].tobytes()
        return tuple(message(arbitration_id(c, packet), data, extended=True)
                     for c in self.controller_ids)

    def table_ticks(self) -> Sequence[Tick]:
        return self._rpm_ticks(self.table.wheel_radps)

    def ramp_ticks(self, from_row: int, ramp_wheel_radps: np.ndarray) -> list[Tick]:
        return self._rpm_ticks(ramp_wheel_radps)

    def stop_ticks(self, cause: StopCause, from_row: int, ramp_len: int) -> list[Tick]:
        end = self.config.end_state
        if end == "release":
            tick = self._per_controller(CAN_PACKET_SET_CURRENT, 0)
        elif end == "brake":
            milliamps = int(round(self.config.brake_current_a * CURRENT_SCALE))
            tick = self._per_controller(CAN_PACKET_SET_CURRENT_BRAKE, milliamps)
        else:
            tick = self._per_controller(CAN_PACKET_SET_RPM, 0)
        return [tick] * STOP_REPEATS

    def tick_dlcs(self) -> tuple[int, ...]:
        return (FRAME_DLC,) * self.table.n_wheels

    def feedback_dlcs_hz(self) -> Sequence[tuple[int, float]]:
        return ((STATUS_DLC, self.table.n_wheels * self.config.status_rate_hz),)


def feedback_source(adapter: VescAdapter) -> FeedbackSource:
    """The registry's read-back slot: the ERPM of each controller's CAN_PACKET_STATUS in rad/s
    at the wheel (expected while ``status_rate_hz`` > 0)."""
    from ..feedback.readers import FeedbackSource, VescReader
    from ..feedback.units import vesc_conversion
    robot, cfg = adapter.table.robot, adapter.config
    conversion = vesc_conversion(cfg.pole_pairs, robot.gear_ratio, robot.directions)
    return FeedbackSource("vesc CAN_PACKET_STATUS",
                          frames=VescReader(conversion, adapter.controller_ids),
                          samples_per_s=cfg.status_rate_hz * adapter.table.n_wheels,
                          expected=cfg.status_rate_hz > 0)
