"""``[path] speed = "fastest"``: the time-optimal speed along the fixed path under the wheel limits.

The path (Eq. 7-10) and the posture (a function of s, ``pathposture``) are fixed; what is left
is the path speed, found by reachability analysis on a grid in s (``topp``).  Between grid points
the law is exact kinematics of a constant acceleration (s quadratic in t), so the table samples
it at any rate.  With ``max_wheel_jerk`` the profile is smoothed by a moving average in time
(``jerk``).  Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import PlanningError
from ..mission import Mission
from .bezier import ArcLengthPath
from .jerk import SmoothedSpeed, plan_smoothed
from .pathposture import PathPosture
from .topp import Profile, inverse_matrix, solve
from .wheelpath import WheelModel


@dataclass(frozen=True, eq=False)
class FastestSpeed:
    """The fastest law on one segment: constant acceleration between knots; local times."""

    length_m: float
    t_knots_s: np.ndarray   # (m + 1,) 0 .. duration
    s_knots_m: np.ndarray   # (m + 1,) 0 .. length
    v_knots_mps: np.ndarray  # (m + 1,)
    a_mps2: np.ndarray      # (m,) acceleration on each step

    @property
    def name(self) -> str:
        return "fastest"

    @property
    def duration_s(self) -> float:
        return float(self.t_knots_s[-1])

    @property
    def v_s_mps(self) -> float:
        return float(self.v_knots_mps[0])

    @property
    def v_g_mps(self) -> float:
        return float(self.v_knots_mps[-1])

    def describe(self) -> str:
        """The law in one line: its steps, peak speed and largest acceleration."""
        return (f"fastest under the wheel limits: {self.a_mps2.size} steps, peak "
                f"{float(self.v_knots_mps.max()):.4f} m/s, |a| <= {float(np.abs(self.a_mps2).max()):.4f} m/s^2")

    def _locate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        k = np.searchsorted(self.t_knots_s, t, side="right") - 1
        np.clip(k, 0, self.a_mps2.size - 1, out=k)
        return k, t - self.t_knots_s[k]

    def distance_and_speed(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, tau = self._locate(t_s)
        a, v0 = self.a_mps2[k], self.v_knots_mps[k]
        speed = v0 + a * tau
        distance = self.s_knots_m[k] + tau * (v0 + 0.5 * a * tau)
        lo, hi = self.v_knots_mps[k], self.v_knots_mps[k + 1]
        np.clip(speed, np.minimum(lo, hi), np.maximum(lo, hi), out=speed)
        np.clip(distance, self.s_knots_m[k], self.s_knots_m[k + 1], out=distance)
        return distance, speed

    def distance_m(self, t_s: np.ndarray) -> np.ndarray:
        return self.distance_and_speed(t_s)[0]

    def speed_mps(self, t_s: np.ndarray) -> np.ndarray:
        return self.distance_and_speed(t_s)[1]

    def accel_mps2(self, t_s: np.ndarray) -> np.ndarray:
        return self.a_mps2[self._locate(t_s)[0]]


def plan_fastest(mission: Mission, paths: Sequence[ArcLengthPath],
                 postures: Sequence[PathPosture]) -> Sequence[FastestSpeed | SmoothedSpeed]:
    """The fastest law of every segment (``topp``; smoothed with ``max_wheel_jerk``).

    Raises :class:`PlanningError` if the first waypoint's speed is more than the wheels allow
    there (or than they can brake from before the next bound), if the last waypoint's speed
    cannot be reached, or if the path cannot be followed at all (a degenerate wheel layout).
    """
    model = WheelModel(paths, postures, inverse_matrix(mission))
    if mission.robot.max_wheel_jerk_radps3 is not None:
        return plan_smoothed(mission, model)
    return laws(mission, solve(mission, model))


def laws(mission: Mission, profile: Profile) -> list[FastestSpeed]:
    """Every segment's law from the profile (times from x: 2 ds / (v_k + v_{k+1}) per step)."""
    x, grid = profile.x, profile.grid
    v = np.sqrt(x)
    ds = profile.ds_m
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = 2.0 * ds / (v[:-1] + v[1:])
    if not np.all(np.isfinite(dt)):
        k = int(np.argmax(~np.isfinite(dt)))
        raise PlanningError(f"the wheel limits leave no speed at all at {float(np.sum(ds[:k])):.4g} m "
                            "along the path", source=mission.source, field="robot.max_wheel_accel",
                            fix="check the wheel layout and limits, or smooth the path there")
    accel = (x[1:] - x[:-1]) / (2.0 * ds)
    out = []
    for i in range(len(grid.first) - 1):
        steps = profile.segment_steps(i)
        t = np.concatenate([[0.0], np.cumsum(dt[steps])])
        s = grid.s_m[grid.segment(i)]
        out.append(FastestSpeed(length_m=float(s[-1]), t_knots_s=t, s_knots_m=s,
                                v_knots_mps=v[steps.start:steps.stop + 1].copy(), a_mps2=accel[steps]))
    return out


