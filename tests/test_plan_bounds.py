"""Bounded planning: absurd numbers are bad input naming the waypoint field, the rows and
memory are estimated before anything is allocated, and the estimate is the table's size."""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from streamer.budget import DEFAULT_MAX_ROWS, bytes_per_row, estimated_rows
from streamer.mission import load_mission, parse_mission
from streamer.tablebuild import build_table

from .helpers import EXAMPLES, assert_bad_input, cli_env, run_cli

TABLE3 = EXAMPLES / "table3.toml"
MEMORY_CAP_BYTES = 1500 * 2**20  # a planner that allocates first would die under this cap


def with_waypoint(i: int, key: str, value: str, text: str | None = None) -> str:
    """Table 3 with waypoints[i].key = value."""
    parts = (text or TABLE3.read_text()).split("[[waypoints]]")
    body, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", parts[i + 1], count=1, flags=re.M)
    assert n == 1
    parts[i + 1] = body
    return "[[waypoints]]".join(parts)


def plan_capped(tmp_path: Path, text: str, *args: str) -> subprocess.CompletedProcess:
    """``omnistream plan`` of ``text`` under an address-space cap (so a blow-up fails fast)."""
    mission = tmp_path / "m.toml"
    mission.write_text(text)

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP_BYTES, MEMORY_CAP_BYTES))

    return subprocess.run([sys.executable, "-m", "streamer", "plan", str(mission), "-o",
                           str(tmp_path / "t.npz"), *args], env=cli_env(), capture_output=True,
                          text=True, timeout=300, preexec_fn=cap)


EXTREMES = [
    # (waypoint, key, value, the field named, a word of the reason)
    (1, "x", "1e300", "waypoints[1].x", "out of range"),
    (1, "y", "-1e300", "waypoints[1].y", "out of range"),
    (1, "v", "1e308", "waypoints[1].v", "out of range"),
    (1, "v", "1e9", "waypoints[1].v", "out of range"),
    (1, "v", "1e-300", "waypoints[1].v", "rows"),
    (2, "theta", "1e300", "waypoints[2].theta", "out of range"),
    (2, "heading", "1e300", "waypoints[2].heading", "out of range"),
    (2, "omega", "1e300", "waypoints[2].omega", "out of range"),
]


@pytest.mark.parametrize("i,key,value,field,reason", EXTREMES)
def test_an_extreme_waypoint_number_names_its_field(tmp_path: Path, i: int, key: str, value: str,
                                                    field: str, reason: str) -> None:
    proc = plan_capped(tmp_path, with_waypoint(i, key, value))
    assert_bad_input(proc, field, reason, "fix:")
    assert not (tmp_path / "t.npz").exists()


def test_huge_scale_factor_names_d1(tmp_path: Path) -> None:
    text = TABLE3.read_text().replace("d1 = 0.3333333333333333", "d1 = 1e6")
    assert_bad_input(plan_capped(tmp_path, text), "path.d1", "fix:")
    # within the range, a d1 that makes a path far longer than its chord is blamed by the budget
    text = TABLE3.read_text().replace("d1 = 0.3333333333333333", "d1 = 1000")
    proc = plan_capped(tmp_path, text, "--rate", "20000")
    assert_bad_input(proc, "path.d1", "times its chord", "rows", "--max-rows")


def test_crawling_first_waypoints_are_refused_with_the_rows_and_gib(tmp_path: Path) -> None:
    text = with_waypoint(0, "v", "0.001", with_waypoint(1, "v", "0.001"))
    proc = plan_capped(tmp_path, text)
    assert_bad_input(proc, "waypoints[0].v", "waypoints[1].v", "rows", "GiB", "--max-rows")
    rows = float(re.search(r"would have ([0-9.e+]+) rows", proc.stderr).group(1))
    # independent of the planner: 2 S / (v_s + v_g) with S >= the chord of segment 0
    chord_m = np.hypot(6.50 - 3.26, 1.50 - 0.50)
    assert rows > 2 * chord_m / 2e-5 * 1000


def test_one_slow_first_waypoint_is_a_fine_mission(tmp_path: Path) -> None:
    proc = plan_capped(tmp_path, with_waypoint(0, "v", "0.001"))
    assert proc.returncode == 0, proc.stderr


def test_a_micrometre_segment_names_the_distance_and_a_fast_one_the_speed(tmp_path: Path) -> None:
    tiny = with_waypoint(1, "y", "50", with_waypoint(1, "x", "326.0001"))
    assert_bad_input(plan_capped(tmp_path, tiny), "waypoints[1].x, y", "less than one period")
    fast = with_waypoint(1, "v", "90000")  # 900 m/s over 3.4 m: T = 7.5 ms
    proc = plan_capped(tmp_path, fast, "--rate", "100")
    assert_bad_input(proc, "waypoints[1].v", "less than one period", "T = ")


@pytest.mark.parametrize("rate", ["0.001", "0.5", "0", "-5", "nan", "inf", "1e9"])
def test_absurd_rates_are_refused(tmp_path: Path, rate: str) -> None:
    assert_bad_input(run_cli("plan", TABLE3, "-o", tmp_path / "t.npz", "--rate", rate), "--rate")
    assert not (tmp_path / "t.npz").exists()


def test_mission_rate_below_one_hz_is_refused() -> None:
    text = TABLE3.read_text().replace("rate_hz = 1000", "rate_hz = 0.001")
    with pytest.raises(Exception) as info:
        parse_mission(text.encode(), "m.toml")
    assert "stream.rate_hz" in str(info.value) and "1 Hz" in str(info.value)


def test_max_rows_refuses_and_raises(tmp_path: Path) -> None:
    proc = run_cli("plan", TABLE3, "-o", tmp_path / "t.npz", "--max-rows", "10000")
    assert_bad_input(proc, "10705 rows", "--max-rows 10000")
    assert not (tmp_path / "t.npz").exists()
    proc = run_cli("plan", TABLE3, "-o", tmp_path / "t.npz", "--max-rows", "10705")
    assert proc.returncode == 0, proc.stderr
    for bad in ("0", "1", "lots", "-3"):
        assert_bad_input(run_cli("plan", TABLE3, "-o", tmp_path / "u.npz", "--max-rows", bad),
                         "--max-rows")


@pytest.mark.parametrize("rate_hz", [1.0, 7.0, 100.0, 333.0, 1000.0, 2500.0])
def test_the_row_estimate_is_the_table_row_count(rate_hz: float) -> None:
    mission = load_mission(TABLE3)
    table, report = build_table(mission, rate_hz=rate_hz)
    assert estimated_rows(report.duration_s, rate_hz) == table.rows
    # the memory estimate covers every array the table holds
    held = sum(np.asarray(getattr(table, a)).nbytes for a in
               ("t_s", "x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "omega_radps",
                "vx_body_mps", "vy_body_mps", "wheel_radps", "segment")) + table.payload_lsb().nbytes
    assert bytes_per_row(table.n_wheels) * table.rows >= held


def test_default_limit_is_a_budget_not_a_ceiling_on_real_missions() -> None:
    # the paper's case at the highest rate is far inside the default
    assert estimated_rows(10.7031, 20_000) < DEFAULT_MAX_ROWS


def test_a_notepad_bom_is_accepted(tmp_path: Path) -> None:
    mission = tmp_path / "bom.toml"
    mission.write_bytes(b"\xef\xbb\xbf" + TABLE3.read_bytes())
    proc = run_cli("plan", mission, "-o", tmp_path / "t.npz")
    assert proc.returncode == 0, proc.stderr
    plain = load_mission(TABLE3)
    assert load_mission(mission).waypoints == plain.waypoints


@pytest.mark.parametrize("old,new,field", [
    ("wheel_radius = 0.05", "wheel_radius = 1e-300", "robot.wheel_radius"),
    ("wheel_radius = 0.05", "wheel_radius = 1e300", "robot.wheel_radius"),
    ("base_radius = 0.20", "base_radius = 1e300", "robot.base_radius"),
    ("base_radius = 0.20", "base_radius = 1e-300", "robot.base_radius"),
    ('protocol = "native"', 'protocol = "native"\nscale = 1e-300', "stream.scale"),
    ("max_wheel_speed = 60.0", "max_wheel_speed = 1e-300", "robot.max_wheel_speed"),
])
def test_extreme_robot_numbers_name_their_field_in_a_short_line(tmp_path: Path, old: str, new: str,
                                                                field: str) -> None:
    text = TABLE3.read_text().replace(old, new, 1)
    for extra in ((), ("--scale-time",)):
        proc = plan_capped(tmp_path, text, *extra)
        assert_bad_input(proc, field)
        assert len(proc.stderr) < 700, proc.stderr  # no 300-digit numbers
        assert not (tmp_path / "t.npz").exists()


def test_a_stretch_past_the_budget_blames_the_limits(tmp_path: Path) -> None:
    text = TABLE3.read_text().replace("max_wheel_accel = 400.0", "max_wheel_accel = 1e-6")
    proc = plan_capped(tmp_path, text, "--scale-time")
    assert_bad_input(proc, "robot.max_wheel_speed, robot.max_wheel_accel", "--scale-time", "rows")


def test_a_short_paper_posture_segment_says_which_speed_made_it_short(tmp_path: Path) -> None:
    proc = plan_capped(tmp_path, with_waypoint(1, "v", "90000"))  # 900 m/s over 3.4 m: 7.5 ms
    assert_bad_input(proc, "path.posture", "waypoints[1].v = 900 m/s", "S = 3.391 m")


def test_more_rows_than_memory_is_refused_even_with_a_raised_max_rows(tmp_path: Path) -> None:
    from streamer.budget import available_memory_bytes
    if available_memory_bytes() is None:
        pytest.skip("no /proc/meminfo")
    text = with_waypoint(0, "v", "0.001", with_waypoint(1, "v", "0.001"))
    proc = plan_capped(tmp_path, text, "--max-rows", str(10**15))
    assert_bad_input(proc, "GiB this machine has available", "waypoints[1].v")


def test_a_400_digit_integer_names_its_field(tmp_path: Path) -> None:
    for old, new, field in (("x = 650", "x = 1" + "0" * 400, "waypoints[1].x"),
                            ("rate_hz = 1000", "rate_hz = 1" + "0" * 400, "stream.rate_hz")):
        proc = plan_capped(tmp_path, TABLE3.read_text().replace(old, new, 1))
        assert_bad_input(proc, field, "401 digits")


def test_an_endless_device_is_not_read_as_a_mission(tmp_path: Path) -> None:
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero")

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP_BYTES, MEMORY_CAP_BYTES))
    proc = subprocess.run([sys.executable, "-m", "streamer", "plan", "/dev/zero", "-o",
                           str(tmp_path / "t.npz")], env=cli_env(), capture_output=True, text=True,
                          timeout=120, preexec_fn=cap)
    assert_bad_input(proc, "/dev/zero", "character device")  # refused unread: not a regular file


def test_a_regular_file_larger_than_any_mission_is_not_read_whole(tmp_path: Path) -> None:
    from streamer.mission import MAX_MISSION_BYTES
    huge = tmp_path / "huge.toml"
    with huge.open("wb") as fh:
        fh.truncate(MAX_MISSION_BYTES + 1)  # sparse: no 16 MiB written to the shared disk
    assert_bad_input(run_cli("plan", huge, "-o", tmp_path / "t.npz"), str(huge), "MiB")
