"""Robot kinds by name: ``[robot] kind`` -> the module that knows that layout.

Adding a kind is a module here (a :class:`RobotKind`: its ``[robot]`` keys, wheel
count, inverse kinematics matrix, one-line description and the checks of a table's
meta) and one line of :data:`ROBOTS`; the mission parser, the kinematics, the table
checks and ``omnistream info`` find it here.
"""

from __future__ import annotations

from . import mecanum, omni
from .base import ROBOTS, RobotConfig, RobotKind, robot_kind

# the registry, in the order messages list the kinds: one line per kind
ROBOTS.update({k.name: k for k in (omni.OMNI3, omni.OMNI4, mecanum.MECANUM, omni.OMNI)})


__all__ = ["ROBOTS", "RobotConfig", "RobotKind", "robot_kind"]
