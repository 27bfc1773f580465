"""The columns of one segment at local times, each computed only when asked for.

A setpoint table keeps 8 of the 16 sampled columns (pose, world and body velocity,
omega); computing the rest (accelerations, curvature, heading, ...) would double
the work and the memory.  :class:`SegmentSampler` computes a column, and what it
depends on, on first access and shares the intermediates among the columns asked
for.  Pure numpy; no I/O.
"""

from __future__ import annotations

import functools
from typing import Iterable, Protocol

import numpy as np

from .bezier import ArcLengthPath, radius_from_curvature_m
from .pathposture import PathPosture
from .posture import PostureProfile
from .speedlaw import SpeedLaw

# every column a segment can give (TrajectorySamples without t_s and segment)
SEGMENT_COLUMNS = ("x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "omega_radps", "vx_body_mps",
                   "vy_body_mps", "ax_mps2", "ay_mps2", "alpha_radps2", "s_m", "speed_mps",
                   "accel_mps2", "heading_rad", "curvature_radius_m")


class Segment(Protocol):
    """What the sampler reads of a planned segment (a ``SegmentPlan``)."""

    @property
    def length_m(self) -> float: ...

    @property
    def s0_m(self) -> float: ...

    @property
    def path(self) -> ArcLengthPath: ...

    @property
    def speed(self) -> SpeedLaw: ...

    @property
    def profile(self) -> PostureProfile | PathPosture: ...


class SegmentSampler:
    """Columns of segment ``seg`` (a SegmentPlan) at local times ``tau_s`` (s, 1-D, in [0, T])."""

    def __init__(self, seg: Segment, tau_s: np.ndarray, out: dict[str, np.ndarray] | None = None) -> None:
        self.seg = seg
        self.tau_s = tau_s
        self._out = out or {}  # name -> where to write that column (a table's slice), if known

    def columns(self, names: Iterable[str]) -> dict[str, np.ndarray]:
        """{name: column} for the given names of :data:`SEGMENT_COLUMNS`; a column given an
        ``out`` array is computed into it (the same object is returned)."""
        return {name: getattr(self, name) for name in names}

    # -------------------------------------------------------------- speed law and path

    @functools.cached_property
    def _distance_speed(self) -> tuple[np.ndarray, np.ndarray]:
        s_local, speed = self.seg.speed.distance_and_speed(self.tau_s)
        return np.clip(s_local, 0.0, self.seg.length_m, out=s_local), speed

    @functools.cached_property
    def _u(self) -> np.ndarray:
        return self.seg.path.u_at(self._distance_speed[0])

    @functools.cached_property
    def _point_d1(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.seg.path.curve.point_and_d1_m(self._u, self._out.get("x_m"), self._out.get("y_m"))

    @functools.cached_property
    def _tangent(self) -> tuple[np.ndarray, np.ndarray]:
        _, _, dx, dy = self._point_d1
        norm = dx * dx
        norm += dy * dy
        np.sqrt(norm, out=norm)  # as np.linalg.norm does it (np.hypot is 7x slower)
        norm[norm == 0.0] = 1.0  # 0 only at an exact cusp, where the tangent is (0, 0)
        return dx / norm, np.divide(dy, norm, out=norm)

    @functools.cached_property
    def _kappa_per_m(self) -> np.ndarray:
        return self.seg.path.curve.curvature_per_m(self._u)

    @functools.cached_property
    def _centripetal_mps2(self) -> np.ndarray:
        kappa = self._kappa_per_m
        return np.where(np.isfinite(kappa), self.speed_mps**2 * kappa, 0.0)

    @functools.cached_property
    def _theta_omega(self) -> tuple[np.ndarray, np.ndarray]:
        profile = self.seg.profile
        if isinstance(profile, PathPosture):  # a law in s: omega = theta'(s) v
            return profile.theta_and_omega(self._distance_speed[0], self.speed_mps,
                                           self._out.get("theta_rad"), self._out.get("omega_radps"))
        return profile.theta_and_omega(self.tau_s, self._out.get("theta_rad"),
                                       self._out.get("omega_radps"))

    @functools.cached_property
    def _cos_sin_theta(self) -> tuple[np.ndarray, np.ndarray]:
        return np.cos(self.theta_rad), np.sin(self.theta_rad)

    # -------------------------------------------------------------- the columns

    @property
    def x_m(self) -> np.ndarray:
        return self._point_d1[0]

    @property
    def y_m(self) -> np.ndarray:
        return self._point_d1[1]

    @property
    def s_m(self) -> np.ndarray:
        return self.seg.s0_m + self._distance_speed[0]

    @property
    def speed_mps(self) -> np.ndarray:
        return self._distance_speed[1]

    @functools.cached_property
    def accel_mps2(self) -> np.ndarray:
        return self.seg.speed.accel_mps2(self.tau_s)

    @functools.cached_property
    def vx_mps(self) -> np.ndarray:
        return np.multiply(self.speed_mps, self._tangent[0], out=self._out.get("vx_mps"))

    @functools.cached_property
    def vy_mps(self) -> np.ndarray:
        return np.multiply(self.speed_mps, self._tangent[1], out=self._out.get("vy_mps"))

    @property
    def ax_mps2(self) -> np.ndarray:
        # a = a_t T + v^2 kappa N, N = T rotated by +90 deg
        tx, ty = self._tangent
        return self.accel_mps2 * tx - self._centripetal_mps2 * ty

    @property
    def ay_mps2(self) -> np.ndarray:
        tx, ty = self._tangent
        return self.accel_mps2 * ty + self._centripetal_mps2 * tx

    @property
    def heading_rad(self) -> np.ndarray:
        _, _, dx, dy = self._point_d1
        return np.arctan2(dy, dx)

    @property
    def curvature_radius_m(self) -> np.ndarray:
        return radius_from_curvature_m(self._kappa_per_m)

    @property
    def theta_rad(self) -> np.ndarray:
        return self._theta_omega[0]

    @property
    def omega_radps(self) -> np.ndarray:
        return self._theta_omega[1]

    @property
    def alpha_radps2(self) -> np.ndarray:
        profile = self.seg.profile
        if isinstance(profile, PathPosture):
            return profile.alpha_radps2(self._distance_speed[0], self.speed_mps, self.accel_mps2)
        return profile.alpha_radps2(self.tau_s)

    @property
    def vx_body_mps(self) -> np.ndarray:
        """The body frame is the world frame rotated by the posture (streamer/kinematics.py)."""
        c, s = self._cos_sin_theta
        out = np.multiply(c, self.vx_mps, out=self._out.get("vx_body_mps"))
        out += s * self.vy_mps
        return out

    @property
    def vy_body_mps(self) -> np.ndarray:
        c, s = self._cos_sin_theta
        out = np.multiply(c, self.vy_mps, out=self._out.get("vy_body_mps"))
        out -= s * self.vx_mps
        return out
