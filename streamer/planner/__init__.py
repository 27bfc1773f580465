"""Trajectory planner (paper Sections 3-5): pure numpy, no I/O.

``plan_trajectory(mission)`` -> :class:`Trajectory`, which samples to
:class:`TrajectorySamples` at given times or at a fixed table rate.
"""

from .bezier import ArcLengthPath, CubicBezier, control_points
from .fastest import FastestSpeed
from .pathposture import PathPosture
from .posture import POSTURE_METHODS, PostureProfile, plan_posture
from .speedlaw import SpeedLaw
from .trajectory import SegmentPlan, Trajectory, TrajectorySamples, plan_trajectory
from .velocity import SpeedProfile, plan_speed

__all__ = [
    "ArcLengthPath", "CubicBezier", "FastestSpeed", "POSTURE_METHODS", "PathPosture",
    "PostureProfile", "SegmentPlan", "SpeedLaw", "SpeedProfile", "Trajectory", "TrajectorySamples",
    "control_points", "plan_posture", "plan_speed", "plan_trajectory",
]
