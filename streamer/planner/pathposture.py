"""Posture as a function of the position along the path (``[path] speed = "fastest"``).

The time-optimal speed is found after the posture is known (the posture's rotation drives the
wheels too), so the posture cannot be a law in time: it is a law in the arc length s of the
segment, theta(s), with the ``cycloidal`` or ``quintic`` form of ``posture`` written in s / S
instead of t / T.  At a waypoint its slope d theta / ds is omega / v (the turn rate the waypoint
asks for at the speed it names), and its curvature is zero at both ends, as the time laws' angular
acceleration is.  Along the path then

    omega = theta'(s) v,    alpha = theta''(s) v^2 + theta'(s) a,

so rotation and translation share the speed profile: the base turns no faster than it moves.
Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from .posture import PostureProfile, plan_posture

PATH_POSTURES = ("cycloidal", "quintic")


@dataclass(frozen=True)
class PathPosture:
    """theta(s) over one segment of length ``length_m``; s local (0 at the segment start), m."""

    method: str
    length_m: float
    law: PostureProfile  # the time law's form with t -> s (its "omega" is d theta / ds, rad/m)
    overshoot_rad: float = 0.0  # never overshoots: the planned-as-published warning is the paper's
    allowed_rad: float = 0.0

    def theta_rad(self, s_m: np.ndarray) -> np.ndarray:
        return self.law.theta_rad(s_m)

    def rate_radpm(self, s_m: np.ndarray) -> np.ndarray:
        """d theta / ds (rad/m)."""
        return self.law.omega_radps(s_m)

    def curvature_radpm2(self, s_m: np.ndarray) -> np.ndarray:
        """d^2 theta / ds^2 (rad/m^2)."""
        return self.law.alpha_radps2(s_m)

    def theta_and_omega(self, s_m: np.ndarray, v_mps: np.ndarray,
                        theta_out: np.ndarray | None = None,
                        omega_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(theta rad, omega = theta'(s) v rad/s) at local arc lengths s moving at speeds v."""
        theta, rate = self.law.theta_and_omega(s_m, theta_out, omega_out)
        rate *= v_mps
        return theta, rate

    def alpha_radps2(self, s_m: np.ndarray, v_mps: np.ndarray, a_mps2: np.ndarray) -> np.ndarray:
        """Angular acceleration theta''(s) v^2 + theta'(s) a (rad/s^2)."""
        v = np.asarray(v_mps, dtype=float)
        return self.curvature_radpm2(s_m) * v * v + self.rate_radpm(s_m) * np.asarray(a_mps2)


def end_rate_radpm(omega_radps: float, v_mps: float) -> float:
    """d theta / ds at a waypoint: omega / v (0 when omega is 0, whatever v is)."""
    if omega_radps == 0.0:
        return 0.0
    if not 0.0 < v_mps < math.inf:
        raise PlanningError(f"a turn rate omega = {omega_radps:g} rad/s needs a speed v > 0 to be "
                            "meant at", fix="give the waypoint a v > 0, or set omega = 0")
    return omega_radps / v_mps


def plan_path_posture(method: str, length_m: float, theta_s_rad: float, theta_g_rad: float,
                      omega_s_radps: float, v_s_mps: float, omega_g_radps: float,
                      v_g_mps: float) -> PathPosture:
    """theta(s) over a segment of length S: ``method`` (cycloidal | quintic) in s / S, with
    theta and d theta / ds = omega / v at both ends.

    Raises :class:`PlanningError` for another method, or a non-zero omega at a waypoint without
    a speed to mean it at."""
    if method not in PATH_POSTURES:
        raise PlanningError(f"posture {method!r} is a law in time and cannot follow the fastest "
                            "speed", fix='set [path] posture = "cycloidal" or "quintic"')
    law = plan_posture(method, length_m, theta_s_rad, theta_g_rad,
                       end_rate_radpm(omega_s_radps, v_s_mps), end_rate_radpm(omega_g_radps, v_g_mps))
    return PathPosture(method, length_m, law)
