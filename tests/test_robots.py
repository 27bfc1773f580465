"""Robot kinds by name: a kind added through ``streamer.robots.ROBOTS`` alone is parsed from a
mission, planned through its own inverse kinematics, checked and described from a table file,
and refused in one line where its keys are wrong; the shipped kinds are the registry's."""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from streamer.cli import main
from streamer.errors import MissionError
from streamer.kinematics import Kinematics
from streamer.mission import parse_mission
from streamer.robots import ROBOTS, RobotConfig, RobotKind
from streamer.table import SetpointTable
from streamer.tablebuild import build_table
from streamer.tomltable import TomlTable
from tests.tablemaker import TWO_WAYPOINTS


class TeeBase(RobotKind):
    """A test kind: three omni wheels in a T (front-left, front-right, tail), arms of
    ``arm_length`` from the centre; nothing of it exists outside this test."""

    name = "tee"
    sizes = ("base_radius_m",)
    ANGLES_RAD = (math.radians(45.0), math.radians(135.0), math.radians(270.0))

    def parse(self, robot: TomlTable) -> dict[str, Any]:
        return {"base_radius_m": robot.number("arm_length", required=True, positive=True, unit="m"),
                "wheel_angles_rad": self.ANGLES_RAD}

    def wheels(self, robot: RobotConfig) -> int:
        return 3

    def inverse_matrix(self, robot: RobotConfig) -> np.ndarray:
        # written out by hand, wheel by wheel, not through streamer.robots.omni
        r, arm = robot.wheel_radius_m, robot.base_radius_m
        s = math.sqrt(0.5)
        return np.array([[s, -s, -arm], [s, s, -arm], [-1.0, 0.0, -arm]]) / r

    def describe(self, robot: RobotConfig) -> str:
        return f"a tee with arms of {robot.base_radius_m:g} m"

    def check(self, robot: RobotConfig) -> tuple[str, str] | None:
        if robot.wheel_angles_rad != self.ANGLES_RAD:
            return "wheel_angles_rad", "is not the tee's"
        return None


def tee_mission(robot_lines: str = "arm_length = 0.25") -> str:
    return (f'[robot]\nkind = "tee"\nwheel_radius = 0.05\nmax_wheel_speed = 60\n'
            f'max_wheel_accel = 400\n{robot_lines}\n{TWO_WAYPOINTS}')


@pytest.fixture
def tee(monkeypatch: pytest.MonkeyPatch) -> TeeBase:
    kind = TeeBase()
    monkeypatch.setitem(ROBOTS, kind.name, kind)
    return kind


def test_a_kind_added_to_the_registry_is_parsed_and_planned_through_its_matrix(tee: TeeBase) -> None:
    mission = parse_mission(tee_mission().encode(), "tee.toml")
    robot = mission.robot
    assert robot.kind == "tee" and robot.n_wheels == 3 and robot.base_radius_m == 0.25
    assert robot.directions == (1, 1, 1)
    kin = Kinematics.from_robot(robot)
    np.testing.assert_array_equal(kin.inverse_matrix, tee.inverse_matrix(robot))
    table, _ = build_table(mission, rate_hz=100.0)
    # the wheel speeds are the tee's: its matrix applied to the planned body twist, row by row
    twist = np.column_stack([table.vx_body_mps, table.vy_body_mps, table.omega_radps])
    np.testing.assert_allclose(table.wheel_radps, twist @ tee.inverse_matrix(robot).T,
                               rtol=1e-12, atol=1e-12)
    assert np.abs(table.wheel_radps).max() > 1.0  # it moved


def test_a_kind_added_to_the_registry_survives_the_table_file_and_is_described(
        tee: TeeBase, tmp_path: Path) -> None:
    path = tmp_path / "tee.toml"
    path.write_text(tee_mission())
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["plan", str(path), "-o", str(tmp_path / "t.npz")]) == 0
        assert main(["info", str(tmp_path / "t.npz")]) == 0
    assert "robot      tee, 3 wheels, wheel_radius 0.05 m, a tee with arms of 0.25 m" in out.getvalue()
    assert SetpointTable.load(tmp_path / "t.npz").robot.kind == "tee"


def test_a_kind_added_to_the_registry_has_its_keys_checked(tee: TeeBase) -> None:
    with pytest.raises(MissionError, match=r"robot\.arm_length: is missing"):
        parse_mission(tee_mission("").encode(), "tee.toml")
    with pytest.raises(MissionError, match=r"robot\.base_radius: unknown key"):
        parse_mission(tee_mission("arm_length = 0.25\nbase_radius = 0.2").encode(), "tee.toml")
    with pytest.raises(MissionError, match="'tee'"):  # offered with the others for a bad kind
        parse_mission(tee_mission().replace('"tee"', '"teee"').encode(), "tee.toml")


def test_without_its_registry_line_the_kind_is_bad_input() -> None:
    with pytest.raises(MissionError, match=r"robot\.kind"):
        parse_mission(tee_mission().encode(), "tee.toml")


def test_the_shipped_kinds_are_the_registry_in_the_order_messages_list_them() -> None:
    assert list(ROBOTS) == ["omni3", "omni4", "mecanum", "omni"]
    assert all(name == kind.name for name, kind in ROBOTS.items())
