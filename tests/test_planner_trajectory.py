"""Whole trajectory: the paper's Tables 2-3, boundary conditions, joints, sampling, time scale."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("scipy", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
from scipy.integrate import quad  # noqa: E402

from streamer.errors import PlanningError
from streamer.mission import Mission, PathConfig, Waypoint, load_mission
from streamer.planner import Trajectory, TrajectorySamples, plan_trajectory
from tests.helpers import EXAMPLES

BASE = load_mission(EXAMPLES / "table3.toml")


def mission_of(waypoints: list[Waypoint], posture: str = "paper", d: float = 1 / 3) -> Mission:
    return dataclasses.replace(BASE, waypoints=tuple(waypoints), path=PathConfig(d1=d, d2=d, posture=posture))


def independent_length_m(a: Waypoint, b: Waypoint, d1: float, d2: float) -> float:
    """Eq. 7-10 and the length integral written out again, integrated by scipy.quad."""
    dist = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    p = np.array([[a.x_m, a.y_m],
                  [a.x_m + d1 * dist * math.cos(a.heading_rad), a.y_m + d1 * dist * math.sin(a.heading_rad)],
                  [b.x_m - d2 * dist * math.cos(b.heading_rad), b.y_m - d2 * dist * math.sin(b.heading_rad)],
                  [b.x_m, b.y_m]])

    def speed(u: float) -> float:
        d = 3 * ((1 - u) ** 2 * (p[1] - p[0]) + 2 * u * (1 - u) * (p[2] - p[1]) + u**2 * (p[3] - p[2]))
        return math.hypot(*d)
    return quad(speed, 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)[0]


@pytest.mark.parametrize("name", ["table2", "table3"])
def test_segment_lengths_and_durations_of_the_papers_tables(name):
    mission = load_mission(EXAMPLES / f"{name}.toml")
    traj = plan_trajectory(mission)
    wps = mission.waypoints
    assert len(traj.segments) == len(wps) - 1
    for seg, a, b in zip(traj.segments, wps, wps[1:]):
        length = independent_length_m(a, b, *mission.segment_d(seg.index))
        assert seg.length_m == pytest.approx(length, rel=1e-9)
        assert seg.duration_s == pytest.approx(2 * length / (a.speed_mps + b.speed_mps), rel=1e-9)
        assert seg.speed.accel_amp_mps2 == pytest.approx(math.pi * (b.speed_mps**2 - a.speed_mps**2) / (4 * length))
    assert traj.duration_s == pytest.approx(sum(s.duration_s for s in traj.segments), rel=1e-14)


def test_table3_straight_segment_is_exactly_one_metre_in_one_second():
    seg = plan_trajectory(BASE).segments[4]  # (1000, 425) -> (900, 425) cm at 110 -> 90 cm/s
    assert seg.length_m == pytest.approx(1.0, rel=1e-12) and seg.duration_s == pytest.approx(1.0, rel=1e-12)


def check_state(wp: Waypoint, tol_posture: float, x: float, y: float, v: float, a: float, heading: float,
                th: float, w: float, beta: float) -> None:
    assert math.hypot(x - wp.x_m, y - wp.y_m) <= 1e-9
    assert v == pytest.approx(wp.speed_mps, abs=1e-9) and a == pytest.approx(0.0, abs=1e-9)
    assert th == pytest.approx(wp.theta_rad, abs=tol_posture)
    assert w == pytest.approx(wp.omega_radps, abs=tol_posture)
    assert beta == pytest.approx(0.0, abs=100 * tol_posture)
    dh = heading - wp.heading_rad
    assert math.atan2(math.sin(dh), math.cos(dh)) == pytest.approx(0.0, abs=1e-9)


def check_all_waypoints(traj: Trajectory, mission: Mission, tol_posture: float) -> None:
    """Waypoint j from both sides: sampled at its time (it starts segment j, or ends the
    mission), and as the end state of segment j-1 evaluated at its local T."""
    t = np.array([seg.t0_s for seg in traj.segments] + [traj.duration_s])
    s = traj.sample(t)
    for j, wp in enumerate(mission.waypoints):
        check_state(wp, tol_posture, s.x_m[j], s.y_m[j], s.speed_mps[j], s.accel_mps2[j], s.heading_rad[j],
                    s.theta_rad[j], s.omega_radps[j], s.alpha_radps2[j])
        if wp.speed_mps > 0:
            assert (s.vx_mps[j], s.vy_mps[j]) == pytest.approx(
                (wp.speed_mps * math.cos(wp.heading_rad), wp.speed_mps * math.sin(wp.heading_rad)), abs=1e-9)
    for seg, wp in zip(traj.segments, mission.waypoints[1:]):
        T = np.array(seg.duration_s)
        u = seg.path.u_at(seg.speed.distance_m(T))
        (x, y), heading = seg.path.curve.point_m(u), float(seg.path.curve.heading_rad(u))
        check_state(wp, tol_posture, x, y, float(seg.speed.speed_mps(T)), float(seg.speed.accel_mps2(T)), heading,
                    float(seg.profile.theta_rad(T)), float(seg.profile.omega_radps(T)),
                    float(seg.profile.alpha_radps2(T)))


@pytest.mark.parametrize("name", ["table2", "table3", "fig2"])
def test_boundary_conditions_of_the_papers_cases(name):
    mission = load_mission(EXAMPLES / f"{name}.toml")
    check_all_waypoints(plan_trajectory(mission), mission, tol_posture=1e-9)


@st.composite
def missions(draw, posture: str) -> Mission:
    n = draw(st.integers(2, 4))
    points, x, y = [], 0.0, 0.0
    for i in range(n):
        if i:
            step, direction = draw(st.floats(0.2, 3.0)), draw(st.floats(-math.pi, math.pi))
            x, y = x + step * math.cos(direction), y + step * math.sin(direction)
        points.append(Waypoint(x_m=x, y_m=y, speed_mps=draw(st.floats(0.05, 2.5) | st.just(0.0)),
                               heading_rad=draw(st.floats(-math.pi, math.pi)),
                               theta_rad=draw(st.floats(-3.0, 3.0)), omega_radps=draw(st.floats(-1.5, 1.5))))
    assume(all(a.speed_mps + b.speed_mps > 0.05 for a, b in zip(points, points[1:])))
    return mission_of(points, posture, d=draw(st.floats(0.1, 0.6)))


@pytest.mark.parametrize("posture", ["paper", "cycloidal", "quintic"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_boundary_conditions_hold_at_every_waypoint_of_random_missions(posture, data):
    mission = data.draw(missions(posture))
    try:
        traj = plan_trajectory(mission)
    except PlanningError as err:
        assert posture == "paper" and "segment" in str(err) and "cycloidal" in str(err)
        return
    check_all_waypoints(traj, mission, tol_posture=1e-6 if posture == "paper" else 1e-9)


def jumps_at_joints(traj: Trajectory, names: list[str], eps: float = 1e-9) -> dict[str, np.ndarray]:
    t = np.array([seg.t0_s for seg in traj.segments[1:]])
    after, before = traj.sample(t + eps), traj.sample(t - eps)
    return {n: np.abs(getattr(after, n) - getattr(before, n)) for n in names}


@pytest.mark.parametrize("name", ["table2", "table3"])
def test_position_velocity_path_accel_and_posture_are_continuous_at_joints(name):
    traj = plan_trajectory(load_mission(EXAMPLES / f"{name}.toml"))
    jumps = jumps_at_joints(traj, ["x_m", "y_m", "vx_mps", "vy_mps", "accel_mps2", "theta_rad",
                                   "omega_radps", "alpha_radps2", "s_m"])
    for name_, jump in jumps.items():
        assert np.all(jump < 1e-6), (name_, jump)  # jerk x 2 eps is below 1e-6


def test_world_acceleration_jumps_at_joints_by_the_curvature_step():
    """G1 splicing (the paper's) leaves curvature, hence v^2 kappa, discontinuous at a joint."""
    traj = plan_trajectory(BASE)
    eps = 1e-9
    for seg, prev in zip(traj.segments[1:], traj.segments):
        after, before = traj.sample(np.array([seg.t0_s + eps])), traj.sample(np.array([seg.t0_s - eps]))
        k_after = prev.path.curve.curvature_per_m(np.array(1.0)), seg.path.curve.curvature_per_m(np.array(0.0))
        expected = seg.v_s_mps**2 * abs(float(k_after[1]) - float(k_after[0]))
        got = math.hypot(after.ax_mps2[0] - before.ax_mps2[0], after.ay_mps2[0] - before.ay_mps2[0])
        assert got == pytest.approx(expected, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("posture", ["paper", "cycloidal", "quintic"])
def test_sampled_columns_are_consistent_derivatives(posture):
    traj = plan_trajectory(dataclasses.replace(BASE, path=PathConfig(d1=1 / 3, d2=1 / 3, posture=posture)))
    h = 1e-6
    t = np.linspace(0.01, traj.duration_s - 0.01, 400)
    mid, hi, lo = traj.sample(t), traj.sample(t + h), traj.sample(t - h)

    def d(name: str) -> np.ndarray:
        return (getattr(hi, name) - getattr(lo, name)) / (2 * h)
    for pos, vel in [("x_m", "vx_mps"), ("y_m", "vy_mps"), ("theta_rad", "omega_radps"), ("s_m", "speed_mps")]:
        np.testing.assert_allclose(d(pos), getattr(mid, vel), atol=1e-5)
    for vel, acc in [("vx_mps", "ax_mps2"), ("vy_mps", "ay_mps2"), ("omega_radps", "alpha_radps2"),
                     ("speed_mps", "accel_mps2")]:
        np.testing.assert_allclose(d(vel), getattr(mid, acc), atol=2e-3)
    np.testing.assert_allclose(np.hypot(mid.vx_mps, mid.vy_mps), mid.speed_mps, atol=1e-12)


def test_body_frame_velocities_are_world_velocities_rotated_by_posture():
    s = plan_trajectory(BASE).sample_at_rate(200.0)
    c, sn = np.cos(s.theta_rad), np.sin(s.theta_rad)
    np.testing.assert_allclose(s.vx_body_mps, c * s.vx_mps + sn * s.vy_mps, atol=1e-15)
    np.testing.assert_allclose(s.vy_body_mps, -sn * s.vx_mps + c * s.vy_mps, atol=1e-15)


@pytest.mark.parametrize("rate_hz", [1000.0, 333.0, 50.0])
def test_rows_are_k_over_rate_and_past_the_end_clamps_to_the_final_waypoint(rate_hz):
    traj = plan_trajectory(load_mission(EXAMPLES / "table2.toml"))  # final waypoint has v = 30 cm/s
    s = traj.sample_at_rate(rate_hz)
    rows = math.ceil(traj.duration_s * rate_hz) + 1
    assert len(s) == rows and s.t_s[-1] >= traj.duration_s
    np.testing.assert_array_equal(s.t_s, np.arange(rows) / rate_hz)
    fields = [f.name for f in dataclasses.fields(TrajectorySamples)]
    for name in fields:
        assert getattr(s, name).shape == (rows,)
    late = traj.sample(np.array([traj.duration_s, traj.duration_s + 5.0]))
    for name in fields:
        if name != "t_s":
            np.testing.assert_array_equal(getattr(late, name)[0], getattr(late, name)[1])
    final = traj.segments[-1]
    assert late.speed_mps[1] == pytest.approx(final.v_g_mps) and late.segment[1] == len(traj.segments) - 1
    assert late.x_m[1] == pytest.approx(0.16) and late.y_m[1] == pytest.approx(0.07)


def test_row_count_ignores_rounding_of_T():
    seg_traj = plan_trajectory(mission_of([Waypoint(0, 0, 1.0, 0.0), Waypoint(1.0, 0, 1.0, 0.0)]))
    assert seg_traj.duration_s == pytest.approx(1.0)
    assert len(seg_traj.sample_at_rate(1000.0)) == 1001


@pytest.mark.parametrize("rate_hz", [0.0, -1.0, math.inf, math.nan])
def test_bad_rate_is_a_planning_error(rate_hz):
    with pytest.raises(PlanningError, match="rate"):
        plan_trajectory(BASE).sample_at_rate(rate_hz)


def test_arc_length_column_runs_from_zero_to_the_total_length():
    traj = plan_trajectory(BASE)
    s = traj.sample_at_rate(1000.0)
    assert s.s_m[0] == 0.0 and s.s_m[-1] == pytest.approx(sum(g.length_m for g in traj.segments), rel=1e-12)
    assert np.all(np.diff(s.s_m) >= 0.0)
    assert np.all(np.isposinf(s.curvature_radius_m[s.segment == 4]))  # the straight


def cycloidal(mission: Mission) -> Mission:
    return dataclasses.replace(mission, path=dataclasses.replace(mission.path, posture="cycloidal"))


@pytest.mark.parametrize("posture", ["cycloidal", "quintic"])
def test_uniform_time_scale_is_an_exact_stretch(posture):
    mission = dataclasses.replace(BASE, path=PathConfig(d1=1 / 3, d2=1 / 3, posture=posture))
    mission = dataclasses.replace(mission, waypoints=tuple(
        dataclasses.replace(wp, omega_radps=0.3 * (-1) ** j) for j, wp in enumerate(mission.waypoints)))
    k = 1.7
    base, slow = plan_trajectory(mission), plan_trajectory(mission, time_scale=[k] * 6)
    assert slow.duration_s == pytest.approx(k * base.duration_s, rel=1e-12)
    t = np.linspace(0.0, base.duration_s, 777)
    a, b = base.sample(t), slow.sample(k * t)
    for name in ("x_m", "y_m", "theta_rad", "s_m", "heading_rad"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-9)
    for name in ("vx_mps", "vy_mps", "omega_radps", "speed_mps"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name) / k, atol=1e-9)
    for name in ("ax_mps2", "ay_mps2", "alpha_radps2"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name) / k**2, atol=1e-9)


def test_uneven_time_scale_keeps_the_path_and_stretches_each_segment_at_least_k():
    k = [1.0, 2.0, 1.0, 1.5, 1.5, 3.0]
    base, slow = plan_trajectory(cycloidal(BASE)), plan_trajectory(cycloidal(BASE), time_scale=k)
    for a, b, ki in zip(base.segments, slow.segments, k):
        np.testing.assert_array_equal(a.control_points_m, b.control_points_m)
        assert b.duration_s >= ki * a.duration_s * (1 - 1e-12)
    # divided by c_j = max(k_{j-1}, k_j): waypoint 2 sits between k = 2 and k = 1
    assert slow.segments[2].v_s_mps == pytest.approx(BASE.waypoints[2].speed_mps / 2.0)
    jumps = jumps_at_joints(slow, ["x_m", "y_m", "vx_mps", "vy_mps", "accel_mps2", "omega_radps", "alpha_radps2"])
    assert all(np.all(j < 1e-6) for j in jumps.values())


@pytest.mark.parametrize("time_scale", [[1.0] * 5, [1.0] * 7, [0.9] + [1.0] * 5, [math.nan] * 6, [math.inf] * 6])
def test_bad_time_scale_is_a_planning_error(time_scale):
    with pytest.raises(PlanningError, match="time_scale"):
        plan_trajectory(BASE, time_scale=time_scale)


def test_singular_paper_segment_names_segment_T_and_the_alternatives():
    # a straight 1 m at v_s = v_g = 1/pi m/s lasts T = pi s, and turns by 90 deg on the way
    wps = [Waypoint(0.0, 0.0, 1 / math.pi, 0.0, 0.0), Waypoint(1.0, 0.0, 1 / math.pi, 0.0, math.pi / 2)]
    with pytest.raises(PlanningError) as info:
        plan_trajectory(mission_of(wps, "paper"))
    message = str(info.value)
    for needle in ("segment 0", "T = 3.14159 s", '"cycloidal"', '"quintic"', "path.posture"):
        assert needle in message
    for posture in ("cycloidal", "quintic"):
        traj = plan_trajectory(mission_of(wps, posture))
        assert traj.duration_s == pytest.approx(math.pi) and traj.segments[0].posture == posture
        end = traj.sample(np.array([math.pi]))
        assert end.theta_rad[0] == pytest.approx(math.pi / 2, abs=1e-12)


def test_sampling_is_independent_of_batching():
    traj = plan_trajectory(BASE)
    t = np.array([0.0, 0.5, 3.3913, 5.0, 7.77, 10.0, 20.0])
    batch = traj.sample(t)
    for i, ti in enumerate(t):
        one = traj.sample(np.array([ti]))
        for f in dataclasses.fields(TrajectorySamples):
            assert getattr(one, f.name)[0] == getattr(batch, f.name)[i]


def test_non_finite_sample_time_is_a_planning_error():
    with pytest.raises(PlanningError, match="finite"):
        plan_trajectory(BASE).sample(np.array([0.0, math.nan]))


def test_speed_never_rounds_below_zero_at_a_stop():
    s = plan_trajectory(BASE).sample_at_rate(1000.0)  # Table 3 ends at v = 0
    assert np.all(s.speed_mps >= 0.0) and s.speed_mps[-1] == 0.0


def test_per_waypoint_d_overrides_apply_to_the_segment_that_starts_there():
    wps = list(BASE.waypoints)
    wps[2] = dataclasses.replace(wps[2], d1=0.1, d2=0.6)
    traj = plan_trajectory(dataclasses.replace(BASE, waypoints=tuple(wps)))
    a, b = wps[2], wps[3]
    dist = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    cps = traj.segments[2].control_points_m
    assert math.hypot(*(cps[1] - cps[0])) == pytest.approx(0.1 * dist)
    assert math.hypot(*(cps[3] - cps[2])) == pytest.approx(0.6 * dist)
    other = traj.segments[1].control_points_m
    assert math.hypot(*(other[1] - other[0])) == pytest.approx(
        math.hypot(wps[2].x_m - wps[1].x_m, wps[2].y_m - wps[1].y_m) / 3)
