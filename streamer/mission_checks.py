"""Checks across a mission's tables that can be made before anything is planned.

A mission that names a protocol is checked against it at load time (``plan``,
``plot`` and ``stream`` alike), so that a 9-wheel native mission or an id list
that does not match the wheels fails before the first frame, not at stream time:

* the native protocol carries 1..8 wheels;
* the id list of each ``[stream.<name>]`` table given (its registry entry's ``ids_key``:
  ``[stream.odrive] node_ids``, ``[stream.vesc] controller_ids``, ...) has one id per wheel;
* a native stream must feed the receiver's watchdog: its period must be at most
  half of ``WATCHDOG_MS``, so the rate is at least 2000 / WATCHDOG_MS Hz (100 Hz);
* the robot's sizes are those of a robot: 0.1 mm .. 1 km (a wheel radius of 1e-300 m
  would otherwise surface as an int16 payload of 300 digits, a base radius of 1e300 m
  as a rank-deficient wheel layout);
* the gear ratio is that of a gearbox (1e-3 .. 1e4) and the payload scale one a controller
  can use (1e-6 .. 10 rad/s per LSB): beyond them every setpoint rounds to 0 or overflows;
"""

from __future__ import annotations

from typing import Any

import firmware_protocol as fp

from .errors import MissionError
from .protocolconf import PROTOCOLS, ProtocolEntry, protocol_entry

MIN_NATIVE_RATE_HZ = 2000.0 / fp.WATCHDOG_MS
ROBOT_SIZE_RANGE_M = (1e-4, 1e3)
GEAR_RATIO_RANGE = (1e-3, 1e4)
SCALE_RANGE_RADPS_PER_LSB = (1e-6, 10.0)
ROBOT_SIZES = {"wheel_radius": "wheel_radius_m", "base_radius": "base_radius_m",
               "half_length": "half_length_m", "half_width": "half_width_m"}


def check_mission(mission: Any) -> None:
    """Raises :class:`MissionError` naming the field when the stream settings cannot fit
    the robot (see the module docstring)."""
    n = mission.robot.n_wheels
    stream, source = mission.stream, mission.source
    lo, hi = ROBOT_SIZE_RANGE_M
    for key, attr in ROBOT_SIZES.items():
        value = getattr(mission.robot, attr)
        if value is not None and not lo <= value <= hi:
            raise MissionError(f"{value:g} m is not the size of a robot: it must be in "
                               f"{lo:g}..{hi:g} m", source=source, field=f"robot.{key}",
                               fix="give it in m (the [robot] table is always in m)")
    lo, hi = GEAR_RATIO_RANGE
    if not lo <= mission.robot.gear_ratio <= hi:
        raise MissionError(f"{mission.robot.gear_ratio:g} is not a gear ratio: it must be in "
                           f"{lo:g}..{hi:g} motor turns per wheel turn", source=source,
                           field="robot.gear_ratio", fix="give motor turns per wheel turn, e.g. 1.0")
    lo, hi = SCALE_RANGE_RADPS_PER_LSB
    if not lo <= stream.scale_radps_per_lsb <= hi:
        raise MissionError(f"{stream.scale_radps_per_lsb:g} rad/s per LSB is out of range: it must "
                           f"be in {lo:g}..{hi:g} (at the extremes every setpoint overflows int16 "
                           "or rounds to 0)", source=source, field="stream.scale",
                           fix="use the controller's unit, e.g. scale = 0.01")
    if PROTOCOLS[stream.protocol].native_receiver and not 1 <= n <= fp.MAX_WHEELS:
        controllers = [f'"{name}"' for name, e in PROTOCOLS.items() if not e.native_receiver]
        raise MissionError(f"is {stream.protocol}, which carries 1..{fp.MAX_WHEELS} wheels; this "
                           f"{mission.robot.kind} robot has {n}", source=source,
                           field="stream.protocol",
                           fix=f"use a controller protocol (protocol = {', '.join(controllers[:-1])} "
                               f"or {controllers[-1]}) or at most {fp.MAX_WHEELS} wheels")
    for name, config in mission.protocols.items():
        _check_ids(PROTOCOLS[name], config, n, source)
    check_stream_rate(stream.protocol, stream.rate_hz, source=source, field="stream.rate_hz")


def _check_ids(entry: ProtocolEntry, config: Any, n: int, source: str) -> None:
    """The protocol's id list (its entry's ``ids_key``), when given, has one id per wheel."""
    key = entry.ids_key
    ids = tuple(getattr(config, key)) if key is not None else ()
    if ids and len(ids) != n:
        example = list(range(entry.first_id, entry.first_id + n))
        raise MissionError(f"lists {len(ids)} ids for the {n} wheels of this robot",
                           source=source, field=f"stream.{entry.name}.{key}",
                           fix=f"give one id per wheel in wheel order, e.g. {key} = {example}")


def check_stream_rate(protocol: str, rate_hz: float, *, source: str, field: str) -> None:
    """Raises :class:`MissionError` if a ``protocol`` stream at ``rate_hz`` cannot feed the
    native watchdog (``field`` is the key or option that set the rate)."""
    if protocol_entry(protocol).native_receiver and rate_hz < MIN_NATIVE_RATE_HZ:
        raise MissionError(
            f"{rate_hz:g} Hz is too slow for the native protocol: its receiver's watchdog "
            f"trips after {fp.WATCHDOG_MS} ms without a tick, so the rate must be at least "
            f"{MIN_NATIVE_RATE_HZ:g} Hz", source=source, field=field,
            fix=f"use a rate of at least {MIN_NATIVE_RATE_HZ:g} Hz (e.g. 1000), or set [stream] "
                "protocol to the controller the table is for")
