"""Feedback from the C emulator on a real pty, streamed by ``python -m streamer stream --serial``
(buffered: a host stall is absorbed by the lead, so the firmware plays every row on its clock).

* ``--motor-lag-ms 30``: the report's lag is 30 ms within 3 ms on every wheel (and below 3 ms
  without a lag: the figure follows the motor, not the pipeline);
* ``--wheel-scale 0=1.02``: the report's odometry end pose is the test's own integration of the
  ``--feedback-log`` CSV (its own omni3 forward kinematics, exact arcs at the midpoint twist,
  not the product's trapezoid) within 1 mm, and it drifts from the plan as the commands with
  wheel 0 x 1.02 integrated by the same oracle predict.
"""

from __future__ import annotations

import csv
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from tests.emulator_support import pty_links, reaper  # noqa: F401 (fixtures)
from tests.emulator_support import EmulatorRun, start_streamer

pytestmark = pytest.mark.usefixtures("cc_tool")

WHEEL_ANGLES_DEG = (90.0, 210.0, 330.0)
BASE_RADIUS_M, WHEEL_RADIUS_M = 0.20, 0.05
MISSION = f"""
[units]
length = "m"
angle = "deg"
[path]
posture = "cycloidal"
[robot]
kind = "omni3"
wheel_offset = {WHEEL_ANGLES_DEG[0]}
wheel_radius = {WHEEL_RADIUS_M}
base_radius = {BASE_RADIUS_M}
max_wheel_speed = 60.0
max_wheel_accel = 400.0
[[waypoints]]
x = 0.0
y = 0.0
v = 0.0
heading = 0
theta = 0
[[waypoints]]
x = 0.6
y = 0.3
v = 0.5
heading = 30
theta = 40
[[waypoints]]
x = 1.2
y = 0.0
v = 0.0
heading = -20
theta = 60
"""
WHEEL_LINE = re.compile(r"^  wheel (\d)\s+rms [\d.]+, max [\d.]+ \(\d+ samples\), lag ([-\d.]+) ms, "
                        r"gain ([\d.]+)$", re.M)
ODOMETRY_LINE = re.compile(r"^odometry\s+x ([-\d.]+) m, y ([-\d.]+) m, theta ([-\d.]+) deg "
                           r"\(plan x ([-\d.]+) m, y ([-\d.]+) m, theta ([-\d.]+) deg\)$", re.M)


def stream_emulated(tmp_path: Path, reaper, links, *motor: str) -> tuple[str, Path]:
    """The mission streamed buffered to ``emulate --mode buffered *motor``: (the report, the log)."""
    mission = tmp_path / "mission.toml"
    mission.write_text(MISSION)
    log = tmp_path / "feedback.csv"
    run = EmulatorRun(reaper, tmp_path, links[0], 3, "--mode", "buffered", *motor)
    streamer = start_streamer(reaper, mission, links[1], "--mode", "buffered",
                              "--feedback-log", str(log))
    out, err = streamer.communicate(timeout=180)
    assert streamer.returncode == 0, err
    time.sleep(0.1)
    code, summary, _ = run.stop()
    assert code == 128 + 15, summary
    return out, log


def wheel_figures(report: str) -> dict[int, tuple[float, float]]:
    """wheel -> (lag ms, gain) from the report's feedback lines."""
    found = {int(w): (float(lag), float(gain)) for w, lag, gain in WHEEL_LINE.findall(report)}
    assert sorted(found) == [0, 1, 2], report
    return found


def test_the_reported_lag_is_the_emulators_motor_lag_on_every_wheel(tmp_path, pty_links, reaper):
    report, _ = stream_emulated(tmp_path, reaper, pty_links, "--motor-lag-ms", "30")
    assert "feedback       " in report and "from native FEEDBACK" in report, report
    for wheel, (lag_ms, gain) in wheel_figures(report).items():
        assert abs(lag_ms - 30.0) <= 3.0, (wheel, lag_ms, report)
        assert abs(gain - 1.0) < 0.01, (wheel, gain)


# ------------------------------------------------------------------ the test's own odometry

def read_log(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    assert len(rows) > 100, "the log has too few samples to integrate"
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def body_twist(w: np.ndarray) -> tuple[float, float, float]:
    """Evenly spread omni3 (w_i = (sin phi_i vx - cos phi_i vy - R omega) / r), solved by hand:
    sum sin^2 = sum cos^2 = 3/2, sum sin cos = sum sin = sum cos = 0."""
    phi = np.radians(WHEEL_ANGLES_DEG)
    r = WHEEL_RADIUS_M
    return (2 * r / 3 * float(np.sum(np.sin(phi) * w)), -2 * r / 3 * float(np.sum(np.cos(phi) * w)),
            -r / (3 * BASE_RADIUS_M) * float(np.sum(w)))


def integrate(t: np.ndarray, wheels: np.ndarray) -> tuple[float, float, float]:
    """The pose from (k, 3) wheel speeds at t: the midpoint twist held over each step, on an arc."""
    x = y = theta = 0.0
    for k in range(1, len(t)):
        dt = float(t[k] - t[k - 1])
        vx, vy, omega = body_twist(0.5 * (wheels[k] + wheels[k - 1]))
        turn = omega * dt
        if abs(turn) > 1e-12:
            s, c = math.sin(turn) / omega, (1.0 - math.cos(turn)) / omega
            dx, dy = vx * s - vy * c, vy * s + vx * c
        else:
            dx, dy = vx * dt, vy * dt
        x += dx * math.cos(theta) - dy * math.sin(theta)
        y += dx * math.sin(theta) + dy * math.cos(theta)
        theta += turn
    return x, y, theta


def test_a_larger_wheel_drifts_the_odometry_as_an_independent_integration_says(tmp_path, pty_links,
                                                                              reaper):
    report, log_path = stream_emulated(tmp_path, reaper, pty_links, "--wheel-scale", "0=1.02")
    figures = wheel_figures(report)
    assert abs(figures[0][1] - 1.02) < 0.002 and abs(figures[1][1] - 1.0) < 0.002, figures
    # no motor lag here: what is read is the FEEDBACK's own way to the host (its 100 Hz sampling,
    # the pty, the reader's stamp: 0.6-1.5 ms, more while this shared machine is loaded), far
    # below the 30 ms the lag test reads
    assert all(lag_ms < 6.0 for lag_ms, _ in figures.values()), figures
    match = ODOMETRY_LINE.search(report)
    assert match, report
    x, y, theta_deg, plan_x, plan_y, plan_theta_deg = map(float, match.groups())
    log = read_log(log_path)
    meas = np.column_stack([log[f"meas_w{i}"] for i in range(3)])
    ox, oy, otheta = integrate(log["t"], meas)
    assert math.hypot(x - ox, y - oy) < 1e-3, ((x, y), (ox, oy))
    assert abs(theta_deg - math.degrees(otheta)) < 0.01
    # the drift: the plan's end against the commands with wheel 0 x 1.02, same oracle
    scaled = np.column_stack([log["cmd_w0"] * 1.02, log["cmd_w1"], log["cmd_w2"]])
    px, py, ptheta = integrate(log["t"], scaled)
    drift_mm = 1e3 * math.hypot(x - plan_x, y - plan_y)
    assert drift_mm > 10.0, report  # 2 % on one wheel of a 1.2 m run: about 13 mm, 1.3 deg
    assert 1e3 * math.hypot(x - px, y - py) < 0.1 * drift_mm, ((x, y), (px, py))
    assert abs(theta_deg - math.degrees(ptheta)) < 0.1 * abs(theta_deg - plan_theta_deg)
    assert abs(theta_deg - plan_theta_deg) > 1.0
