"""Mission file parsing (streamer/MISSION.md): unit conversion, defaults, and every bad input."""

from __future__ import annotations

import hashlib
import math

import pytest

from streamer import examples
from streamer.errors import MissionError
from streamer.mission import load_mission, parse_mission

ROBOT = """
[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.20
max_wheel_speed = 60.0
max_wheel_accel = 400.0
"""

WAYPOINTS = """
[[waypoints]]
x = 0
y = 0
v = 0
heading = 0

[[waypoints]]
x = 100
y = 0
v = 50
heading = 0
"""

UNITS = '[units]\nlength = "cm"\nangle = "deg"\n'


def mission_text(units: str = UNITS, path: str = "", robot: str = ROBOT, stream: str = "",
                 waypoints: str = WAYPOINTS) -> str:
    return "\n".join([units, path, robot, stream, waypoints])


def parse(text: str):
    return parse_mission(text.encode(), source="m.toml")


def test_units_are_converted_once_to_si() -> None:
    text = mission_text(waypoints=WAYPOINTS.replace("heading = 0\n\n", "heading = 90\ntheta = 45\nomega = 10\n\n", 1))
    m = parse(text)
    a, b = m.waypoints
    assert (a.x_m, b.x_m, b.speed_mps) == (0.0, 1.0, 0.5)
    assert a.heading_rad == pytest.approx(math.pi / 2)
    assert a.theta_rad == pytest.approx(math.pi / 4)
    assert a.omega_radps == pytest.approx(math.radians(10))
    assert b.theta_rad == 0.0 and b.omega_radps == 0.0  # optional keys default to 0


def test_defaults_and_sha256() -> None:
    text = mission_text(units="")
    m = parse(text)
    assert m.waypoints[1].x_m == 100.0  # no [units]: SI
    assert m.path.posture == "paper" and m.path.d1 == pytest.approx(1 / 3)
    assert m.stream.rate_hz == 1000.0 and m.stream.protocol == "native"
    assert m.stream.base_id == 0x100 and m.stream.scale_radps_per_lsb == 0.01
    assert m.sha256 == hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize("kind, offset_deg, n", [("omni3", 90, 3), ("omni4", 45, 4)])
def test_default_wheel_offsets(kind: str, offset_deg: float, n: int) -> None:
    robot = ROBOT.replace('"omni3"', f'"{kind}"')
    r = parse(mission_text(robot=robot)).robot
    assert r.n_wheels == n and r.directions == (1,) * n
    expected = [math.radians(offset_deg) + 2 * math.pi * i / n for i in range(n)]
    assert r.wheel_angles_rad == pytest.approx(expected)


def test_explicit_wheel_angles_and_mecanum() -> None:
    omni = ROBOT.replace('"omni3"', '"omni"') + "wheel_angles = [0, 90, 180, 270, 300]\n"
    r = parse(mission_text(robot=omni)).robot
    assert r.n_wheels == 5 and r.wheel_angles_rad[1] == pytest.approx(math.pi / 2)
    mec = ROBOT.replace('"omni3"', '"mecanum"').replace("base_radius = 0.20\n", "half_length = 0.2\nhalf_width = 0.15\n")
    r = parse(mission_text(robot=mec)).robot
    assert r.n_wheels == 4 and r.half_length_m == 0.2 and r.half_width_m == 0.15


def test_per_segment_d_override() -> None:
    wps = WAYPOINTS.replace("heading = 0\n\n", "heading = 0\nd1 = 0.1\n\n", 1)
    m = parse(mission_text(path="[path]\nd2 = 0.5\n", waypoints=wps))
    assert m.segment_d(0) == (0.1, 0.5)


def test_stream_protocol_options() -> None:
    stream = "[stream]\nprotocol = \"odrive\"\n[stream.odrive]\nnode_ids = [3, 4, 5]\n"
    m = parse(mission_text(stream=stream))
    assert m.stream.protocol == "odrive" and m.stream.config.node_ids == (3, 4, 5)


@pytest.mark.parametrize("name", examples.names())
def test_shipped_examples_parse(name: str) -> None:
    m = load_mission(examples.path(name))
    assert len(m.waypoints) >= 2


# Each bad input: (what to change, field named in the message, words of the message)
BAD = {
    "toml syntax": (lambda t: t + "\nx = = 1\n", "at line", "not valid TOML"),
    "missing robot": (lambda t: t.replace(ROBOT, ""), "robot", "missing"),
    "missing key": (lambda t: t.replace("wheel_radius = 0.05\n", ""), "robot.wheel_radius", "missing"),
    "missing waypoint key": (lambda t: t.replace("v = 50\n", ""), "waypoints[1].v", "missing"),
    "unknown key": (lambda t: t.replace("[robot]\n", "[robot]\nwheel_radus = 1\n"), "robot.wheel_radus", "unknown key"),
    "unknown top-level table": (lambda t: t + "\n[pathh]\nd1 = 1\n", "pathh", "unknown key"),
    "unknown waypoint key": (lambda t: t.replace("v = 50\n", "v = 50\nspeed = 3\n"), "waypoints[1].speed", "unknown key"),
    "one waypoint": (lambda t: t.split("[[waypoints]]")[0] + "[[waypoints]]" + t.split("[[waypoints]]")[1], "waypoints", "at least two"),
    "no waypoints": (lambda t: t.split("[[waypoints]]")[0], "waypoints", "missing"),
    "string number": (lambda t: t.replace("x = 100", 'x = "100"'), "waypoints[1].x", "must be a number"),
    "bool number": (lambda t: t.replace("x = 100", "x = true"), "waypoints[1].x", "must be a number"),
    "nan": (lambda t: t.replace("x = 100", "x = nan"), "waypoints[1].x", "finite"),
    "inf": (lambda t: t.replace("y = 0\nv = 50", "y = inf\nv = 50"), "waypoints[1].y", "finite"),
    "d1 zero": (lambda t: t.replace(UNITS, UNITS + "[path]\nd1 = 0\n"), "path.d1", "> 0"),
    "d2 negative": (lambda t: t.replace(UNITS, UNITS + "[path]\nd2 = -0.3\n"), "path.d2", "> 0"),
    "waypoint d1 zero": (lambda t: t.replace("v = 50\n", "v = 50\nd1 = 0\n"), "waypoints[1].d1", "> 0"),
    "negative speed": (lambda t: t.replace("v = 50", "v = -5"), "waypoints[1].v", ">= 0"),
    "vs + vg = 0": (lambda t: t.replace("v = 50", "v = 0"), "waypoints[1].v", "undefined"),
    "same place": (lambda t: t.replace("x = 100", "x = 0"), "waypoints[1]", "same place"),
    "rate zero": (lambda t: t + "\n[stream]\nrate_hz = 0\n", "stream.rate_hz", "must be in"),
    "rate too high": (lambda t: t + "\n[stream]\nrate_hz = 25000\n", "stream.rate_hz", "must be in"),
    "unknown length unit": (lambda t: t.replace('"cm"', '"inch"'), "units.length", "unknown value"),
    "unknown angle unit": (lambda t: t.replace('"deg"', '"grad"'), "units.angle", "unknown value"),
    "unknown robot kind": (lambda t: t.replace('"omni3"', '"tank"'), "robot.kind", "unknown value"),
    "unknown posture": (lambda t: t.replace(UNITS, UNITS + '[path]\nposture = "spline"\n'), "path.posture", "unknown value"),
    "unknown protocol": (lambda t: t + '\n[stream]\nprotocol = "ethercat"\n', "stream.protocol", "unknown value"),
    "directions length": (lambda t: t.replace("[robot]\n", "[robot]\ndirections = [1, -1]\n"), "robot.directions", "3 items"),
    "directions value": (lambda t: t.replace("[robot]\n", "[robot]\ndirections = [1, 2, 1]\n"), "robot.directions", "1 or -1"),
    "zero wheel radius": (lambda t: t.replace("wheel_radius = 0.05", "wheel_radius = 0"), "robot.wheel_radius", "> 0"),
    "zero max speed": (lambda t: t.replace("max_wheel_speed = 60.0", "max_wheel_speed = 0"), "robot.max_wheel_speed", "> 0"),
    "omni without angles": (lambda t: t.replace('"omni3"', '"omni"'), "robot.wheel_angles", "missing"),
    "mecanum without half_length": (lambda t: t.replace('"omni3"', '"mecanum"'), "robot.half_length", "missing"),
    "repeated node ids": (lambda t: t + "\n[stream.odrive]\nnode_ids = [1, 1, 2]\n", "stream.odrive.node_ids", "repeated"),
    "base id block past 11 bits": (lambda t: t + "\n[stream]\nbase_id = 0x7F9\n", "stream.base_id", "0..2040"),
    "unknown stream sub-key": (lambda t: t + "\n[stream.vesc]\npolepairs = 7\n", "stream.vesc.polepairs", "unknown key"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_naming_file_field_fix(case: str) -> None:
    edit, field, words = BAD[case]
    text = edit(mission_text())
    with pytest.raises(MissionError) as info:
        parse(text)
    msg = str(info.value)
    assert msg.startswith("m.toml"), msg
    assert field in msg and words in msg, msg
    assert "(fix: " in msg and "\n" not in msg, msg


def test_unreadable_file(tmp_path) -> None:
    with pytest.raises(MissionError, match="cannot be read"):
        load_mission(tmp_path / "nope.toml")


def test_not_utf8() -> None:
    with pytest.raises(MissionError, match="UTF-8"):
        parse_mission(b"\xff\xfe[units]", source="m.toml")
