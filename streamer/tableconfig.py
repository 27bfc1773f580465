"""The robot, stream and segment settings a table file carries, checked as a mission's are.

A table's meta is JSON anyone can edit; :func:`streamer.tablefile.config_from_json` checks its
types, this module its values, so that an edited ``wheel_radius_m = 0`` or ``kind = "tank"`` is a
:class:`TableError` naming the meta field, not a division by zero in ``info`` or a traceback when
the dry run builds its kinematics.  The rules are the mission file's (``streamer.mission``,
``streamer.mission_checks``); the CRC-32 only covers the payload, not these.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from firmware_protocol import MAX_BASE_ID

from .errors import TableError
from .kinematics import Kinematics
from .mission import MAX_RATE_HZ, MIN_RATE_HZ, RobotConfig, StreamConfig
from .mission_checks import GEAR_RATIO_RANGE, ROBOT_SIZE_RANGE_M, SCALE_RANGE_RADPS_PER_LSB
from .robots import ROBOTS
from .protocolconf import PROTOCOLS
from .protocolconf.common import MAX_FEEDBACK_RATE_HZ

FIX = "regenerate it with `omnistream plan MISSION.toml -o TABLE.npz`"


def _bad(source: str, field: str, message: str) -> TableError:
    return TableError(message, source=source, field=f"meta.{field}", fix=FIX)


def _in_range(value: Any, lo: float, hi: float) -> bool:
    return value is not None and math.isfinite(value) and lo <= value <= hi


def check_robot(robot: RobotConfig, source: str) -> None:
    """The robot of a table: a kind, positive limits, sizes of a robot, the kind's geometry, one
    direction per wheel, a wheel layout that can drive x, y and rotation."""
    if robot.kind not in ROBOTS:
        raise _bad(source, "robot.kind", f"is {robot.kind!r}, not one of {', '.join(ROBOTS)}")
    kind = ROBOTS[robot.kind]
    for name in ("max_wheel_speed_radps", "max_wheel_accel_radps2"):
        if not _in_range(getattr(robot, name), 1e-300, math.inf):
            raise _bad(source, f"robot.{name}", f"must be a finite number > 0, not "
                       f"{getattr(robot, name)!r}")
    for name in ("wheel_radius_m", *kind.sizes):
        if not _in_range(getattr(robot, name), *ROBOT_SIZE_RANGE_M):
            lo, hi = ROBOT_SIZE_RANGE_M
            raise _bad(source, f"robot.{name}", f"is {getattr(robot, name)!r}, not a size of a "
                       f"robot ({lo:g}..{hi:g} m)")
    if not _in_range(robot.gear_ratio, *GEAR_RATIO_RANGE):
        raise _bad(source, "robot.gear_ratio", f"is {robot.gear_ratio!r}, not in "
                   f"{GEAR_RATIO_RANGE[0]:g}..{GEAR_RATIO_RANGE[1]:g}")
    if (wrong := kind.check(robot)) is not None:
        raise _bad(source, f"robot.{wrong[0]}", wrong[1])
    if len(robot.directions) != robot.n_wheels or any(d not in (1, -1) for d in robot.directions):
        raise _bad(source, "robot.directions", f"must be {robot.n_wheels} items of 1 or -1, not "
                   f"{list(robot.directions)}")
    try:
        Kinematics.from_robot(robot)
    except ValueError as err:
        raise _bad(source, "robot.wheel_angles_rad", str(err)) from None


def check_stream(stream: StreamConfig, source: str) -> None:
    """The stream settings of a table: a rate, a known protocol, a base id, a payload scale."""
    if not _in_range(stream.rate_hz, MIN_RATE_HZ, MAX_RATE_HZ):
        raise _bad(source, "stream.rate_hz", f"is {stream.rate_hz!r}, not in "
                   f"{MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz")
    if stream.protocol not in PROTOCOLS:
        raise _bad(source, "stream.protocol", f"is {stream.protocol!r}, not one of "
                   f"{', '.join(PROTOCOLS)}")
    if not 0 <= stream.base_id <= MAX_BASE_ID:
        raise _bad(source, "stream.base_id", f"is {stream.base_id!r}, not in 0..{MAX_BASE_ID}")
    if not _in_range(stream.scale_radps_per_lsb, *SCALE_RANGE_RADPS_PER_LSB):
        raise _bad(source, "stream.scale_radps_per_lsb", f"is {stream.scale_radps_per_lsb!r}, "
                   "not a payload scale")
    if not _in_range(stream.feedback_rate_hz, 0.0, MAX_FEEDBACK_RATE_HZ):
        raise _bad(source, "stream.feedback_rate_hz", f"is {stream.feedback_rate_hz!r}, not in "
                   f"0..{MAX_FEEDBACK_RATE_HZ:g} Hz")


def check_segments(segments: Sequence[Any], source: str) -> None:
    """Each segment starts at a finite time >= 0 and lasts a finite time >= 0 over a finite
    length >= 0, stretched by a factor > 0."""
    for i, seg in enumerate(segments):
        for name, lo in (("t0_s", 0.0), ("duration_s", 0.0), ("length_m", 0.0),
                         ("time_scale", 1e-300)):
            value = getattr(seg, name)
            if not _in_range(value, lo, math.inf):
                raise _bad(source, f"segments[{i}].{name}", f"is {value!r}, not a finite number "
                           f">= {lo:g}")
