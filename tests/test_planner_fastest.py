"""``[path] speed = "fastest"``: the time-optimal speed along the paper's path under the wheel limits.

Held to: the closed form of a straight rest-to-rest move, TOPP-RA (the ``toppra`` package, an
independent solver) on the same wheel-space path, the table's own limit check (limits.py) and
self-check, boundary and interior speeds, a cusp, posture as a function of s, and tables that
do not depend on the machine's BLAS.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from streamer.errors import PlanningError
from streamer.kinematics import Kinematics
from streamer.mission import Mission, PathConfig, Waypoint, parse_mission
from streamer.planner import FastestSpeed, PathPosture, plan_trajectory
from streamer.tablebuild import build_table
from tests.fastest_missions import NAMES, fastest_doc, fastest_mission, to_toml
from tests.helpers import EXAMPLES, REPO, cli_env
from tests.test_planner_trajectory import BASE

ROBOT = """[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.20
max_wheel_speed = 60.0
max_wheel_accel = 400.0
"""
TWO_AT_REST = """[path]
speed = "fastest"
""" + ROBOT + """
[[waypoints]]
x = 0.0
y = 0.0
v = 0
heading = 0
[[waypoints]]
x = 2.0
y = 0.0
v = 0
heading = 0
"""


def mission_text(text: str) -> Mission:
    return parse_mission(text.encode(), source="m.toml")


def test_two_waypoints_at_rest_take_the_closed_form_bang_coast_bang_time():
    """Along +x an omni3 (wheels at 90, 210, 330 deg) turns wheel 0 fastest: |w0| = v / r, so
    v <= 60 * 0.05 = 3 m/s and |a| <= 400 * 0.05 = 20 m/s^2: T = D / v + v / a."""
    mission = mission_text(TWO_AT_REST)
    trajectory = plan_trajectory(mission)
    exact_s = 2.0 / 3.0 + 3.0 / 20.0
    assert exact_s <= trajectory.duration_s <= exact_s * 1.004
    end = trajectory.sample(np.array([0.0, trajectory.duration_s]))
    assert end.speed_mps.tolist() == [0.0, 0.0]
    assert math.hypot(end.x_m[1] - 2.0, end.y_m[1]) <= 1e-9
    table, report = build_table(mission)
    assert report.ok, [v.describe() for v in report.violations]
    assert report.limits.peak_speed.value >= 0.99 * 60.0  # it does go as fast as it may


def test_two_waypoints_at_rest_stream_in_a_dry_run_and_land_within_1_mm(tmp_path):
    mission = tmp_path / "m.toml"
    mission.write_text(TWO_AT_REST)
    proc = subprocess.run([sys.executable, "-m", "streamer", "stream", str(mission), "--dry-run"],
                          env=cli_env(), capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    error = next(line for line in proc.stdout.splitlines() if line.startswith("pose error"))
    assert float(error.split()[2]) <= 1.0, error
    stop = next(line for line in proc.stdout.splitlines() if line.startswith("pose at stop"))
    assert "x 2.0000 m" in stop, stop


# ------------------------------------------------------------------ against TOPP-RA

@pytest.fixture(scope="module")
def toppra_times():
    pytest.importorskip("toppra", reason="toppra is in the test extra: pip install '.[test]'")
    from tests.toppra_reference import toppra_duration_s
    return {name: toppra_duration_s(fastest_mission(name, constant_posture=True, interior_v=False))
            for name in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_constant_posture_examples_are_at_most_1_percent_slower_than_toppra(toppra_times, name):
    mission = fastest_mission(name, constant_posture=True, interior_v=False)
    table, report = build_table(mission)
    reference = toppra_times[name]
    assert reference > 0.0
    assert report.duration_s <= 1.01 * reference, (report.duration_s, reference)
    robot = mission.robot
    assert report.limits.peak_speed.value <= 1.005 * robot.max_wheel_speed_radps
    assert report.limits.peak_accel.value <= 1.005 * robot.max_wheel_accel_radps2
    assert report.ok  # and, by limits.py's own check, not over at all


# ------------------------------------------------------------------ speeds at the waypoints

def test_interior_v_is_an_upper_bound_and_the_ends_are_the_boundary_speeds():
    mission = fastest_mission("table3")
    trajectory = plan_trajectory(mission)
    times = np.array([seg.t0_s for seg in trajectory.segments] + [trajectory.duration_s])
    speeds = trajectory.sample(times).speed_mps
    wps = mission.waypoints
    assert speeds[0] == wps[0].speed_mps and speeds[-1] == pytest.approx(wps[-1].speed_mps, abs=1e-12)
    for j in range(1, len(wps) - 1):
        assert speeds[j] <= wps[j].speed_mps * (1 + 1e-9)
    free = plan_trajectory(fastest_mission("table3", interior_v=False))
    assert free.duration_s < trajectory.duration_s  # the bounds did bind


def test_an_interior_stop_stops_there():
    doc = fastest_doc("table3", constant_posture=True)
    doc["waypoints"][3]["v"] = 0
    mission = parse_mission(to_toml(doc).encode(), source="stop.toml")
    trajectory = plan_trajectory(mission)
    joint = trajectory.segments[3].t0_s
    assert float(trajectory.sample(np.array([joint])).speed_mps[0]) == pytest.approx(0.0, abs=1e-12)
    assert build_table(mission)[1].ok


def test_a_first_speed_the_wheels_cannot_carry_is_refused_naming_it():
    doc = fastest_doc("table3")
    doc["waypoints"][0]["v"] = 400  # cm/s: 4 m/s, above the 3 m/s the wheels allow
    with pytest.raises(PlanningError, match=r"waypoints\[0\]\.v"):
        plan_trajectory(parse_mission(to_toml(doc).encode(), source="fast.toml"))


def test_a_last_speed_the_wheels_cannot_reach_is_refused_naming_it():
    text = TWO_AT_REST.replace("x = 2.0\ny = 0.0\nv = 0", "x = 0.05\ny = 0.0\nv = 2.5")
    with pytest.raises(PlanningError, match=r"waypoints\[1\]\.v"):
        plan_trajectory(mission_text(text))


# ------------------------------------------------------------------ a cusp

CUSP = """[units]
angle = "deg"
[path]
speed = "fastest"
d1 = 1.4142135623730951
d2 = 1.4142135623730951
""" + ROBOT + """
[[waypoints]]
x = 0
y = 0
v = 0
heading = 45
[[waypoints]]
x = 1
y = 0
v = 0
heading = -45
"""


def test_a_path_through_a_cusp_stops_at_its_apex_and_holds_the_limits():
    """Control points (0,0) (1,1) (0,1) (1,0): P'(1/2) = 0, the path reverses there."""
    mission = mission_text(CUSP)
    table, report = build_table(mission)  # the table's self-check runs in here
    assert report.ok, [v.describe() for v in report.violations]
    seg = report.trajectory.segments[0]
    law = seg.speed
    assert isinstance(law, FastestSpeed)
    apex = int(np.argmin(np.abs(law.s_knots_m - 0.5 * law.length_m)))
    assert law.v_knots_mps[apex] <= 1e-6
    # the motion really reverses: the y velocity changes sign around the apex's time
    t = law.t_knots_s[apex] + np.array([-0.01, 0.01])
    vy = report.trajectory.sample(t).vy_mps
    assert vy[0] > 0.0 > vy[1]


# ------------------------------------------------------------------ posture along the path

def test_posture_follows_the_path_position_and_meets_its_waypoints():
    mission = fastest_mission("table2")
    trajectory = plan_trajectory(mission)
    for seg, a, b in zip(trajectory.segments, mission.waypoints, mission.waypoints[1:]):
        assert isinstance(seg.profile, PathPosture)
        ends = seg.profile.theta_rad(np.array([0.0, seg.length_m]))
        assert ends.tolist() == pytest.approx([a.theta_rad, b.theta_rad], abs=1e-9)
    # omega = theta'(s) v: at waypoint B (omega 20 deg/s at v 20 cm/s) the rate is 1 deg/cm
    wp = mission.waypoints[1]
    seg = trajectory.segments[1]
    rate = float(seg.profile.rate_radpm(np.array([0.0]))[0])
    assert rate == pytest.approx(wp.omega_radps / wp.speed_mps, rel=1e-9)
    s = trajectory.sample(np.array([seg.t0_s]))
    assert s.omega_radps[0] == pytest.approx(rate * s.speed_mps[0], rel=1e-9)


def test_the_rotation_is_part_of_the_wheel_limits():
    """A 180 deg turn on a 1 m straight: the turning slows the move, and the table holds."""
    text = TWO_AT_REST.replace("x = 2.0", "x = 1.0").replace("heading = 0\n[[", "heading = 0\ntheta = 0\n[[")
    turning = text.rstrip("\n") + "\ntheta = 3.141592653589793\n"
    still, turn = (build_table(mission_text(t)) for t in (text, turning))
    assert turn[1].duration_s > 1.05 * still[1].duration_s
    assert turn[1].ok and still[1].ok


def test_a_posture_turning_absurdly_fast_along_the_path_is_refused_naming_the_omega():
    """omega / v is the posture's turn per metre: 1 rad/s at 1e-200 m/s is no plan."""
    text = TWO_AT_REST.replace("v = 0\nheading = 0\n[[", "v = 1e-200\nheading = 0\nomega = 1\n[[", 1)
    with pytest.raises(PlanningError, match=r"grid steps") as err:
        plan_trajectory(mission_text(text))
    assert err.value.field == "waypoints[0].omega"


# ------------------------------------------------------------------ max_wheel_jerk

def _table_jerk(table, joints_s: np.ndarray) -> float:
    """Largest |second difference| of the wheel speeds times rate^2, two rows clear of a joint."""
    jerk = np.abs(np.diff(table.wheel_radps, n=2, axis=0)) * table.rate_hz ** 2
    near = np.zeros(jerk.shape[0], dtype=bool)
    for t in joints_s:
        k = int(round(t * table.rate_hz))
        near[max(k - 3, 0):k + 2] = True
    return float(jerk[~near].max())


@pytest.mark.parametrize("name", ["table3"])
def test_max_wheel_jerk_holds_in_the_table_where_the_unsmoothed_plan_breaks_it(name):
    doc = fastest_doc(name)
    doc["robot"]["max_wheel_jerk"] = 20000.0
    smooth = parse_mission(to_toml(doc).encode(), source="jerk.toml")
    rough = fastest_mission(name)
    (t_smooth, r_smooth), (t_rough, r_rough) = build_table(smooth), build_table(rough)
    assert r_smooth.ok and r_rough.ok
    joints = [np.array([s.t0_s for s in r.trajectory.segments[1:]]) for r in (r_smooth, r_rough)]
    assert _table_jerk(t_rough, joints[1]) > 5 * 20000.0   # bang-bang: steps in acceleration
    assert _table_jerk(t_smooth, joints[0]) <= 20000.0 * 1.01
    assert r_rough.duration_s < r_smooth.duration_s < 1.2 * r_rough.duration_s
    ends = r_smooth.trajectory.sample(np.array([0.0, r_smooth.duration_s]))
    assert ends.speed_mps.tolist() == pytest.approx([0.0, 0.0], abs=1e-12)
    for seg, wp in zip(r_smooth.trajectory.segments[1:], smooth.waypoints[1:-1]):
        assert seg.v_s_mps <= wp.speed_mps * (1 + 1e-9)  # the interior bounds still hold


def test_max_wheel_jerk_needs_the_ends_at_rest():
    doc = fastest_doc("fig2")  # 10 cm/s at both ends
    doc["robot"]["max_wheel_jerk"] = 20000.0
    with pytest.raises(PlanningError, match="rest to rest") as err:
        plan_trajectory(parse_mission(to_toml(doc).encode(), source="jerk.toml"))
    assert err.value.field == "waypoints[0].v"


# ------------------------------------------------------------------ random missions

@st.composite
def fastest_missions(draw) -> Mission:
    n = draw(st.integers(2, 4))
    points, x, y = [], 0.0, 0.0
    for i in range(n):
        if i:
            step, direction = draw(st.floats(0.2, 3.0)), draw(st.floats(-math.pi, math.pi))
            x, y = x + step * math.cos(direction), y + step * math.sin(direction)
        v = draw(st.floats(0.05, 2.5) | st.just(0.0) | st.just(math.inf)) if 0 < i < n - 1 \
            else draw(st.floats(0.05, 0.5) | st.just(0.0))
        omega = draw(st.floats(-1.5, 1.5)) if 0.0 < v < math.inf else 0.0
        points.append(Waypoint(x_m=x, y_m=y, speed_mps=v, heading_rad=draw(st.floats(-math.pi, math.pi)),
                               theta_rad=draw(st.floats(-3.0, 3.0)), omega_radps=omega))
    d = draw(st.floats(0.1, 0.9))
    posture = draw(st.sampled_from(["cycloidal", "quintic"]))
    return dataclasses.replace(BASE, waypoints=tuple(points),
                               path=PathConfig(d1=d, d2=d, posture=posture, speed="fastest"))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(mission=fastest_missions())
def test_random_missions_plan_within_the_wheel_limits_and_pass_the_tables_self_check(mission):
    try:
        table, report = build_table(mission)
    except PlanningError as err:  # only a boundary speed the wheels cannot honour
        assert "waypoints[0].v" in str(err) or f"waypoints[{len(mission.waypoints) - 1}].v" in str(err)
        assume(False)
        return
    assert report.ok, [v.describe() for v in report.violations]
    trajectory = report.trajectory
    times = np.array([seg.t0_s for seg in trajectory.segments] + [trajectory.duration_s])
    ends = trajectory.sample(times)
    wps = mission.waypoints
    assert ends.speed_mps[0] == pytest.approx(wps[0].speed_mps, abs=1e-12)
    assert ends.speed_mps[-1] == pytest.approx(wps[-1].speed_mps, abs=1e-9)
    for j, wp in enumerate(wps):
        assert math.hypot(ends.x_m[j] - wp.x_m, ends.y_m[j] - wp.y_m) <= 1e-9
        assert ends.theta_rad[j] == pytest.approx(wp.theta_rad, abs=1e-9)
        if 0 < j < len(wps) - 1:
            assert ends.speed_mps[j] <= wp.speed_mps * (1 + 1e-9)


def test_wheel_speeds_from_the_law_match_the_inverse_kinematics_of_the_samples():
    """The planner's model w = A(s) sdot, rebuilt from outside: the table's wheel speeds over
    its path speeds are the same A at the same s whatever the speed (fastest and paper agree)."""
    fast = fastest_mission("table3", constant_posture=True)
    kin = Kinematics.from_robot(fast.robot)
    trajectory = plan_trajectory(fast)
    t = np.linspace(0.05, trajectory.duration_s - 0.05, 400)
    s = trajectory.sample(t)
    w = kin.inverse(s.vx_body_mps, s.vy_body_mps, s.omega_radps)
    assert np.all(np.abs(w) <= fast.robot.max_wheel_speed_radps * (1 + 1e-9))
    # same path at the paper's speeds: the wheel speed per unit of path speed at equal s agrees
    slow = plan_trajectory(dataclasses.replace(fast, path=dataclasses.replace(
        fast.path, speed="paper", posture="quintic")))
    ts = np.linspace(0.05, slow.duration_s - 0.05, 4000)
    q = slow.sample(ts)
    ws = kin.inverse(q.vx_body_mps, q.vy_body_mps, q.omega_radps)
    for j in range(w.shape[1]):
        per_fast = w[:, j] / s.speed_mps
        per_slow = np.interp(s.s_m, q.s_m, ws[:, j] / q.speed_mps)
        assert np.max(np.abs(per_fast - per_slow)) <= 1e-3 * np.max(np.abs(per_slow))


# ------------------------------------------------------------------ the same on every machine

_DUMP = """
import hashlib, json, sys
import numpy as np
from streamer.mission import load_mission
from streamer.planner import plan_trajectory
from streamer.table import TABLE_COLUMNS
out = {}
for path in sys.argv[1:]:
    tr = plan_trajectory(load_mission(path))
    rows = tr.sample_columns(tr.times_at_rate_s(1000.0), TABLE_COLUMNS)
    out[path] = {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for k, v in rows.items()}
print(json.dumps(out))
"""


def _digests(paths: list[str], blas: dict[str, str | None]) -> dict[str, dict[str, str]]:
    env = cli_env()
    for key, value in blas.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    proc = subprocess.run([sys.executable, "-c", _DUMP, *paths], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300, check=True)
    return json.loads(proc.stdout)


def test_the_fastest_tables_are_byte_identical_with_and_without_the_openblas_variables(tmp_path):
    paths, texts = [], set()
    for name in NAMES:
        for options in ({}, {"constant_posture": True, "interior_v": False}):
            text = to_toml(fastest_doc(name, **options))
            if text in texts:  # fig2 has neither a posture nor an interior waypoint
                continue
            texts.add(text)
            path = tmp_path / f"{name}-{len(paths)}.toml"
            path.write_text(text)
            paths.append(str(path))
    (tmp_path / "cusp.toml").write_text(CUSP)
    paths.append(str(tmp_path / "cusp.toml"))
    jerk = fastest_doc("table3")
    jerk["robot"]["max_wheel_jerk"] = 20000.0
    (tmp_path / "jerk.toml").write_text(to_toml(jerk))
    paths.append(str(tmp_path / "jerk.toml"))
    with_vars = _digests(paths, {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"})
    without = _digests(paths, {"OPENBLAS_CORETYPE": None, "OPENBLAS_L2_SIZE": None})
    assert with_vars == without
    assert len({json.dumps(d, sort_keys=True) for d in with_vars.values()}) == len(paths)


def test_the_examples_still_plan_with_the_papers_law_by_default():
    for name in NAMES:
        trajectory = plan_trajectory(parse_mission((EXAMPLES / f"{name}.toml").read_bytes()))
        assert all(seg.speed.name == "paper" for seg in trajectory.segments)
