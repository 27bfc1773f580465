"""Omni wheels on a circle: ``omni3``, ``omni4`` (evenly spread) and ``omni`` (at ``wheel_angles``).

``omni3``: three wheels 120 deg apart from ``wheel_offset``; ``omni4``: four, 90 deg apart;
``omni``: any number >= 3 at the angles of ``wheel_angles``.

Wheel i at angle phi_i, distance R from the centre, radius r (ros2_controllers'
``omni_wheel_drive_controller``): ``w_i = (sin(phi_i) vx - cos(phi_i) vy - R omega) / r``.
An ``omni`` layout's ``wheel_angles`` must be well conditioned: the condition number of its
inverse kinematics (rotation taken at the rim, R x omega, so that it depends on the angles alone)
is at most ``MAX_LAYOUT_CONDITION`` (10).  A wheel-speed error (int16 rounding, a slipping wheel)
reaches the body's velocity amplified by up to that number: three or four wheels evenly spread
give 1.41, a T of three wheels (0, 90, 180) 2.41; ``[0, 180, 0.001]`` gives 1.6e5 and its table,
within every wheel limit, would put the base metres off its path.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ..errors import MissionError
from ..tomltable import TomlTable
from .base import RobotConfig, RobotKind

MAX_WHEEL_ANGLE_DEG = 3600.0  # wheel_offset / wheel_angles: ten turns either way
MAX_LAYOUT_CONDITION = 10.0


def layout_condition(wheel_angles_rad: Sequence[float]) -> float:
    """The condition number of an omni layout's inverse kinematics, rows (sin phi, -cos phi, -1)
    (rotation at the rim); ``inf`` for a layout that cannot drive every body twist.

    In plain floats, no LAPACK: the extreme eigenvalues of the 3 x 3 Gram matrix in closed form
    (the same answer on every machine, to rounding)."""
    rows = [(math.sin(a), -math.cos(a), -1.0) for a in wheel_angles_rad]
    g = [[math.fsum(r[i] * r[j] for r in rows) for j in range(3)] for i in range(3)]
    lo, hi = _symmetric3_extremes(g)
    return math.inf if lo <= hi * 1e-14 else math.sqrt(hi / lo)


def _symmetric3_extremes(a: list[list[float]]) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of a symmetric 3 x 3 matrix (trigonometric method)."""
    off = a[0][1] ** 2 + a[0][2] ** 2 + a[1][2] ** 2
    q = (a[0][0] + a[1][1] + a[2][2]) / 3.0
    p = math.sqrt(((a[0][0] - q) ** 2 + (a[1][1] - q) ** 2 + (a[2][2] - q) ** 2 + 2.0 * off) / 6.0)
    if p == 0.0:
        return q, q
    b = [[(a[i][j] - (q if i == j else 0.0)) / p for j in range(3)] for i in range(3)]
    det = (b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1])
           - b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0])
           + b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]))
    phi = math.acos(min(1.0, max(-1.0, det / 2.0))) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0), q + 2.0 * p * math.cos(phi)


def check_layout(wheel_angles_rad: Sequence[float], *, source: str, field: str) -> None:
    """Raises :class:`MissionError` for an omni layout whose condition number is above the bound."""
    cond = layout_condition(wheel_angles_rad)
    if cond <= MAX_LAYOUT_CONDITION:
        return
    what = ("is singular: these wheels cannot drive every body twist (x, y and rotation)"
            if math.isinf(cond) else
            f"is near-singular: its inverse kinematics has condition number {cond:.3g} (at most "
            f"{MAX_LAYOUT_CONDITION:g}): an error in the wheel speeds (rounding, slip) reaches the "
            f"base's velocity amplified up to {cond:.3g} times")
    raise MissionError(f"the wheel layout {what}", source=source, field=field,
                       fix="spread the wheels around the base, e.g. wheel_angles = [90, 210, 330]")


def inverse_rows(wheel_angles_rad: tuple[float, ...], base_radius_m: float,
                 wheel_radius_m: float) -> np.ndarray:
    """The (n, 3) inverse matrix of omni wheels at ``wheel_angles_rad``."""
    phi = np.asarray(wheel_angles_rad, dtype=np.float64)
    rows = np.column_stack([np.sin(phi), -np.cos(phi), np.full_like(phi, -base_radius_m)])
    return rows / wheel_radius_m


class _Omni(RobotKind):
    sizes = ("base_radius_m",)

    def parse(self, robot: TomlTable) -> dict[str, Any]:
        angles = self.angles(robot)
        return {"wheel_angles_rad": angles,
                "base_radius_m": robot.number("base_radius", required=True, positive=True, unit="m")}

    def angles(self, robot: TomlTable) -> tuple[float, ...]:
        raise NotImplementedError

    def wheels(self, robot: RobotConfig) -> int:
        return len(robot.wheel_angles_rad)

    def inverse_matrix(self, robot: RobotConfig) -> np.ndarray:
        assert robot.base_radius_m is not None
        return inverse_rows(robot.wheel_angles_rad, robot.base_radius_m, robot.wheel_radius_m)

    def describe(self, robot: RobotConfig) -> str:
        return (f"base_radius {robot.base_radius_m:g} m, wheel angles "
                + "/".join(f"{np.degrees(a):g}" for a in robot.wheel_angles_rad) + " deg")


class EvenOmni(_Omni):
    """``wheels`` omni wheels evenly spaced from ``wheel_offset`` (deg)."""

    def __init__(self, name: str, wheels: int, offset_deg: float) -> None:
        self.name, self.count, self.offset_deg = name, wheels, offset_deg

    def angles(self, robot: TomlTable) -> tuple[float, ...]:
        n = self.count
        offset = robot.number("wheel_offset", self.offset_deg, unit="deg",
                              max_abs=MAX_WHEEL_ANGLE_DEG)
        return tuple(math.radians(offset) + 2.0 * math.pi * i / n for i in range(n))

    def check(self, robot: RobotConfig) -> tuple[str, str] | None:
        angles = robot.wheel_angles_rad
        if len(angles) != self.count or not all(math.isfinite(a) for a in angles):
            return "wheel_angles_rad", f"has {len(angles)} angle(s) for a {self.name} robot"
        return None


class AnglesOmni(_Omni):
    """``kind = "omni"``: omni wheels at the angles of ``wheel_angles`` (deg), at least three."""

    name = "omni"

    def angles(self, robot: TomlTable) -> tuple[float, ...]:
        raw = robot.raw("wheel_angles", required=True)
        if not isinstance(raw, list) or len(raw) < 3:
            raise robot.error("wheel_angles", "must list at least three wheel angles in deg",
                              fix="write wheel_angles = [90, 210, 330]")
        for j in range(len(raw)):
            if isinstance(raw[j], bool) or not isinstance(raw[j], (int, float)) or not math.isfinite(raw[j]):
                raise robot.error("wheel_angles", f"item {j} ({raw[j]!r}) is not a finite number",
                                  fix="write angles in deg as numbers")
            if abs(raw[j]) > MAX_WHEEL_ANGLE_DEG:
                raise robot.error("wheel_angles", f"item {j} ({raw[j]:g} deg) is out of range: "
                                  f"it must be within +-{MAX_WHEEL_ANGLE_DEG:g} deg",
                                  fix="write the angles in deg, e.g. [90, 210, 330]")
        angles = tuple(math.radians(a) for a in raw)
        check_layout(angles, source=robot.source, field="robot.wheel_angles")
        return angles

    def check(self, robot: RobotConfig) -> tuple[str, str] | None:
        angles = robot.wheel_angles_rad
        if len(angles) < 3 or not all(math.isfinite(a) for a in angles):
            return "wheel_angles_rad", f"has {len(angles)} angle(s) for a {self.name} robot"
        if layout_condition(angles) > MAX_LAYOUT_CONDITION:
            return "wheel_angles_rad", (f"is a near-singular wheel layout (condition number "
                                        f"{layout_condition(angles):.3g}, at most "
                                        f"{MAX_LAYOUT_CONDITION:g})")
        return None


OMNI3 = EvenOmni("omni3", 3, 90.0)
OMNI4 = EvenOmni("omni4", 4, 45.0)
OMNI = AnglesOmni()
