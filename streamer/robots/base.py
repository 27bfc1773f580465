"""What every robot kind shares: the ``[robot]`` config and the interface a kind implements.

A kind (``[robot] kind``) is one module of this package and one line of its registry
(:data:`streamer.robots.ROBOTS`): it reads its own geometry keys, says how many wheels it
has, gives the inverse kinematics matrix and describes itself in one line.  Everything
else about a robot (wheel radius, limits, gear ratio, directions) is common.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from ..tomltable import TomlTable


@dataclass(frozen=True)
class RobotConfig:
    """Robot geometry and limits; angles in rad, lengths in m, speeds at the wheel."""

    kind: str
    wheel_radius_m: float
    max_wheel_speed_radps: float
    max_wheel_accel_radps2: float
    base_radius_m: float | None = None
    wheel_angles_rad: tuple[float, ...] = ()  # resolved for omni kinds
    half_length_m: float | None = None
    half_width_m: float | None = None
    gear_ratio: float = 1.0
    directions: tuple[int, ...] = ()  # resolved: one +1/-1 per wheel
    # honoured by [path] speed = "fastest"; a table records it only when it is set
    max_wheel_jerk_radps3: float | None = field(default=None, metadata={"table_omit_default": True})

    @property
    def n_wheels(self) -> int:
        return robot_kind(self.kind).wheels(self)


class RobotKind(abc.ABC):
    """One ``[robot] kind``: its keys, wheel count, inverse kinematics and description."""

    name: str = ""
    sizes: tuple[str, ...] = ()  # the RobotConfig lengths (m) it uses besides wheel_radius_m

    @abc.abstractmethod
    def parse(self, robot: TomlTable) -> dict[str, Any]:
        """Its geometry keys of ``[robot]``, as RobotConfig fields in SI; raises MissionError."""

    @abc.abstractmethod
    def wheels(self, robot: RobotConfig) -> int:
        """The number of wheels."""

    @abc.abstractmethod
    def inverse_matrix(self, robot: RobotConfig) -> np.ndarray:
        """(wheels, 3): wheel rad/s per body (m/s, m/s, rad/s), wheel radius included."""

    @abc.abstractmethod
    def describe(self, robot: RobotConfig) -> str:
        """The geometry in one line (m, deg), for ``omnistream info``."""

    def check(self, robot: RobotConfig) -> tuple[str, str] | None:
        """A table's robot (meta anyone can edit): (RobotConfig field, what is wrong), or None."""
        return None


# name -> kind, in the order messages list them: one line per kind in streamer/robots/__init__.py
ROBOTS: dict[str, RobotKind] = {}


def robot_kind(name: str) -> RobotKind:
    """The kind called ``name``; raises ValueError for an unknown one."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot kind {name!r}") from None
