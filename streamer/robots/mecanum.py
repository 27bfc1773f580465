"""``kind = "mecanum"``: four mecanum wheels, in the order FL, FR, RL, RR.

The convention of ros2_controllers' ``mecanum_drive_controller``, ``k = half_length + half_width``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..tomltable import TomlTable
from .base import RobotConfig, RobotKind


def inverse_rows(half_length_m: float, half_width_m: float, wheel_radius_m: float) -> np.ndarray:
    """The (4, 3) inverse matrix of a mecanum base."""
    k = half_length_m + half_width_m
    rows = np.array([[1.0, -1.0, -k], [1.0, 1.0, k], [1.0, 1.0, -k], [1.0, -1.0, k]])
    return rows / wheel_radius_m


class Mecanum(RobotKind):
    name = "mecanum"
    sizes = ("half_length_m", "half_width_m")

    def parse(self, robot: TomlTable) -> dict[str, Any]:
        return {"half_length_m": robot.number("half_length", required=True, positive=True, unit="m"),
                "half_width_m": robot.number("half_width", required=True, positive=True, unit="m")}

    def wheels(self, robot: RobotConfig) -> int:
        return 4

    def inverse_matrix(self, robot: RobotConfig) -> np.ndarray:
        assert robot.half_length_m is not None and robot.half_width_m is not None
        return inverse_rows(robot.half_length_m, robot.half_width_m, robot.wheel_radius_m)

    def describe(self, robot: RobotConfig) -> str:
        return f"half_length {robot.half_length_m:g} m, half_width {robot.half_width_m:g} m"

    def check(self, robot: RobotConfig) -> tuple[str, str] | None:
        if robot.wheel_angles_rad:
            return "wheel_angles_rad", f"has {len(robot.wheel_angles_rad)} angle(s) for a mecanum robot"
        return None


MECANUM = Mecanum()
