"""ODrive CANSimple (CONTROLLERS.md): Set_Input_Vel per axis and tick, in turns/s at the motor.

Arbitration id ``node_id << 5 | cmd`` (11-bit).  Start: Set_Controller_Mode
(velocity control, passthrough input) unless disabled, a zero-velocity tick,
Set_Axis_State CLOSED_LOOP_CONTROL unless ``start_state = "none"``, then
``state_delay_s`` of zero-velocity ticks so the axes are in closed loop before
row 0.  Every table and ramp tick sends one Set_Input_Vel per axis (float32
turns/s, torque feed-forward 0).  Stop: zero velocity and Set_Axis_State IDLE
(unless ``end_state = "none"``) in the first STOP tick, repeated.  The layout
is the one of ODrive's published ``odrive-cansimple.dbc`` (the tests decode our
frames with it through cantools).  ``[stream.odrive]``: :class:`OdriveConfig`.  The
axes' Get_Encoder_Estimates are read back while ``encoder_rate_hz`` > 0 (the registry's
``feedback``: :func:`feedback_source`), their Heartbeat axis errors too.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..protocolconf.common import MAX_FEEDBACK_RATE_HZ, can_bitrate, delay_s
from ..safestop import StopCause
from ..tableview import StreamTable
from ..tomltable import TomlTable
from .base import STOP_REPEATS, Tick
from .controller import ControllerAdapter, array_ticks, message, motor_revps

if TYPE_CHECKING:
    from ..feedback.readers import FeedbackSource

CMD_HEARTBEAT = 0x01
CMD_SET_AXIS_STATE = 0x07
CMD_GET_ENCODER_ESTIMATES = 0x09
CMD_SET_CONTROLLER_MODE = 0x0B
CMD_SET_INPUT_VEL = 0x0D
AXIS_STATE_IDLE = 1
AXIS_STATE_CLOSED_LOOP_CONTROL = 8
CONTROL_MODE_VELOCITY_CONTROL = 2
INPUT_MODE_PASSTHROUGH = 1
FRAME_DLC = 8  # every message of the DBC is 8 bytes
_TWO_U32 = struct.Struct("<II")


def arbitration_id(node_id: int, cmd: int) -> int:
    """CANSimple id of command ``cmd`` for ``node_id`` (0..63)."""
    return (node_id << 5) | cmd


def encode_input_vel(turns_per_s: np.ndarray) -> np.ndarray:
    """Set_Input_Vel payloads (m, n, 8) uint8: float32 LE velocity, float32 LE torque FF 0."""
    vel = np.ascontiguousarray(np.atleast_2d(turns_per_s), dtype="<f4")
    data = np.zeros(vel.shape + (FRAME_DLC,), dtype=np.uint8)
    data[..., :4] = vel.view(np.uint8).reshape(vel.shape + (4,))
    return data


@dataclass(frozen=True)
class OdriveConfig:
    """``[stream.odrive]``: ODrive CANSimple (streamer/protocols/CONTROLLERS.md)."""

    node_ids: tuple[int, ...] = ()          # default: wheel i -> node i
    start_state: str = "closed_loop"        # closed_loop | none
    end_state: str = "idle"                 # idle | none
    set_controller_mode: bool = True        # velocity control + passthrough input at the start
    state_delay_s: float = 0.05             # zero-velocity ticks after the state request
    bitrate: int = 250_000                  # assumed when the bus does not report its bit rate
    heartbeat_rate_hz: float = 10.0         # per axis, sent by the ODrive (counted in the load)
    encoder_rate_hz: float = 100.0          # Get_Encoder_Estimates per axis (counted in the load)
    # no effect any more (the estimates are read whenever encoder_rate_hz > 0); kept so that
    # older missions and tables load
    listen: bool = field(default=False, metadata={"table_omit_default": True})


def parse(t: TomlTable) -> OdriveConfig:
    """Read ``[stream.odrive]``; raises MissionError naming the key and the fix."""
    d = OdriveConfig()  # the defaults
    cfg = OdriveConfig(node_ids=t.int_list("node_ids", lo=0, hi=63),
                       start_state=t.choice("start_state", ("closed_loop", "none"), d.start_state),
                       end_state=t.choice("end_state", ("idle", "none"), d.end_state),
                       set_controller_mode=t.boolean("set_controller_mode", d.set_controller_mode),
                       state_delay_s=delay_s(t, "state_delay_s", d.state_delay_s),
                       bitrate=can_bitrate(t, d.bitrate),
                       heartbeat_rate_hz=t.number("heartbeat_rate_hz", d.heartbeat_rate_hz, nonneg=True,
                                                  max_abs=MAX_FEEDBACK_RATE_HZ,
                                                  unit="Hz"),
                       encoder_rate_hz=t.number("encoder_rate_hz", d.encoder_rate_hz, nonneg=True,
                                                unit="Hz", max_abs=MAX_FEEDBACK_RATE_HZ),
                       listen=t.boolean("listen", d.listen))
    t.finish()
    return cfg


class OdriveAdapter(ControllerAdapter):
    """ODrive CANSimple: one Set_Input_Vel per axis per tick."""

    name = "odrive"

    def __init__(self, table: StreamTable, transport_kind: str, stream: Any) -> None:
        super().__init__(table, transport_kind, stream)
        self.node_ids = self.wheel_ids()
        self.vel_ids = [arbitration_id(node, CMD_SET_INPUT_VEL) for node in self.node_ids]
        self._wheel_of = {node: i for i, node in enumerate(self.node_ids)}

    # ------------------------------------------------------------ frames

    def _per_axis(self, cmd: int, first: int, second: int = 0) -> Tick:
        data = _TWO_U32.pack(first, second)
        return tuple(message(arbitration_id(node, cmd), data) for node in self.node_ids)

    def _velocity_ticks(self, wheel_radps: np.ndarray) -> list[Tick]:
        return array_ticks(self.vel_ids, encode_input_vel(motor_revps(self, wheel_radps)))

    def _zero_tick(self) -> Tick:
        return self._velocity_ticks(np.zeros((1, self.table.n_wheels)))[0]

    def start_ticks(self) -> list[Tick]:
        cfg, ticks = self.config, []
        if cfg.set_controller_mode:
            ticks.append(self._per_axis(CMD_SET_CONTROLLER_MODE, CONTROL_MODE_VELOCITY_CONTROL,
                                        INPUT_MODE_PASSTHROUGH))
        ticks.append(self._zero_tick())  # input_vel is 0 before the axis is closed loop
        if cfg.start_state == "closed_loop":
            ticks.append(self._per_axis(CMD_SET_AXIS_STATE, AXIS_STATE_CLOSED_LOOP_CONTROL))
        ticks.extend([self._zero_tick()] * self.ticks_for(cfg.state_delay_s))
        return ticks

    def table_ticks(self) -> Sequence[Tick]:
        return self._velocity_ticks(self.table.wheel_radps)

    def ramp_ticks(self, from_row: int, ramp_wheel_radps: np.ndarray) -> list[Tick]:
        return self._velocity_ticks(ramp_wheel_radps)

    def stop_ticks(self, cause: StopCause, from_row: int, ramp_len: int) -> list[Tick]:
        tick = self._zero_tick()
        if self.config.end_state == "idle":
            tick += self._per_axis(CMD_SET_AXIS_STATE, AXIS_STATE_IDLE)
        return [tick] * STOP_REPEATS

    # ------------------------------------------------------------ read back

    def decode_status(self, msg: Any) -> tuple[int, str] | None:
        """(wheel, text) of a Heartbeat reporting an axis error, else None."""
        ident = msg.arbitration_id
        wheel = (None if msg.is_extended_id or ident & 0x1F != CMD_HEARTBEAT or len(msg.data) < 8
                 else self._wheel_of.get(ident >> 5))
        if wheel is None:
            return None
        axis_error, axis_state = _TWO_U32.unpack_from(msg.data, 0)
        if not axis_error:
            return None
        return wheel, (f"ODrive node {self.node_ids[wheel]}: axis error 0x{axis_error:08X}, "
                       f"state {axis_state & 0xFF}")

    # ------------------------------------------------------------ load

    def tick_dlcs(self) -> tuple[int, ...]:
        return (FRAME_DLC,) * self.table.n_wheels

    def feedback_dlcs_hz(self) -> Sequence[tuple[int, float]]:
        n, cfg = self.table.n_wheels, self.config
        return ((FRAME_DLC, n * cfg.heartbeat_rate_hz), (FRAME_DLC, n * cfg.encoder_rate_hz))


def feedback_source(adapter: OdriveAdapter) -> FeedbackSource:
    """The registry's read-back slot: Get_Encoder_Estimates of each axis in rad/s at the wheel
    (expected while ``encoder_rate_hz`` > 0), and the Heartbeats' axis errors."""
    from ..feedback.readers import FeedbackSource, OdriveReader
    from ..feedback.units import odrive_conversion
    robot, rate_hz = adapter.table.robot, float(adapter.config.encoder_rate_hz)
    reader = OdriveReader(odrive_conversion(robot.gear_ratio, robot.directions), adapter.node_ids)
    return FeedbackSource("odrive Get_Encoder_Estimates", frames=reader,
                          samples_per_s=rate_hz * adapter.table.n_wheels, expected=rate_hz > 0,
                          status=adapter.decode_status)
