"""Mission file (TOML; every key: streamer/MISSION.md): parse, convert to SI once, validate.

Everything downstream of :func:`load_mission` is SI (m, s, rad).  Every problem
is a :class:`~streamer.errors.MissionError` naming the file, the field and the
fix; unknown keys are errors so that a typo never becomes a silent default.
"""

from __future__ import annotations

import hashlib
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from firmware_protocol import MAX_BASE_ID

from .errors import MissionError

LENGTH_UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
ANGLE_UNITS_RAD = {"rad": 1.0, "deg": math.pi / 180.0}
ROBOT_KINDS = ("omni3", "omni4", "mecanum", "omni")
POSTURE_METHODS = ("paper", "cycloidal", "quintic")
PROTOCOLS = ("native", "odrive", "vesc", "canopen")
MAX_RATE_HZ = 20_000.0
DEFAULT_D = 1.0 / 3.0
DEFAULT_WHEEL_OFFSET_DEG = {"omni3": 90.0, "omni4": 45.0, "omni": 0.0}


@dataclass(frozen=True)
class Waypoint:
    """One waypoint in SI: position, path speed, velocity direction, posture."""

    x_m: float
    y_m: float
    speed_mps: float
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


@dataclass(frozen=True)
class RobotConfig:
    """Robot geometry and limits; angles in rad, lengths in m, speeds at the wheel."""

    kind: str
    wheel_radius_m: float
    max_wheel_speed_radps: float
    max_wheel_accel_radps2: float
    base_radius_m: float | None = None
    wheel_angles_rad: tuple[float, ...] = ()  # resolved for omni kinds
    half_length_m: float | None = None
    half_width_m: float | None = None
    gear_ratio: float = 1.0
    directions: tuple[int, ...] = ()  # resolved: one +1/-1 per wheel

    @property
    def n_wheels(self) -> int:
        return 4 if self.kind == "mecanum" else len(self.wheel_angles_rad)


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
    listen: bool = False                    # read them back: tracking error, axis errors


@dataclass(frozen=True)
class VescConfig:
    """``[stream.vesc]``: VESC CAN (streamer/protocols/CONTROLLERS.md)."""

    controller_ids: tuple[int, ...] = ()    # default: wheel i -> controller i
    pole_pairs: int = 7
    end_state: str = "release"              # release | brake | none
    brake_current_a: float = 0.0            # for end_state = "brake" (required there)
    bitrate: int = 500_000                  # assumed when the bus does not report its bit rate
    status_rate_hz: float = 50.0            # CAN_PACKET_STATUS per controller (counted in the load)
    listen: bool = False                    # read STATUS back: tracking error


@dataclass(frozen=True)
class CanopenConfig:
    """``[stream.canopen]``: CiA 402 velocity over CANopen (streamer/protocols/CONTROLLERS.md)."""

    node_ids: tuple[int, ...] = ()          # default: wheel i -> node i + 1
    velocity_unit: str = "rpm"              # rpm | counts_per_s
    counts_per_rev: int = 4096
    rpdo_cob_id_base: int = 0x200
    sync_id: int = 0x080
    operation_mode: str = "csv"             # csv (9) | pv (3) | none: 0x6060 written at the start
    end_state: str = "quick_stop"           # quick_stop | disable | none
    state_delay_s: float = 0.02             # ticks between controlword steps
    heartbeat_node_id: int = 0              # our heartbeat producer id (0: no heartbeat)
    heartbeat_period_s: float = 0.05
    bitrate: int = 500_000                  # assumed when the bus does not report its bit rate


@dataclass(frozen=True)
class StreamConfig:
    rate_hz: float = 1000.0
    protocol: str = "native"
    base_id: int = 0x100
    scale_radps_per_lsb: float = 0.01
    odrive: OdriveConfig = OdriveConfig()
    vesc: VescConfig = VescConfig()
    canopen: CanopenConfig = CanopenConfig()


@dataclass(frozen=True)
class Mission:
    source: str
    sha256: str
    path: PathConfig
    robot: RobotConfig
    stream: StreamConfig
    waypoints: tuple[Waypoint, ...]

    def segment_d(self, i: int) -> tuple[float, float]:
        """Scale factors (D1, D2) of segment i (waypoint i -> i+1)."""
        wp = self.waypoints[i]
        return (wp.d1 if wp.d1 is not None else self.path.d1,
                wp.d2 if wp.d2 is not None else self.path.d2)


# --------------------------------------------------------------------------- reading


class _Table:
    """A TOML table being read: tracks the keys used so leftovers are errors."""

    def __init__(self, source: str, name: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise MissionError("must be a table", source=source, field=name,
                               fix=f"write it as [{name}] with key = value lines")
        self.source, self.name, self.data = source, name, data
        self.used: set[str] = set()

    def _field(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def error(self, key: str, message: str, fix: str) -> MissionError:
        return MissionError(message, source=self.source, field=self._field(key), fix=fix)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = None, required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise self.error(key, "is missing", f"add {key} = ... to [{self.name}]"
                                 if self.name else f"add {key} = ...")
            return default
        return self.data[key]

    def number(self, key: str, default: float | None = None, *, required: bool = False,
               positive: bool = False, nonneg: bool = False, unit: str = "") -> float | None:
        value = self.raw(key, default, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, not {value!r}",
                             f"write a plain number{' in ' + unit if unit else ''}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, not {value}", "write a finite number")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, not {value:g}", "use a positive value")
        if nonneg and value < 0:
            raise self.error(key, f"must be >= 0, not {value:g}", "use zero or a positive value")
        return value

    def integer(self, key: str, default: int, *, lo: int, hi: int) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, not {value!r}", "write a whole number")
        if not lo <= value <= hi:
            raise self.error(key, f"must be in {lo}..{hi}, not {value}", f"use {lo}..{hi}")
        return value

    def int_list(self, key: str, *, lo: int, hi: int) -> tuple[int, ...]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of integers, not {value!r}",
                             "write it as [a, b, c]")
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int) or not lo <= item <= hi:
                raise self.error(key, f"has {item!r}; every item must be an integer in {lo}..{hi}",
                                 f"use integers in {lo}..{hi}")
        if len(set(value)) != len(value):
            raise self.error(key, f"has repeated ids {value}", "give each wheel its own id")
        return tuple(value)

    def choice(self, key: str, choices: tuple[str, ...] | Mapping[str, Any], default: str,
               *, required: bool = False) -> str:
        value = self.raw(key, default, required)
        if not isinstance(value, str) or value not in choices:
            raise self.error(key, f"unknown value {value!r}",
                             "use one of " + ", ".join(repr(c) for c in choices))
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, not {value!r}", "write true or false")
        return value

    def sub(self, key: str) -> "_Table":
        self.used.add(key)
        return _Table(self.source, self._field(key), self.data.get(key, {}))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            key = unknown[0]
            known = ", ".join(sorted(self.used)) or "none"
            raise self.error(key, "unknown key", f"remove it or correct the spelling; known keys: {known}")


def _parse_units(root: _Table) -> tuple[float, float]:
    units = root.sub("units")
    length = units.choice("length", LENGTH_UNITS_M, "m")
    angle = units.choice("angle", ANGLE_UNITS_RAD, "rad")
    units.finish()
    return LENGTH_UNITS_M[length], ANGLE_UNITS_RAD[angle]


def _parse_path(root: _Table) -> PathConfig:
    path = root.sub("path")
    cfg = PathConfig(
        d1=path.number("d1", DEFAULT_D, positive=True),
        d2=path.number("d2", DEFAULT_D, positive=True),
        posture=path.choice("posture", POSTURE_METHODS, "paper"),
        scale_time=path.boolean("scale_time", False),
    )
    path.finish()
    return cfg


def _parse_waypoint(wp: _Table, m_per: float, rad_per: float) -> Waypoint:
    num = wp.number
    return Waypoint(
        x_m=num("x", required=True) * m_per,
        y_m=num("y", required=True) * m_per,
        speed_mps=num("v", required=True, nonneg=True) * m_per,
        heading_rad=num("heading", required=True) * rad_per,
        theta_rad=num("theta", 0.0) * rad_per,
        omega_radps=num("omega", 0.0) * rad_per,
        d1=num("d1", None, positive=True),
        d2=num("d2", None, positive=True),
    )


def _parse_waypoints(root: _Table, m_per: float, rad_per: float) -> tuple[Waypoint, ...]:
    raw = root.raw("waypoints", required=True)
    if not isinstance(raw, list) or len(raw) < 2:
        count = len(raw) if isinstance(raw, list) else 0
        raise MissionError(f"needs at least two waypoints, found {count}", source=root.source,
                           field="waypoints", fix="add [[waypoints]] tables, one per point")
    points = []
    for i, item in enumerate(raw):
        wp = _Table(root.source, f"waypoints[{i}]", item)
        points.append(_parse_waypoint(wp, m_per, rad_per))
        wp.finish()
    _check_segments(root.source, points)
    return tuple(points)


def _check_segments(source: str, points: list[Waypoint]) -> None:
    for i, (a, b) in enumerate(zip(points, points[1:])):
        if math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) <= 1e-9:
            raise MissionError(f"is at the same place as waypoints[{i}]", source=source,
                               field=f"waypoints[{i + 1}]",
                               fix="remove the duplicate or move it; a segment needs length > 0")
        if a.speed_mps + b.speed_mps <= 0:
            raise MissionError(
                f"segment {i} (waypoints[{i}] -> waypoints[{i + 1}]) starts and ends at v = 0, so "
                "its duration T = 2S/(v_s + v_g) of the paper's Eq. (21) is undefined",
                source=source, field=f"waypoints[{i + 1}].v",
                fix="give one of the two waypoints a speed > 0 (or insert a waypoint between them)")


def _resolve_angles(robot: _Table, kind: str) -> tuple[float, ...]:
    if kind == "mecanum":
        return ()
    if kind == "omni":
        raw = robot.raw("wheel_angles", required=True)
        if not isinstance(raw, list) or len(raw) < 3:
            raise robot.error("wheel_angles", "must list at least three wheel angles in deg",
                              fix="write wheel_angles = [90, 210, 330]")
        for j in range(len(raw)):
            if isinstance(raw[j], bool) or not isinstance(raw[j], (int, float)) or not math.isfinite(raw[j]):
                raise robot.error("wheel_angles", f"item {j} ({raw[j]!r}) is not a finite number",
                                  fix="write angles in deg as numbers")
        return tuple(math.radians(a) for a in raw)
    n = 3 if kind == "omni3" else 4
    offset = robot.number("wheel_offset", DEFAULT_WHEEL_OFFSET_DEG[kind], unit="deg")
    return tuple(math.radians(offset) + 2.0 * math.pi * i / n for i in range(n))


def _resolve_directions(robot: _Table, n: int) -> tuple[int, ...]:
    raw = robot.raw("directions", [1] * n)
    if (not isinstance(raw, list) or len(raw) != n
            or any(isinstance(d, bool) or d not in (1, -1) for d in raw)):
        raise robot.error("directions", f"must be a list of {n} items, each 1 or -1, not {raw!r}",
                          fix=f"write directions = {[1] * n}")
    return tuple(int(d) for d in raw)


def _parse_robot(root: _Table) -> RobotConfig:
    robot = root.sub("robot")
    if not root.has("robot"):
        raise MissionError("is missing", source=root.source, field="robot",
                           fix='add a [robot] table with kind, wheel_radius, max_wheel_speed, max_wheel_accel')
    kind = robot.choice("kind", ROBOT_KINDS, "", required=True)
    omni = kind != "mecanum"
    angles = _resolve_angles(robot, kind)
    n = 4 if kind == "mecanum" else len(angles)
    cfg = RobotConfig(
        kind=kind,
        wheel_radius_m=robot.number("wheel_radius", required=True, positive=True, unit="m"),
        max_wheel_speed_radps=robot.number("max_wheel_speed", required=True, positive=True, unit="rad/s"),
        max_wheel_accel_radps2=robot.number("max_wheel_accel", required=True, positive=True, unit="rad/s^2"),
        base_radius_m=robot.number("base_radius", required=omni, positive=True, unit="m") if omni else None,
        wheel_angles_rad=angles,
        half_length_m=None if omni else robot.number("half_length", required=True, positive=True, unit="m"),
        half_width_m=None if omni else robot.number("half_width", required=True, positive=True, unit="m"),
        gear_ratio=robot.number("gear_ratio", 1.0, positive=True),
        directions=_resolve_directions(robot, n),
    )
    robot.finish()
    return cfg


CAN_BITRATE_RANGE = (10_000, 1_000_000)  # classic CAN
MAX_STATE_DELAY_S = 10.0


def _bitrate(t: _Table, default: int) -> int:
    return t.integer("bitrate", default, lo=CAN_BITRATE_RANGE[0], hi=CAN_BITRATE_RANGE[1])


def _delay_s(t: _Table, key: str, default: float) -> float:
    value = t.number(key, default, nonneg=True, unit="s")
    if value > MAX_STATE_DELAY_S:
        raise t.error(key, f"must be at most {MAX_STATE_DELAY_S:g} s, not {value:g}",
                      fix="use a delay such as 0.05")
    return value


def _parse_odrive(t: _Table) -> OdriveConfig:
    cfg = OdriveConfig(node_ids=t.int_list("node_ids", lo=0, hi=63),
                       start_state=t.choice("start_state", ("closed_loop", "none"), "closed_loop"),
                       end_state=t.choice("end_state", ("idle", "none"), "idle"),
                       set_controller_mode=t.boolean("set_controller_mode", True),
                       state_delay_s=_delay_s(t, "state_delay_s", 0.05),
                       bitrate=_bitrate(t, 250_000),
                       heartbeat_rate_hz=t.number("heartbeat_rate_hz", 10.0, nonneg=True, unit="Hz"),
                       encoder_rate_hz=t.number("encoder_rate_hz", 100.0, nonneg=True, unit="Hz"),
                       listen=t.boolean("listen", False))
    t.finish()
    return cfg


def _parse_vesc(t: _Table) -> VescConfig:
    end_state = t.choice("end_state", ("release", "brake", "none"), "release")
    brake_a = t.number("brake_current_a", 0.0, nonneg=True, unit="A")
    if end_state == "brake" and brake_a <= 0:
        raise t.error("brake_current_a", 'must be > 0 with end_state = "brake"',
                      fix="set brake_current_a = the braking current in A, e.g. 5.0")
    cfg = VescConfig(controller_ids=t.int_list("controller_ids", lo=0, hi=255),
                     pole_pairs=t.integer("pole_pairs", 7, lo=1, hi=100),
                     end_state=end_state, brake_current_a=brake_a,
                     bitrate=_bitrate(t, 500_000),
                     status_rate_hz=t.number("status_rate_hz", 50.0, nonneg=True, unit="Hz"),
                     listen=t.boolean("listen", False))
    t.finish()
    return cfg


def _parse_canopen(t: _Table) -> CanopenConfig:
    period_s = t.number("heartbeat_period_s", 0.05, positive=True, unit="s")
    cfg = CanopenConfig(node_ids=t.int_list("node_ids", lo=1, hi=127),
                        velocity_unit=t.choice("velocity_unit", ("rpm", "counts_per_s"), "rpm"),
                        counts_per_rev=t.integer("counts_per_rev", 4096, lo=1, hi=2**24),
                        rpdo_cob_id_base=t.integer("rpdo_cob_id_base", 0x200, lo=0x180, hi=0x57F),
                        sync_id=t.integer("sync_id", 0x080, lo=0x001, hi=0x7FF),
                        operation_mode=t.choice("operation_mode", ("csv", "pv", "none"), "csv"),
                        end_state=t.choice("end_state", ("quick_stop", "disable", "none"), "quick_stop"),
                        state_delay_s=_delay_s(t, "state_delay_s", 0.02),
                        heartbeat_node_id=t.integer("heartbeat_node_id", 0, lo=0, hi=127),
                        heartbeat_period_s=period_s,
                        bitrate=_bitrate(t, 500_000))
    t.finish()
    return cfg


def _parse_stream(root: _Table) -> StreamConfig:
    s = root.sub("stream")
    rate = s.number("rate_hz", 1000.0, unit="Hz")
    if not 0 < rate <= MAX_RATE_HZ:
        raise s.error("rate_hz", f"must be in (0, {MAX_RATE_HZ:g}] Hz, not {rate:g}",
                      fix="use a rate such as 1000")
    subs: dict[str, Callable[[_Table], Any]] = {"odrive": _parse_odrive, "vesc": _parse_vesc,
                                                "canopen": _parse_canopen}
    cfg = StreamConfig(
        rate_hz=rate,
        protocol=s.choice("protocol", PROTOCOLS, "native"),
        base_id=s.integer("base_id", 0x100, lo=0, hi=MAX_BASE_ID),
        scale_radps_per_lsb=s.number("scale", 0.01, positive=True, unit="rad/s per LSB"),
        **{name: parse(s.sub(name)) for name, parse in subs.items()},
    )
    s.finish()
    return cfg


def parse_mission(data: bytes, source: str = "<mission>") -> Mission:
    """Parse mission TOML bytes into an SI :class:`Mission`.

    Raises :class:`MissionError` (one line: source, field, fix) on any problem.
    """
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise MissionError(f"is not UTF-8 text ({err.reason} at byte {err.start})", source=source,
                           fix="save the mission file as UTF-8") from err
    except tomllib.TOMLDecodeError as err:
        raise MissionError(f"is not valid TOML: {err}", source=source,
                           fix="correct the TOML syntax at the position given") from err
    root = _Table(source, "", doc)
    m_per, rad_per = _parse_units(root)
    mission = Mission(
        source=source,
        sha256=hashlib.sha256(data).hexdigest(),
        path=_parse_path(root),
        robot=_parse_robot(root),
        stream=_parse_stream(root),
        waypoints=_parse_waypoints(root, m_per, rad_per),
    )
    root.finish()
    return mission


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; see :func:`parse_mission`."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise MissionError(f"cannot be read: {err.strerror}", source=str(path),
                           fix="check the path") from err
    return parse_mission(data, source=str(path))
