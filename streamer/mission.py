"""Mission file (TOML; every key: streamer/MISSION.md): parse, convert to SI once, validate.

Everything downstream of :func:`load_mission` is SI (m, s, rad).  Every problem
is a :class:`~streamer.errors.MissionError` naming the file, the field and the
fix; unknown keys are errors so that a typo never becomes a silent default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from firmware_protocol import MAX_BASE_ID
from firmware_protocol.definition import DEFAULT_FEEDBACK_HZ

from .errors import MissionError
from .fileio import check_input
from .mission_checks import check_mission
from .protocolconf import PROTOCOLS, protocol_config
from .protocolconf.common import MAX_FEEDBACK_RATE_HZ
from .robots import ROBOTS, RobotConfig
from .tomltable import TomlTable

LENGTH_UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
ANGLE_UNITS_RAD = {"rad": 1.0, "deg": math.pi / 180.0}
POSTURE_METHODS = ("paper", "cycloidal", "quintic")  # the posture laws of streamer.planner.posture
# [path] speed: the speed laws of streamer.planner (velocity.SpeedProfile, fastest.FastestSpeed)
SPEED_LAWS = ("paper", "fastest")
# the posture a "fastest" mission gets when it names none ("paper" is a law in time)
FASTEST_DEFAULT_POSTURE = "cycloidal"
MAX_RATE_HZ = 20_000.0
# Below 1 Hz a table row is more than a second from the next: no longer a trajectory.
MIN_RATE_HZ = 1.0
# Magnitudes past which a number is a typo, not a mission (SI).  They keep every
# product the planner forms (squares, fifth powers of T) far inside float64.
MAX_COORD_M = 1e6          # 1000 km from the origin
MAX_SPEED_MPS = 1e3        # 3600 km/h along the path
MAX_ANGLE_RAD = 1e6        # headings and postures (~160 000 turns)
MAX_OMEGA_RADPS = 1e4      # ~1600 turns per second
MAX_D = 1e3                # control points 1000 chords away from the waypoint
MAX_MISSION_BYTES = 16 * 2**20  # ~100 000 waypoints; a larger file is not a mission
DEFAULT_D = 1.0 / 3.0


@dataclass(frozen=True)
class Waypoint:
    """One waypoint in SI: position, path speed, velocity direction, posture."""

    x_m: float
    y_m: float
    speed_mps: float  # inf: no bound (an interior waypoint of a "fastest" mission without v)
    heading_rad: float
    theta_rad: float = 0.0
    omega_radps: float = 0.0
    d1: float | None = None  # per-segment override for the segment starting here
    d2: float | None = None


@dataclass(frozen=True)
class PathConfig:
    d1: float = DEFAULT_D
    d2: float = DEFAULT_D
    posture: str = "paper"
    scale_time: bool = False
    speed: str = "paper"   # one of SPEED_LAWS


@dataclass(frozen=True)
class StreamConfig:
    """``[stream]``, with the config of the chosen protocol's ``[stream.<protocol>]`` table
    (its registry entry's config class; None: the protocol has none, or its defaults apply)."""

    rate_hz: float = 1000.0
    protocol: str = "native"
    base_id: int = 0x100
    scale_radps_per_lsb: float = 0.01
    config: Any = None
    # native: FEEDBACK frames a second the firmware sends (counted in the CAN bus load); a key
    # added after tables were written: a table without it reads as the default
    feedback_rate_hz: float = field(default=DEFAULT_FEEDBACK_HZ,
                                    metadata={"table_omit_default": True})

    def with_protocol(self, protocol: str, tables: Mapping[str, Any] | None = None) -> "StreamConfig":
        """These settings for ``protocol``: its config from ``tables`` (the mission's parsed
        ``[stream.<name>]`` tables), this one's if it is already that protocol's, else its
        defaults.  Raises :class:`InputError` for an unknown protocol."""
        config = (tables or {}).get(protocol, self.config if protocol == self.protocol else None)
        return dataclasses.replace(self, protocol=protocol,
                                   config=protocol_config(protocol, config))


@dataclass(frozen=True)
class Mission:
    source: str
    sha256: str
    path: PathConfig
    robot: RobotConfig
    stream: StreamConfig
    waypoints: tuple[Waypoint, ...]
    protocols: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # [stream.<name>] given

    def segment_d(self, i: int) -> tuple[float, float]:
        """Scale factors (D1, D2) of segment i (waypoint i -> i+1)."""
        wp = self.waypoints[i]
        return (wp.d1 if wp.d1 is not None else self.path.d1,
                wp.d2 if wp.d2 is not None else self.path.d2)


# --------------------------------------------------------------------------- reading


def _parse_units(root: TomlTable) -> tuple[float, float]:
    units = root.sub("units")
    length = units.choice("length", LENGTH_UNITS_M, "m")
    angle = units.choice("angle", ANGLE_UNITS_RAD, "rad")
    units.finish()
    return LENGTH_UNITS_M[length], ANGLE_UNITS_RAD[angle]


def _parse_path(root: TomlTable) -> PathConfig:
    path = root.sub("path")
    speed = path.choice("speed", SPEED_LAWS, "paper")
    fastest = speed == "fastest"
    cfg = PathConfig(
        d1=path.number("d1", DEFAULT_D, positive=True, max_abs=MAX_D),
        d2=path.number("d2", DEFAULT_D, positive=True, max_abs=MAX_D),
        posture=path.choice("posture", POSTURE_METHODS, FASTEST_DEFAULT_POSTURE if fastest else "paper"),
        scale_time=path.boolean("scale_time", False),
        speed=speed,
    )
    if fastest and cfg.posture == "paper":
        raise path.error("posture", 'posture = "paper" is a law in time (Eq. 25-34) and cannot follow '
                         'speed = "fastest", whose posture is a function of the position along the path',
                         fix='set [path] posture = "cycloidal" or "quintic", or [path] speed = "paper"')
    path.finish()
    return cfg


def _parse_waypoint(wp: TomlTable, m_per: float, rad_per: float, v_required: bool = True) -> Waypoint:
    num = wp.number
    length = {v: k for k, v in LENGTH_UNITS_M.items()}.get(m_per, "m")
    angle = {v: k for k, v in ANGLE_UNITS_RAD.items()}.get(rad_per, "rad")
    x = num("x", required=True, max_abs=MAX_COORD_M / m_per, unit=length) * m_per
    y = num("y", required=True, max_abs=MAX_COORD_M / m_per, unit=length) * m_per
    v = num("v", None, required=v_required, nonneg=True, max_abs=MAX_SPEED_MPS / m_per,
            unit=f"{length}/s")
    return Waypoint(
        x_m=x,
        y_m=y,
        speed_mps=math.inf if v is None else v * m_per,
        heading_rad=num("heading", required=True, max_abs=MAX_ANGLE_RAD / rad_per, unit=angle) * rad_per,
        theta_rad=num("theta", 0.0, max_abs=MAX_ANGLE_RAD / rad_per, unit=angle) * rad_per,
        omega_radps=num("omega", 0.0, max_abs=MAX_OMEGA_RADPS / rad_per, unit=f"{angle}/s") * rad_per,
        d1=num("d1", None, positive=True, max_abs=MAX_D),
        d2=num("d2", None, positive=True, max_abs=MAX_D),
    )


def _parse_waypoints(root: TomlTable, m_per: float, rad_per: float,
                     path: PathConfig) -> tuple[Waypoint, ...]:
    raw = root.raw("waypoints", required=True)
    if not isinstance(raw, list) or len(raw) < 2:
        count = len(raw) if isinstance(raw, list) else 0
        raise MissionError(f"needs at least two waypoints, found {count}", source=root.source,
                           field="waypoints", fix="add [[waypoints]] tables, one per point")
    points = []
    fastest = path.speed == "fastest"
    for i, item in enumerate(raw):
        wp = TomlTable(root.source, f"waypoints[{i}]", item)
        # "fastest": an interior v is an upper bound, and may be left out (no bound)
        points.append(_parse_waypoint(wp, m_per, rad_per,
                                      v_required=not fastest or i in (0, len(raw) - 1)))
        wp.finish()
    for key in ("d1", "d2"):
        if getattr(points[-1], key) is not None:
            raise MissionError("sets the scale factor of the segment that starts at this waypoint, "
                               "and the last waypoint starts none", source=root.source,
                               field=f"waypoints[{len(points) - 1}].{key}",
                               fix="put it on the waypoint where its segment starts, or remove it")
    _check_segments(root.source, points, path.speed)
    return tuple(points)


def _check_segments(source: str, points: list[Waypoint], speed: str) -> None:
    for i, (a, b) in enumerate(zip(points, points[1:])):
        if math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) <= 1e-9:
            raise MissionError(f"is at the same place as waypoints[{i}]", source=source,
                               field=f"waypoints[{i + 1}]",
                               fix="remove the duplicate or move it; a segment needs length > 0")
        if speed == "paper" and a.speed_mps + b.speed_mps <= 0:
            raise MissionError(
                f"segment {i} (waypoints[{i}] -> waypoints[{i + 1}]) starts and ends at v = 0, so "
                "its duration T = 2S/(v_s + v_g) of the paper's Eq. (21) is undefined",
                source=source, field=f"waypoints[{i + 1}].v",
                fix='set [path] speed = "fastest" (the fastest speed the wheel limits allow; it plans '
                    "rest to rest), or give one of the two waypoints a speed > 0")
    if speed == "fastest":
        for j, wp in enumerate(points):
            if wp.omega_radps != 0.0 and not 0.0 < wp.speed_mps < math.inf:
                raise MissionError(
                    'with speed = "fastest" the posture follows the position along the path, so a '
                    "turn rate omega needs the speed v it is meant at (the posture turns omega / v "
                    f"per unit of length there), and this waypoint's v is "
                    f"{'not given' if wp.speed_mps == math.inf else '0'}",
                    source=source, field=f"waypoints[{j}].omega",
                    fix="give the waypoint a v > 0, or set omega = 0")


def _resolve_directions(robot: TomlTable, n: int) -> tuple[int, ...]:
    raw = robot.raw("directions", [1] * n)
    if (not isinstance(raw, list) or len(raw) != n
            or any(isinstance(d, bool) or d not in (1, -1) for d in raw)):
        raise robot.error("directions", f"must be a list of {n} items, each 1 or -1, not {raw!r}",
                          fix=f"write directions = {[1] * n}")
    return tuple(int(d) for d in raw)


def _parse_robot(root: TomlTable) -> RobotConfig:
    robot = root.sub("robot")
    if not root.has("robot"):
        raise MissionError("is missing", source=root.source, field="robot",
                           fix='add a [robot] table with kind, wheel_radius, max_wheel_speed, max_wheel_accel')
    kind = ROBOTS[robot.choice("kind", ROBOTS, "", required=True)]
    geometry = kind.parse(robot)
    cfg = RobotConfig(
        kind=kind.name,
        wheel_radius_m=robot.number("wheel_radius", required=True, positive=True, unit="m"),
        max_wheel_speed_radps=robot.number("max_wheel_speed", required=True, positive=True, unit="rad/s"),
        max_wheel_accel_radps2=robot.number("max_wheel_accel", required=True, positive=True, unit="rad/s^2"),
        gear_ratio=robot.number("gear_ratio", 1.0, positive=True),
        max_wheel_jerk_radps3=robot.number("max_wheel_jerk", None, positive=True, unit="rad/s^3"),
        **geometry,
    )
    cfg = dataclasses.replace(cfg, directions=_resolve_directions(robot, cfg.n_wheels))
    robot.finish()
    return cfg


def _parse_stream(root: TomlTable) -> tuple[StreamConfig, dict[str, Any]]:
    """``[stream]`` and the config of each ``[stream.<name>]`` table given (every one is
    checked, the chosen protocol's is kept in the StreamConfig)."""
    s = root.sub("stream")
    rate = s.number("rate_hz", 1000.0, unit="Hz")
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise s.error("rate_hz", f"must be in {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz, not {rate:g} "
                      "(below 1 Hz the rows are more than a second apart)",
                      fix="use a rate such as 1000")
    cfg = StreamConfig(
        rate_hz=rate,
        protocol=s.choice("protocol", PROTOCOLS, "native"),
        base_id=s.integer("base_id", 0x100, lo=0, hi=MAX_BASE_ID),
        scale_radps_per_lsb=s.number("scale", 0.01, positive=True, unit="rad/s per LSB"),
        feedback_rate_hz=s.number("feedback_rate_hz", DEFAULT_FEEDBACK_HZ, nonneg=True,
                                  unit="Hz", max_abs=MAX_FEEDBACK_RATE_HZ),
    )
    with_table = [name for name, entry in PROTOCOLS.items() if entry.parse is not None]
    s.used.update(with_table)  # known keys, read below only when given (a module each)
    tables = {name: PROTOCOLS[name].parse_table(s.sub(name)) for name in with_table if s.has(name)}
    s.finish()
    return cfg.with_protocol(cfg.protocol, tables), tables


def parse_mission(data: bytes, source: str = "<mission>") -> Mission:
    """Parse mission TOML bytes into an SI :class:`Mission`.

    Raises :class:`MissionError` (one line: source, field, fix) on any problem.
    """
    try:
        doc = tomllib.loads(data.decode("utf-8-sig"))  # a BOM (as Notepad saves) is fine
    except UnicodeDecodeError as err:
        raise MissionError(f"is not UTF-8 text ({err.reason} at byte {err.start})", source=source,
                           fix="save the mission file as UTF-8") from err
    except tomllib.TOMLDecodeError as err:
        raise MissionError(f"is not valid TOML: {err}", source=source,
                           fix="correct the TOML syntax at the position given") from err
    except RecursionError:  # 3000 nested arrays or inline tables: the parser's stack runs out
        raise MissionError("nests arrays or inline tables deeper than the TOML parser can "
                           "follow (hundreds of levels; a mission needs three at most)",
                           source=source,
                           fix="write the values as numbers, strings and flat lists") from None
    root = TomlTable(source, "", doc)
    m_per, rad_per = _parse_units(root)
    path, robot = _parse_path(root), _parse_robot(root)
    stream, protocols = _parse_stream(root)
    mission = Mission(
        source=source,
        sha256=hashlib.sha256(data).hexdigest(),
        path=path,
        robot=robot,
        stream=stream,
        waypoints=_parse_waypoints(root, m_per, rad_per, path),
        protocols=protocols,
    )
    root.finish()
    check_mission(mission)
    return mission


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file (a regular file); see :func:`parse_mission`."""
    check_input(path, "mission", MissionError)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_MISSION_BYTES + 1)  # /dev/zero is not a mission: never read it all
    except OSError as err:
        raise MissionError(f"cannot be read: {err.strerror}", source=str(path),
                           fix="check the path") from err
    if len(data) > MAX_MISSION_BYTES:
        raise MissionError(f"is larger than {MAX_MISSION_BYTES // 2**20} MiB, which no mission "
                           "file is", source=str(path), fix="check the path: give a mission (TOML)")
    return parse_mission(data, source=str(path))
