"""build_table and ``omnistream plan``: the Table 3 case study, limits, --scale-time, int16."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from streamer.errors import PlanningError
from tests.tablemaker import integrate_pose
from streamer.limits import wheel_accel_radps2
from streamer.mission import load_mission, parse_mission
from streamer.table import SetpointTable
from streamer.tablebuild import build_table

from .helpers import EXAMPLES, assert_bad_input, run_cli
from .test_dumps import build_and_run, summary

TABLE3 = EXAMPLES / "table3.toml"


def table3_variant(tmp_path: Path, name: str = "variant.toml", **replace: str) -> Path:
    """Table 3 with some lines of its TOML replaced (old line -> new line)."""
    text = TABLE3.read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


TIGHT = {"max_wheel_speed = 60.0": "max_wheel_speed = 30.0",
         "max_wheel_accel = 400.0": "max_wheel_accel = 50.0"}


@pytest.fixture(scope="module")
def table3() -> tuple[SetpointTable, object]:
    return build_table(load_mission(TABLE3))


def test_table3_rows_and_wheel_columns(table3) -> None:
    table, report = table3
    assert table.rows == math.ceil(report.duration_s * 1000) + 1
    assert table.wheel_radps.shape == (table.rows, 3)
    np.testing.assert_array_equal(table.t_s, np.arange(table.rows) / 1000)
    assert (table.x_m[-1], table.y_m[-1]) == pytest.approx((8.0, 4.0))  # final waypoint, clamped


def test_wheel_columns_are_the_spec_formula(table3) -> None:
    table, _ = table3
    phi = np.radians([90.0, 210.0, 330.0])
    expected = (np.sin(phi) * table.vx_body_mps[:, None] - np.cos(phi) * table.vy_body_mps[:, None]
                - 0.20 * table.omega_radps[:, None]) / 0.05
    np.testing.assert_allclose(table.wheel_radps, expected, rtol=0, atol=1e-12)


def test_table3_is_within_its_limits(table3) -> None:
    table, report = table3
    assert report.ok and not report.stretched
    assert report.limits.peak_speed.value == pytest.approx(np.abs(table.wheel_radps).max())
    accel = wheel_accel_radps2(table.wheel_radps, table.rate_hz)
    assert report.limits.peak_accel.value == pytest.approx(np.abs(accel).max())
    assert [s.index for s in report.limits.segments] == list(range(6))


def test_dead_reckoning_the_table_follows_the_pose(table3) -> None:
    table, _ = table3
    pose0 = (table.x_m[0], table.y_m[0], table.theta_rad[0])
    poses = integrate_pose(table.kinematics, table.wheel_radps[:-1], table.period_s, pose0)
    # zero-order hold lags by at most half a step at 2 m/s; the end matches the final waypoint
    assert np.abs(poses[:, 0] - table.x_m).max() < 2e-3
    assert np.abs(poses[:, 1] - table.y_m).max() < 2e-3
    np.testing.assert_allclose(poses[-1], (8.0, 4.0, math.radians(60)), atol=1e-5)


@pytest.mark.parametrize("rate", ["1000", "250", "333.3"])
def test_plan_cli_writes_the_full_table(tmp_path: Path, rate: str) -> None:
    out = tmp_path / "t3.npz"
    proc = run_cli("plan", TABLE3, "-o", out, "--rate", rate)
    assert proc.returncode == 0, proc.stderr
    table = SetpointTable.load(out)
    _, report = build_table(load_mission(TABLE3), rate_hz=float(rate))
    assert table.rows == math.ceil(report.duration_s * float(rate)) + 1 == report.rows
    assert table.robot == load_mission(TABLE3).robot
    assert "peak 38." in proc.stdout and "within limits" in proc.stdout
    assert f"crc32 0x{table.crc32:08x}" in proc.stdout


def test_plan_then_export_csv_matches_spec(tmp_path: Path) -> None:
    assert run_cli("plan", TABLE3, "-o", tmp_path / "t3.npz").returncode == 0
    proc = run_cli("export", tmp_path / "t3.npz", "--format", "csv", "-o", tmp_path / "t3.csv")
    assert proc.returncode == 0, proc.stderr
    lines = (tmp_path / "t3.csv").read_text().splitlines()
    table = SetpointTable.load(tmp_path / "t3.npz")
    assert lines[0].startswith("# units: t s, x m")  # the units line, then the header
    assert lines[1] == "t,x,y,theta,vx,vy,omega,vx_body,vy_body,w0,w1,w2"
    assert len(lines) == table.rows + 2
    last = [float(v) for v in lines[-1].split(",")]
    # SI units: metres, radians, rad/s (the mission is in cm and deg)
    assert last[0] == (table.rows - 1) / 1000
    assert last[1:4] == pytest.approx([8.0, 4.0, math.radians(60)])


def test_violations_are_reported_and_nothing_is_written(tmp_path: Path) -> None:
    mission = table3_variant(tmp_path, **TIGHT)
    out = tmp_path / "t.npz"
    proc = run_cli("plan", mission, "-o", out)
    assert_bad_input(proc, "variant.toml", "robot.max_wheel_speed", "--scale-time")
    assert not out.exists()
    assert "violation: segment 0: wheel w0 speed 38.642 rad/s at t = 3.347 s" in proc.stdout
    assert "segment 3: wheel w1 accel" in proc.stdout
    proc = run_cli("plan", mission, "-o", out, "--allow-violations")
    assert proc.returncode == 0 and "LIMITS EXCEEDED" in proc.stdout and out.exists()


def path_position_m(trajectory, s_m: np.ndarray) -> np.ndarray:
    """Position (m) of ``trajectory``'s path at arc length s_m, from its Bezier segments."""
    out = np.empty((s_m.size, 2))
    starts = np.array([seg.s0_m for seg in trajectory.segments])
    index = np.clip(np.searchsorted(starts, s_m, side="right") - 1, 0, len(starts) - 1)
    for seg in trajectory.segments:
        rows = index == seg.index
        local = np.clip(s_m[rows] - seg.s0_m, 0.0, seg.length_m)
        out[rows] = seg.path.curve.point_m(seg.path.u_at(local))
    return out


@pytest.mark.parametrize("how", ["option", "mission"])
def test_scale_time_holds_the_limits_on_the_same_path(tmp_path: Path, how: str) -> None:
    extra = {} if how == "option" else {"posture = \"paper\"": "posture = \"paper\"\nscale_time = true"}
    mission_path = table3_variant(tmp_path, **TIGHT, **extra)
    out = tmp_path / "t.npz"
    proc = run_cli("plan", mission_path, "-o", out, *(["--scale-time"] if how == "option" else []))
    assert proc.returncode == 0, proc.stderr
    assert "time stretched to hold the wheel limits (same path): 10.7031 s -> " in proc.stdout
    table = SetpointTable.load(out)
    assert np.abs(table.wheel_radps).max() <= 30.0
    assert np.abs(wheel_accel_radps2(table.wheel_radps, table.rate_hz)).max() <= 50.0
    # same path: every stretched row lies on the unstretched path at its own arc length
    mission = load_mission(mission_path)
    _, stretched = build_table(mission, scale_time=True)
    _, original = build_table(mission, scale_time=False)
    s_m = stretched.trajectory.sample(table.t_s).s_m
    on_path = path_position_m(original.trajectory, s_m)
    assert np.abs(on_path - np.column_stack([table.x_m, table.y_m])).max() < 1e-6
    assert stretched.duration_s > original.duration_s
    assert [s.time_scale for s in table.segments] == pytest.approx(stretched.segment_stretch)


def test_scale_time_leaves_a_feasible_mission_alone(table3) -> None:
    table, _ = table3
    stretched, report = build_table(load_mission(TABLE3), scale_time=True)
    assert not report.stretched
    np.testing.assert_array_equal(stretched.payload_lsb(), table.payload_lsb())


def test_int16_overflow_is_a_planning_error(tmp_path: Path) -> None:
    mission = table3_variant(tmp_path, **{"max_wheel_accel = 400.0":
                                          "max_wheel_accel = 400.0\ngear_ratio = 10"})
    out = tmp_path / "t.npz"
    assert_bad_input(run_cli("plan", mission, "-o", out), "variant.toml", "stream.scale",
                     "[stream] scale = 0.02")
    assert not out.exists()
    with pytest.raises(PlanningError, match=r"wheel w0 needs 38642 LSB at t = 3\.3\d\d s"):
        build_table(load_mission(mission))


@pytest.mark.parametrize("robot,wheels", [
    ('kind = "omni4"\nbase_radius = 0.2', 4),
    ('kind = "mecanum"\nhalf_length = 0.2\nhalf_width = 0.15', 4),
    ('kind = "omni"\nbase_radius = 0.2\nwheel_angles = [0, 72, 144, 216, 288]', 5),
])
def test_other_bases_plan(tmp_path: Path, robot: str, wheels: int) -> None:
    text = TABLE3.read_text().replace('kind = "omni3"', robot).replace(
        "base_radius = 0.20       # m, centre to wheel contact\n", "")
    mission = parse_mission(text.encode(), "base.toml")
    table, report = build_table(mission, rate_hz=200)
    assert table.wheel_radps.shape == (report.rows, wheels)
    table.save(tmp_path / "t.npz")
    assert SetpointTable.load(tmp_path / "t.npz").robot == mission.robot
    vx, vy, omega = table.kinematics.forward(table.wheel_radps)
    np.testing.assert_allclose(np.column_stack([vx, vy, omega]),
                               np.column_stack([table.vx_body_mps, table.vy_body_mps,
                                                table.omega_radps]), rtol=0, atol=1e-12)


@pytest.mark.usefixtures("gcc_tool")
def test_planned_table3_header_compiles_and_checks_its_crc(tmp_path: Path) -> None:
    assert run_cli("plan", TABLE3, "-o", tmp_path / "t3.npz").returncode == 0
    proc = run_cli("export", tmp_path / "t3.npz", "--format", "c-header", "-o", tmp_path / "t3.h")
    assert proc.returncode == 0, proc.stderr
    table = SetpointTable.load(tmp_path / "t3.npz")
    build = tmp_path / "build"
    build.mkdir()
    result = build_and_run((tmp_path / "t3.h").read_text(), build)
    assert result.returncode == 0, result.stderr
    first, routine = result.stdout.strip().splitlines()
    assert first == summary(table.payload_lsb(), 1_000_000, 0.01)
    assert routine.endswith(f"table=0x{table.crc32:08x}")  # the header's own CRC routine agrees
    assert not proc.stderr  # Table 3 ends at rest: no warning about a moving last row
