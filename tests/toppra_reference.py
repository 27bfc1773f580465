"""An independent reference for ``speed = "fastest"``: TOPP-RA (the ``toppra`` package) on the same
wheel-space path.

The geometric path handed to toppra is the wheel angles q(s) along the mission's arc length s
(constant posture theta0): q'(s) = M R(-theta0) T(s), with T the unit tangent of the Bezier
curve at s and M the inverse kinematics; q''(s) by central differences of q' inside the segment
(not the planner's closed form), q(s) by the trapezoid rule.  toppra then solves with
``JointVelocityConstraint`` and ``JointAccelerationConstraint`` (the wheel limits) on 2000 grid
points.  Test-only: toppra is in the ``test`` extra.
"""

from __future__ import annotations

import math

import numpy as np

from streamer.kinematics import Kinematics
from streamer.mission import Mission
from streamer.planner import plan_trajectory

GRID_POINTS = 2000
_DIFF_M = 1e-6


def _toppra():
    import toppra  # noqa: F401  (imported here: the module must import without it)
    import toppra.algorithm as algo
    import toppra.constraint as constraint
    from toppra.interpolator import AbstractGeometricPath
    return algo, constraint, AbstractGeometricPath


def wheel_path(mission: Mission):
    """The toppra path of the mission's wheels (see the module docstring)."""
    _algo, _constraint, base = _toppra()
    theta = {wp.theta_rad for wp in mission.waypoints}
    assert len(theta) == 1 and all(wp.omega_radps == 0.0 for wp in mission.waypoints), \
        "the reference is for constant posture"
    theta0 = theta.pop()
    c, s = math.cos(theta0), math.sin(theta0)
    m = np.array(Kinematics.from_robot(mission.robot).inverse_matrix)
    rows = np.array([[m[j, 0] * c - m[j, 1] * s, m[j, 0] * s + m[j, 1] * c] for j in range(m.shape[0])])
    paths = [seg.path for seg in plan_trajectory(dataclass_paper(mission)).segments]
    starts = np.concatenate([[0.0], np.cumsum([p.length_m for p in paths])])

    def dq(s_m: np.ndarray, seg: np.ndarray) -> np.ndarray:
        local = np.clip(s_m - starts[seg], 0.0, None)
        out = np.empty((s_m.size, m.shape[0]))
        for i in np.unique(seg):
            pick = seg == i
            u = paths[i].u_at(np.minimum(local[pick], paths[i].length_m))
            d = paths[i].curve.d1_m(u)
            t = d / np.sqrt(d[:, :1] ** 2 + d[:, 1:] ** 2)
            out[pick] = t[:, 0:1] * rows[:, 0] + t[:, 1:2] * rows[:, 1]
        return out

    dense = np.linspace(0.0, starts[-1], 20001)
    q_dense = np.concatenate([np.zeros((1, m.shape[0])), np.cumsum(
        0.5 * np.diff(dense)[:, None] * (dq(dense[1:], _segment(dense[1:], starts))
                                         + dq(dense[:-1], _segment(dense[:-1], starts))), axis=0)])

    class WheelPath(base):  # type: ignore[misc, valid-type]
        @property
        def dof(self) -> int:
            return m.shape[0]

        @property
        def path_interval(self) -> np.ndarray:
            return np.array([0.0, starts[-1]])

        def __call__(self, ss, order=0):
            scalar = np.ndim(ss) == 0
            s_m = np.atleast_1d(np.asarray(ss, dtype=float))
            seg = _segment(s_m, starts)
            if order == 0:
                out = np.column_stack([np.interp(s_m, dense, q_dense[:, j]) for j in range(m.shape[0])])
            elif order == 1:
                out = dq(s_m, seg)
            else:
                lo = np.maximum(s_m - _DIFF_M, starts[seg])
                hi = np.minimum(s_m + _DIFF_M, starts[seg + 1])
                out = (dq(hi, seg) - dq(lo, seg)) / (hi - lo)[:, None]
            return out[0] if scalar else out

    return WheelPath(), starts[-1]


def _segment(s_m: np.ndarray, starts: np.ndarray) -> np.ndarray:
    return np.clip(np.searchsorted(starts, s_m, side="right") - 1, 0, starts.size - 2)


def dataclass_paper(mission: Mission) -> Mission:
    """The same mission with the paper's law (only its paths are used: they do not depend on
    the law) and finite speeds everywhere."""
    import dataclasses
    wps = tuple(dataclasses.replace(w, speed_mps=1.0, omega_radps=0.0) for w in mission.waypoints)
    return dataclasses.replace(mission, waypoints=wps,
                               path=dataclasses.replace(mission.path, speed="paper", posture="quintic"))


def toppra_duration_s(mission: Mission) -> float:
    """TOPP-RA's traverse time for the mission's path, wheel limits and boundary speeds."""
    algo, constraint, _ = _toppra()
    path, length_m = wheel_path(mission)
    n = path.dof
    wmax, amax = mission.robot.max_wheel_speed_radps, mission.robot.max_wheel_accel_radps2
    vel = constraint.JointVelocityConstraint(np.array([[-wmax, wmax]] * n))
    acc = constraint.JointAccelerationConstraint(np.array([[-amax, amax]] * n))
    instance = algo.TOPPRA([vel, acc], path, gridpoints=np.linspace(0.0, length_m, GRID_POINTS),
                           parametrizer="ParametrizeConstAccel")
    traj = instance.compute_trajectory(mission.waypoints[0].speed_mps, mission.waypoints[-1].speed_mps)
    assert traj is not None, "toppra found no parameterisation"
    return float(traj.duration)
