"""Line velocity along one segment (paper Eq. 13-24): sinusoidal acceleration.

a(t) = A sin(phi t), v(t) = B - (A/phi) cos(phi t), s(t) = B t - (A/phi^2) sin(phi t)
with T = 2S/(v_s + v_g), phi = pi/T, B = (v_s + v_g)/2, A = pi (v_g^2 - v_s^2)/(4S):
the acceleration is zero at both ends, so it is continuous across every joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError


@dataclass(frozen=True)
class SpeedProfile:
    """The speed law of one segment; times are local (0 at the segment start)."""

    length_m: float
    v_s_mps: float
    v_g_mps: float
    duration_s: float      # T, Eq. 21
    phi_radps: float       # Eq. 22
    accel_amp_mps2: float  # A, Eq. 23 (signed: < 0 when slowing down)
    mean_speed_mps: float  # B, Eq. 19

    @property
    def name(self) -> str:
        return "paper"

    def describe(self) -> str:
        """The law in one line: Eq. 21 for T, and A of Eq. 23."""
        return f"paper (Eq. 13-24): T = 2 S / (v_s + v_g), A = {self.accel_amp_mps2:.4f} m/s^2"

    def distance_m(self, t_s: np.ndarray) -> np.ndarray:
        """s(t) of Eq. 24, arc length travelled since the segment start."""
        t = np.asarray(t_s, dtype=float)
        return self.mean_speed_mps * t - self.accel_amp_mps2 / self.phi_radps**2 * np.sin(self.phi_radps * t)

    def speed_mps(self, t_s: np.ndarray) -> np.ndarray:
        """v(t) of Eq. 24, between v_s and v_g (clipped there, so rounding never makes it < 0)."""
        t = np.asarray(t_s, dtype=float)
        v = self.mean_speed_mps - self.accel_amp_mps2 / self.phi_radps * np.cos(self.phi_radps * t)
        return np.clip(v, min(self.v_s_mps, self.v_g_mps), max(self.v_s_mps, self.v_g_mps))

    def distance_and_speed(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s(t) in m, v(t) in m/s) as :meth:`distance_m` and :meth:`speed_mps` give them,
        from one phase array, in place (what a table needs, at the cost of one of them)."""
        t = np.asarray(t_s, dtype=float)
        phase = self.phi_radps * t
        distance = self.mean_speed_mps * t
        distance -= self.accel_amp_mps2 / self.phi_radps**2 * np.sin(phase)
        speed = np.cos(phase, out=phase)
        speed *= -(self.accel_amp_mps2 / self.phi_radps)
        speed += self.mean_speed_mps
        lo, hi = min(self.v_s_mps, self.v_g_mps), max(self.v_s_mps, self.v_g_mps)
        return distance, np.clip(speed, lo, hi, out=speed)

    def accel_mps2(self, t_s: np.ndarray) -> np.ndarray:
        """a(t) of Eq. 24, acceleration along the path."""
        return self.accel_amp_mps2 * np.sin(self.phi_radps * np.asarray(t_s, dtype=float))


def plan_speed(length_m: float, v_s_mps: float, v_g_mps: float) -> SpeedProfile:
    """Speed law for a segment of length S (m) from v_s to v_g (m/s), Eq. 19-23.

    Raises :class:`PlanningError` if S <= 0, a speed is negative, or v_s + v_g <= 0
    (T would be undefined), or if T or A do not fit a float64 (speeds far too small
    or too large for the length).
    """
    if not (length_m > 0.0 and v_s_mps >= 0.0 and v_g_mps >= 0.0 and v_s_mps + v_g_mps > 0.0):
        raise PlanningError(f"no speed law for S = {length_m:g} m, v_s = {v_s_mps:g} m/s, "
                            f"v_g = {v_g_mps:g} m/s", fix="need S > 0, v >= 0 and v_s + v_g > 0")
    duration_s = 2.0 * length_m / (v_s_mps + v_g_mps)
    # (v_g - v_s)(v_g + v_s), not v_g**2 - v_s**2: a product overflows to inf, ** raises
    accel_amp_mps2 = math.pi * (v_g_mps - v_s_mps) * (v_g_mps + v_s_mps) / (4.0 * length_m)
    phi_radps = math.pi / duration_s
    if not all(math.isfinite(x) and x != 0.0 for x in (duration_s, phi_radps)) \
            or not math.isfinite(accel_amp_mps2):
        raise PlanningError(f"the speed law overflows: S = {length_m:g} m from v_s = {v_s_mps:g} "
                            f"to v_g = {v_g_mps:g} m/s gives T = {duration_s:g} s",
                            fix="use speeds and distances of a robot's size")
    return SpeedProfile(
        length_m=length_m, v_s_mps=v_s_mps, v_g_mps=v_g_mps, duration_s=duration_s,
        phi_radps=phi_radps, accel_amp_mps2=accel_amp_mps2,
        mean_speed_mps=0.5 * (v_s_mps + v_g_mps),
    )
