"""Wheel limit checks: finite differences, peaks, violations, the stretch factor."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import streamer.tablebuild
from streamer.errors import PlanningError
from streamer.limits import (check_limits, peak, required_time_scale, violations,
                             wheel_accel_radps2)
from streamer.mission import parse_mission

from .helpers import EXAMPLES
from .tablemaker import robot

RATE_HZ = 1000.0


def sine_wheels(amplitude: float, freq_radps: float, duration_s: float = 2.0) -> tuple:
    t_s = np.arange(round(duration_s * RATE_HZ) + 1) / RATE_HZ
    wheels = np.column_stack([amplitude * np.sin(freq_radps * t_s), -0.5 * amplitude * np.cos(
        freq_radps * t_s), np.zeros_like(t_s)])
    return t_s, wheels


def test_finite_difference_acceleration_matches_the_derivative() -> None:
    t_s, wheels = sine_wheels(10.0, 3.0)
    accel = wheel_accel_radps2(wheels, RATE_HZ)
    exact = 30.0 * np.cos(3.0 * t_s)
    # central differences inside (O(h^2)), one-sided at the two ends (O(h))
    assert np.abs(accel[1:-1, 0] - exact[1:-1]).max() < 1e-4
    assert np.abs(accel[[0, -1], 0] - exact[[0, -1]]).max() < 0.5


def test_peak_uses_magnitude_and_names_row_time_and_wheel() -> None:
    t_s = np.arange(5) / RATE_HZ
    values = np.array([[1.0, 0], [2, 0], [0, -7], [3, 0], [0, 6]])
    assert peak(values, t_s) == peak(values, t_s, np.arange(5))
    p = peak(values, t_s)
    assert (p.value, p.row, p.wheel, p.t_s) == (7.0, 2, 1, 0.002)
    assert peak(values, t_s, np.array([3, 4])).row == 4


def test_violations_name_segment_time_and_wheel() -> None:
    t_s, wheels = sine_wheels(70.0, 1.0)
    segment = (t_s >= 1.0).astype(int)
    check = check_limits(t_s, wheels, segment, RATE_HZ, robot())  # 60 rad/s, 400 rad/s^2
    assert [(v.segment, v.quantity, v.wheel) for v in check.violations] == [(1, "speed", 0)]
    only = check.violations[0]
    assert only.t_s == pytest.approx(math.pi / 2, abs=1e-3) and only.value == pytest.approx(70.0)
    assert "segment 1: wheel w0 speed 70.000 rad/s at t = 1.571 s" in only.describe()
    assert not check.ok and check.peak_speed.value == pytest.approx(70.0)


@settings(max_examples=60, deadline=None)
@given(amplitude=st.floats(1.0, 500.0), freq=st.floats(0.2, 10.0))
@example(amplitude=180.46875, freq=0.31132140429190014)  # peak at the window's end
def test_stretching_by_the_required_factor_meets_the_limits(amplitude: float, freq: float) -> None:
    rb = robot()
    t_s, wheels = sine_wheels(amplitude, freq)
    check = check_limits(t_s, wheels, np.zeros(t_s.size, int), RATE_HZ, rb)
    (k,) = required_time_scale(check.segments, rb, 1, margin=1e-4)
    if check.ok:
        assert k == 1.0
        return
    # t -> k t: speeds / k, accelerations / k^2, resampled on the same grid (the sampled
    # peak moves by < (freq h)^2 / 2 = 5e-5 relative, inside the 1e-4 margin).  The stretched
    # window ends on the last grid point inside 2k s: rounding it up would sample the sine past
    # the image of the original window, where a slow sine's boundary peak is higher.
    stretched_t, stretched = sine_wheels(amplitude / k, freq / k,
                                         duration_s=math.floor(2.0 * k * RATE_HZ) / RATE_HZ)
    again = check_limits(stretched_t, stretched, np.zeros(stretched_t.size, int), RATE_HZ, rb)
    assert again.ok, again.violations
    assert violations(again.segments, rb) == ()


def test_required_time_scale_per_quantity() -> None:
    rb = robot()
    t_s = np.arange(3) / RATE_HZ
    check = check_limits(t_s, np.array([[120.0, 0, 0]] * 3), np.array([0, 1, 1]), RATE_HZ, rb)
    assert required_time_scale(check.segments, rb, 3, margin=0.0) == [2.0, 2.0, 1.0]


def test_stretch_that_does_not_converge_is_a_planning_error(monkeypatch: pytest.MonkeyPatch) -> None:
    text = (EXAMPLES / "table3.toml").read_text().replace(
        "max_wheel_speed = 60.0", "max_wheel_speed = 30.0").replace(
        "max_wheel_accel = 400.0", "max_wheel_accel = 50.0")
    mission = parse_mission(text.encode(), "tight.toml")
    monkeypatch.setattr(streamer.tablebuild, "MAX_STRETCH_ROUNDS", 1)  # this mission needs two
    with pytest.raises(PlanningError, match=r"tight.toml: path.scale_time: stretching time"):
        streamer.tablebuild.build_table(mission, scale_time=True)


def test_table3_tight_limits_need_stretch(tmp_path: Path) -> None:
    text = (EXAMPLES / "table3.toml").read_text().replace(
        "max_wheel_speed = 60.0", "max_wheel_speed = 30.0")
    table, report = streamer.tablebuild.build_table(parse_mission(text.encode(), "t.toml"),
                                               scale_time=True)
    assert report.stretched and report.unscaled_limits is not None
    assert not report.unscaled_limits.ok and report.ok
    assert report.duration_s > report.unscaled_duration_s
    assert np.abs(table.wheel_radps).max() <= 30.0
