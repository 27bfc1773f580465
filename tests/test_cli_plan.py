"""``omnistream plan``: the real command in a subprocess (planner columns, summary, bad input)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.helpers import EXAMPLES, assert_bad_input, run_cli

COLUMNS = ("t", "x", "y", "theta", "vx", "vy", "omega", "vx_body", "vy_body")


def test_plan_table3_writes_columns_and_prints_summary(tmp_path):
    out = tmp_path / "out.npz"
    proc = run_cli("plan", EXAMPLES / "table3.toml", "-o", out)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    segment_lines = [ln for ln in lines if ln.split() and ln.split()[0].isdigit()]
    assert [int(ln.split()[0]) for ln in segment_lines] == [0, 1, 2, 3, 4, 5]
    assert segment_lines[4].split()[1:3] == ["1.0000", "1.0000"]  # the straight 100 cm at 110->90 cm/s
    with np.load(out, allow_pickle=False) as table:
        meta = json.loads(str(table["meta"]))
        rows = meta["rows"]
        assert rows == math.ceil(meta["duration_s"] * 1000) + 1
        for name in COLUMNS:
            assert table[name].shape == (rows,) and table[name].dtype == np.float64
        assert table["t"][1] == pytest.approx(1e-3)
        assert (table["x"][-1], table["y"][-1]) == pytest.approx((8.0, 4.0))


@pytest.mark.parametrize("rate", ["0", "-5", "20001", "nan", "fast"])
def test_bad_rate_is_refused_naming_the_option(tmp_path, rate):
    out = tmp_path / "out.npz"
    proc = run_cli("plan", EXAMPLES / "table3.toml", "-o", out, "--rate", rate)
    assert_bad_input(proc, "--rate")
    assert not out.exists()


SINGULAR = """# a straight 1 m at 1/pi m/s each end: T = 2S/(v_s + v_g) = pi s, turning 90 deg
[path]
posture = "{posture}"
[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.2
max_wheel_speed = 60.0
max_wheel_accel = 400.0
[[waypoints]]
x = 0.0
y = 0.0
v = 0.3183098861837907
heading = 0.0
theta = 0.0
[[waypoints]]
x = 1.0
y = 0.0
v = 0.3183098861837907
heading = 0.0
theta = 1.5707963267948966
"""


def test_singular_paper_segment_is_refused_with_segment_T_and_alternatives(tmp_path):
    mission = tmp_path / "singular.toml"
    mission.write_text(SINGULAR.format(posture="paper"))
    out = tmp_path / "out.npz"
    proc = run_cli("plan", mission, "-o", out)
    assert_bad_input(proc, str(mission), "segment 0", "T = 3.14159 s", "cycloidal", "quintic", "path.posture")
    assert not out.exists() and list(tmp_path.iterdir()) == [mission]


@pytest.mark.parametrize("posture", ["cycloidal", "quintic"])
def test_singular_T_plans_with_the_alternatives(tmp_path, posture):
    mission = tmp_path / "singular.toml"
    mission.write_text(SINGULAR.format(posture=posture))
    out = tmp_path / "out.npz"
    proc = run_cli("plan", mission, "-o", out, "--rate", "100")
    assert proc.returncode == 0, proc.stderr
    assert "3.1416" in proc.stdout and posture in proc.stdout
    with np.load(out, allow_pickle=False) as table:
        assert table["t"].size == 316  # ceil(pi * 100) + 1
        assert table["theta"][-1] == pytest.approx(math.pi / 2)


def test_missing_mission_is_bad_input(tmp_path):
    proc = run_cli("plan", tmp_path / "nope.toml", "-o", tmp_path / "out.npz")
    assert_bad_input(proc, "nope.toml")
