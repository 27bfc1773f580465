"""``[path] speed`` and ``[robot] max_wheel_jerk`` from the mission file to ``plan``'s report:
the keys, their one-line refusals, and the comparison with the paper's law."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from streamer.errors import MissionError
from streamer.mission import parse_mission
from streamer.table import SetpointTable
from tests.fastest_missions import fastest_doc, to_toml
from tests.helpers import EXAMPLES, assert_bad_input, run_cli

ROBOT = """[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.20
max_wheel_speed = 60.0
max_wheel_accel = 400.0
"""


def two(path: str = "", v0: str = "0", v1: str = "0", robot_extra: str = "", wp0: str = "") -> str:
    return (f"[path]\n{path}\n{ROBOT}{robot_extra}\n[[waypoints]]\nx = 0.0\ny = 0.0\nv = {v0}\n"
            f"heading = 0\n{wp0}\n[[waypoints]]\nx = 2.0\ny = 0.0\nv = {v1}\nheading = 0\n")


def test_the_default_is_the_papers_law_and_v_0_at_both_ends_names_speed_fastest(tmp_path):
    mission = tmp_path / "m.toml"
    mission.write_text(two())
    proc = run_cli("plan", mission, "-o", tmp_path / "t.npz")
    assert_bad_input(proc, str(mission), "waypoints[1].v", "Eq. (21)", 'speed = "fastest"')
    assert not (tmp_path / "t.npz").exists()


def test_rest_to_rest_plans_with_speed_fastest_and_says_the_papers_law_cannot(tmp_path):
    mission = tmp_path / "m.toml"
    mission.write_text(two('speed = "fastest"'))
    out = tmp_path / "t.npz"
    proc = run_cli("plan", mission, "-o", out)
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("fastest: "))
    assert re.fullmatch(r"fastest: 0\.8\d s; the paper's law: undefined \(v = 0 at both ends of segment 0\)",
                        line), line
    table = SetpointTable.load(out)
    assert table.wheel_radps[0].tolist() == [0.0, 0.0, 0.0] and np.all(table.wheel_radps[-1] == 0.0)
    assert "fastest under the wheel limits" in proc.stdout and "within limits" in proc.stdout


def test_plan_gives_the_papers_time_beside_the_fastest_for_the_case_study(tmp_path):
    mission = tmp_path / "t3.toml"
    mission.write_text(to_toml(fastest_doc("table3")))
    proc = run_cli("plan", mission, "-o", tmp_path / "t.npz")
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("fastest: "))
    fastest, paper = (float(x) for x in re.fullmatch(r"fastest: ([\d.]+) s; the paper's law: ([\d.]+) s",
                                                      line).groups())
    reference = run_cli("plan", EXAMPLES / "table3.toml", "-o", tmp_path / "p.npz")
    total = next(ln for ln in reference.stdout.splitlines() if ln.startswith("total "))
    assert f"in {paper:.2f}" in f"in {float(total.split()[-2]):.2f}"  # 10.70 s, as planned by itself
    assert fastest < paper


@pytest.mark.parametrize("text, field, needles", [
    (two('speed = "quickest"'), "path.speed", ["'quickest'", "fastest"]),
    (two('speed = "fastest"\nposture = "paper"'), "path.posture", ['posture = "paper"', 'speed = "fastest"']),
    (two('speed = "fastest"', robot_extra="max_wheel_jerk = -5\n"), "robot.max_wheel_jerk", ["> 0"]),
    (two('speed = "fastest"', wp0="omega = 1"), "waypoints[0].omega", ["v > 0"]),
], ids=["unknown-law", "paper-posture", "negative-jerk", "omega-at-rest"])
def test_bad_speed_settings_are_one_line_naming_the_key(tmp_path, text, field, needles):
    mission = tmp_path / "m.toml"
    mission.write_text(text)
    proc = run_cli("plan", mission, "-o", tmp_path / "t.npz")
    assert_bad_input(proc, str(mission), field, *needles)


def test_an_interior_v_may_be_left_out_with_fastest_only():
    doc = fastest_doc("table2", interior_v=False, constant_posture=True)
    mission = parse_mission(to_toml(doc).encode(), source="m.toml")
    assert mission.waypoints[1].speed_mps == math.inf and mission.path.posture == "cycloidal"
    doc["path"]["speed"] = "paper"
    doc["path"]["posture"] = "quintic"
    with pytest.raises(MissionError, match=r"waypoints\[1\]\.v.*missing"):
        parse_mission(to_toml(doc).encode(), source="m.toml")
    doc["path"]["speed"] = "fastest"
    doc["waypoints"][0].pop("v")  # the ends' v are the boundary speeds: never optional
    with pytest.raises(MissionError, match=r"waypoints\[0\]\.v.*missing"):
        parse_mission(to_toml(doc).encode(), source="m.toml")


def test_max_wheel_jerk_is_read_in_rad_per_s3_and_kept_out_of_tables_without_it(tmp_path):
    mission = parse_mission(two('speed = "fastest"', robot_extra="max_wheel_jerk = 20000\n").encode())
    assert mission.robot.max_wheel_jerk_radps3 == 20000.0
    plain = tmp_path / "plain.toml"
    plain.write_text(two('speed = "fastest"'))
    proc = run_cli("plan", plain, "-o", tmp_path / "t.npz")
    assert proc.returncode == 0, proc.stderr
    with np.load(tmp_path / "t.npz") as arrays:
        meta = json.loads(str(arrays["meta"]))
    assert "max_wheel_jerk_radps3" not in meta["robot"] and meta["robot"]["max_wheel_accel_radps2"] == 400.0
    assert SetpointTable.load(tmp_path / "t.npz").robot.max_wheel_jerk_radps3 is None


def test_plot_titles_name_the_speed_law():
    pytest.importorskip("matplotlib")
    from streamer.plot import data_from_mission
    mission = parse_mission(two('speed = "fastest"').encode(), source="two.toml")
    assert "speed fastest" in data_from_mission(mission).title
