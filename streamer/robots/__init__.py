"""Robot kinds by name: ``[robot] kind`` -> the module that knows that layout.

Adding a kind is a module here (a :class:`RobotKind`: its ``[robot]`` keys, wheel
count, inverse kinematics matrix, one-line description and the checks of a table's
meta) and one line of :data:`ROBOTS`; the mission parser, the kinematics, the table
checks and ``omnistream info`` find it here.
"""

from __future__ import annotations

from . import mecanum, omni
from .base import RobotConfig, RobotKind

# name -> kind, in the order messages list them
ROBOTS: dict[str, RobotKind] = {k.name: k for k in (omni.OMNI3, omni.OMNI4, mecanum.MECANUM, omni.OMNI)}


def robot_kind(name: str) -> RobotKind:
    """The kind called ``name``; raises ValueError for an unknown one."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot kind {name!r}") from None


__all__ = ["ROBOTS", "RobotConfig", "RobotKind", "robot_kind"]
