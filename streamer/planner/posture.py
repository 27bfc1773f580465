"""Posture theta(t) of one segment (paper Section 5) and two well-posed alternatives.

Every method meets theta, omega at both ends and has zero angular acceleration
at both ends (so it is continuous across joints); they differ in the law:

* ``paper``     beta = M sin t + N t^2 + C t (Eq. 25), coefficients by solving the
                5x5 system of Eq. 33.  Singular at T = pi, 3pi, 5pi, ... and where
                tan(T/2) = 6T/(12 - T^2) (11.53, 18.19, 24.65 s, ...), ill-conditioned
                for short T (the denominator of Eq. 34 goes like -T^5/720); near those T the
                posture overshoots wildly, so such segments are refused.
* ``cycloidal`` beta = M sin(2 pi t/T) + N t^2 + C t: the paper's form with the sine's
                period tied to T; solvable in closed form for every T > 0.
* ``quintic``   theta a quintic polynomial in t/T.

All three are stored in one form: theta(t) = trig_rad sin(w t) + p(t), p a polynomial.
Times are local to the segment (0 at its start), angles in rad.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as npoly

from ..errors import PlanningError
from ..mission import POSTURE_METHODS  # the names a mission may give, listed once there
from .quadrature import horner

# Refuse the paper's system when its column-equilibrated condition number exceeds this.
# float64 carries ~16 digits, so the coefficients keep >= 8 and the boundary conditions
# hold to ~1e-8 relative, far finer than a 0.01 rad/s table LSB.  The paper's own cases
# reach 3.6e5 (Table 2, T = 0.38 s) and 1.1e3 (Table 3); the limit refuses T < ~0.12 s and
# T within ~3e-6 s of pi (cond there ~1e17); wider neighbourhoods of the singular T are
# caught by the overshoot check below, since there the numerator of Eq. 34 is non-zero.
MAX_CONDITION = 1e8
# The paper's posture may leave [min(theta_s, theta_g), max(...)] by no more than the
# well-posed methods with the same boundary conditions do (non-zero end rates make any
# profile swing out) plus 20 % of their span plus 0.5 deg.  The paper's own cases
# overshoot by < 1e-12 rad.  A 90 deg rest-to-rest turn is allowed 0.32 rad; it
# overshoots by 0.46 rad at T = 3.0 s, 3.1 rad at 3.1 s, 2.1 rad at 3.2 s, 1.5 rad at
# 10 s and 199 rad at 11.53 s (refused), but only 0.05 rad at 3.5 s, 0.017 rad at 8 s and
# 0.13 rad at 15 s, a faithful if imperfect plan (kept).
OVERSHOOT_REL = 0.2
OVERSHOOT_ABS_RAD = math.radians(0.5)
_GRID_POINTS = 4001  # dense enough for sin(t) (period 6.3 s) on any practical T
_GRID01 = np.linspace(0.0, 1.0, _GRID_POINTS)
_ALTERNATIVES = 'set [path] posture = "cycloidal" or "quintic" (same boundary conditions, ' \
                'well-posed for every T), or change the speeds so that T moves'


@dataclass(frozen=True)
class PostureProfile:
    """theta(t) = trig_rad sin(w_radps t) + poly(t); poly coefficients ascending, t in s."""

    method: str
    duration_s: float
    trig_rad: float
    w_radps: float
    poly_rad: tuple[float, ...]
    overshoot_rad: float = 0.0   # how far past the allowed excursion (planned with the opt-in)
    allowed_rad: float = 0.0     # the excursion the overshoot check allows

    def theta_rad(self, t_s: np.ndarray) -> np.ndarray:
        """Posture at local time t (s)."""
        t = np.asarray(t_s, dtype=float)
        theta = horner(self.poly_rad, t)
        if self.trig_rad != 0.0:
            theta += self.trig_rad * np.sin(self.w_radps * t)
        return theta

    def omega_radps(self, t_s: np.ndarray) -> np.ndarray:
        """Angular velocity at local time t (s)."""
        t = np.asarray(t_s, dtype=float)
        omega = horner(self._d_poly, t)
        if self.trig_rad != 0.0:
            omega += self.trig_rad * self.w_radps * np.cos(self.w_radps * t)
        return omega

    def alpha_radps2(self, t_s: np.ndarray) -> np.ndarray:
        """Angular acceleration (the paper's beta) at local time t (s)."""
        t = np.asarray(t_s, dtype=float)
        return (-self.trig_rad * self.w_radps**2 * np.sin(self.w_radps * t)
                + npoly.polyval(t, npoly.polyder(self.poly_rad, 2)))

    @functools.cached_property
    def _d_poly(self) -> tuple[float, ...]:
        """Coefficients of d poly / dt (ascending)."""
        return tuple(float(c) for c in npoly.polyder(self.poly_rad))

    def theta_and_omega(self, t_s: np.ndarray, theta_out: np.ndarray | None = None,
                        omega_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(theta rad, omega rad/s) at local times t (s) as :meth:`theta_rad` and
        :meth:`omega_radps` give them, sharing w t and skipping the sine when it is absent;
        written into ``theta_out`` / ``omega_out`` when given."""
        t = np.asarray(t_s, dtype=float)
        theta = horner(self.poly_rad, t, theta_out)
        omega = horner(self._d_poly, t, omega_out)
        if self.trig_rad != 0.0:
            phase = self.w_radps * t
            theta += self.trig_rad * np.sin(phase)
            omega += self.trig_rad * self.w_radps * np.cos(phase, out=phase)
        return theta, omega

    def grid_s(self) -> np.ndarray:
        """Local times (s) of the dense grid used for peaks and the overshoot check."""
        return _GRID01 * self.duration_s

    def peak_omega_radps(self) -> float:
        """max |omega| over the segment (on a dense grid including both ends)."""
        return float(np.max(np.abs(self.omega_radps(self.grid_s()))))


def paper_matrix(duration_s: float) -> np.ndarray:
    """The 5x5 matrix of Eq. 33 for the unknowns (M, N, C, E, F)."""
    t = duration_s
    s, c = math.sin(t), math.cos(t)
    return np.array([[s, t**2, t, 0.0, 0.0],
                     [-1.0, 0.0, 0.0, 1.0, 0.0],
                     [-c, t**3 / 3.0, t**2 / 2.0, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 0.0, 1.0],
                     [-s, t**4 / 12.0, t**3 / 6.0, t, 1.0]])


def paper_condition(duration_s: float) -> float:
    """Condition number of Eq. 33 with its columns scaled to unit max (units differ)."""
    a = paper_matrix(duration_s)
    return float(np.linalg.cond(a / np.abs(a).max(axis=0)))


def paper_coefficients(duration_s: float, theta_s_rad: float, theta_g_rad: float,
                       omega_s_radps: float, omega_g_radps: float) -> np.ndarray:
    """(M, N, C, E, F) by solving Eq. 33.  Raises :class:`PlanningError` if singular."""
    rhs = [0.0, omega_s_radps, omega_g_radps, theta_s_rad, theta_g_rad]
    try:
        return np.array(solve_small(paper_matrix(duration_s).tolist(), rhs))
    except ZeroDivisionError as err:
        raise PlanningError(f"the paper's posture system (Eq. 33) is singular at T = {duration_s:.6g} s",
                            fix=_ALTERNATIVES) from err


def solve_small(a: list[list[float]], b: list[float]) -> list[float]:
    """x with a x = b by Gaussian elimination with partial pivoting, in Python floats: the same
    last bits on every machine (LAPACK's solver runs CPU-specific BLAS kernels).  For the
    handful of unknowns of a posture law only.  Raises ZeroDivisionError if a is singular."""
    n = len(b)
    rows = [list(map(float, r)) + [float(v)] for r, v in zip(a, b)]
    for k in range(n):
        pivot = max(range(k, n), key=lambda i: abs(rows[i][k]))
        if rows[pivot][k] == 0.0:
            raise ZeroDivisionError("singular matrix")
        rows[k], rows[pivot] = rows[pivot], rows[k]
        for i in range(k + 1, n):
            factor = rows[i][k] / rows[k][k]
            rows[i] = [x - factor * y for x, y in zip(rows[i], rows[k])]
    x = [0.0] * n
    for k in range(n - 1, -1, -1):
        acc = rows[k][n]
        for j in range(k + 1, n):  # a plain loop: sum() of floats is compensated from 3.12 on
            acc -= rows[k][j] * x[j]
        x[k] = acc / rows[k][k]
    return x


def paper_denominator(duration_s: float) -> float:
    """Denominator of M in Eq. 34; det(Eq. 33) = -T^4/6 times it, ~ -T^5/720 for short T."""
    t = duration_s
    return 0.5 * t - math.sin(t) + t * t * math.sin(t) / 12.0 + 0.5 * t * math.cos(t)


def paper_coefficients_closed_form(duration_s: float, theta_s_rad: float, theta_g_rad: float,
                                   omega_s_radps: float, omega_g_radps: float) -> np.ndarray:
    """(M, N, C, E, F) by the paper's closed form, Eq. 34 (divides by zero where singular)."""
    t = duration_s
    s, c = math.sin(t), math.cos(t)
    m = (theta_g_rad - theta_s_rad - 0.5 * t * (omega_s_radps + omega_g_radps)) / paper_denominator(t)
    cc = 6.0 * (omega_g_radps - omega_s_radps - m * (1.0 - c) + m * t * s / 3.0) / t**2
    n = (-m * s - cc * t) / t**2
    return np.array([m, n, cc, m + omega_s_radps, theta_s_rad])


def _paper(duration_s: float, th_s: float, th_g: float, w_s: float, w_g: float,
           allow_overshoot: bool = False) -> PostureProfile:
    cond = paper_condition(duration_s)
    if not cond <= MAX_CONDITION:
        raise PlanningError(
            f"the paper's posture system (Eq. 33) is singular or ill-conditioned at "
            f"T = {duration_s:.6g} s (condition number {cond:.2g} > {MAX_CONDITION:.0e}; it is "
            "singular at T = pi, 3pi, ... and 11.53, 18.19, 24.65 s, and ill-conditioned for short T)",
            fix=_ALTERNATIVES)
    m, n, c, e, f = paper_coefficients(duration_s, th_s, th_g, w_s, w_g)
    profile = PostureProfile("paper", duration_s, -m, 1.0, (f, e, 0.0, c / 6.0, n / 12.0))
    excursion, allowed = _overshoot(profile, th_s, th_g, w_s, w_g)
    if excursion > allowed:
        if not allow_overshoot:
            raise PlanningError(
                f"the paper's posture (Eq. 25-34) at T = {duration_s:.6g} s overshoots its end "
                f"values {math.degrees(th_s):.4g}..{math.degrees(th_g):.4g} deg by {excursion:.3g} "
                f"rad (allowed {allowed:.3g} rad; T is near a singular T of Eq. 33: pi, 3pi, ... "
                "or 11.53, 18.19, 24.65 s)",
                fix=_ALTERNATIVES + ", or pass --allow-posture-overshoot to plan it as published")
        profile = dataclasses.replace(profile, overshoot_rad=excursion, allowed_rad=allowed)
    return profile


def _excursion_rad(profile: PostureProfile, th_s: float, th_g: float) -> tuple[float, float]:
    """(how far theta leaves the end-value range, the span max - min of theta), rad."""
    theta = profile.theta_rad(profile.grid_s())
    lo, hi = float(theta.min()), float(theta.max())
    return max(min(th_s, th_g) - lo, hi - max(th_s, th_g), 0.0), hi - lo


def _overshoot(profile: PostureProfile, th_s: float, th_g: float, w_s: float, w_g: float
               ) -> tuple[float, float]:
    """(how far theta leaves the end-value range, how far it may), rad."""
    t = profile.duration_s
    references = [_excursion_rad(plan(t, th_s, th_g, w_s, w_g), th_s, th_g) for plan in (_cycloidal, _quintic)]
    allowed = (max(r[0] for r in references) + OVERSHOOT_REL * max(r[1] for r in references)
               + OVERSHOOT_ABS_RAD)
    return _excursion_rad(profile, th_s, th_g)[0], allowed


def _cycloidal(duration_s: float, th_s: float, th_g: float, w_s: float, w_g: float) -> PostureProfile:
    t = duration_s
    w = 2.0 * math.pi / t
    n = -6.0 * (w_g - w_s) / t**3          # from beta(T) = 0 (C = -N T) and omega(T)
    c = -n * t
    m = w * (th_g - th_s - 0.5 * (w_s + w_g) * t) / t    # from theta(T)
    e = w_s + m / w
    return PostureProfile("cycloidal", t, -m / w**2, w, (th_s, e, 0.0, c / 6.0, n / 12.0))


def _quintic(duration_s: float, th_s: float, th_g: float, w_s: float, w_g: float) -> PostureProfile:
    t = duration_s
    h = th_g - th_s - w_s * t              # in x = t/T: c3 + c4 + c5 = h
    g = (w_g - w_s) * t                    # 3 c3 + 4 c4 + 5 c5 = g, 6 c3 + 12 c4 + 20 c5 = 0
    c = (th_s, w_s * t, 0.0, 10.0 * h - 4.0 * g, -15.0 * h + 7.0 * g, 6.0 * h - 3.0 * g)
    return PostureProfile("quintic", t, 0.0, 0.0, tuple(ck / t**k for k, ck in enumerate(c)))


# one law per name of POSTURE_METHODS (tests/test_planner_posture.py checks they match)
_METHODS = {"paper": _paper, "cycloidal": _cycloidal, "quintic": _quintic}


def plan_posture(method: str, duration_s: float, theta_s_rad: float, theta_g_rad: float,
                 omega_s_radps: float, omega_g_radps: float, *,
                 allow_overshoot: bool = False) -> PostureProfile:
    """Posture over [0, T] meeting theta and omega at both ends, zero beta at both ends.

    Raises :class:`PlanningError` for an unknown method, T <= 0, or (``paper``) a
    singular/ill-conditioned system or an overshooting posture (see the module docstring);
    with ``allow_overshoot`` an overshooting ``paper`` posture is returned as published,
    its ``overshoot_rad`` set.
    """
    if method not in _METHODS:
        raise PlanningError(f"unknown posture method {method!r}",
                            fix="use one of " + ", ".join(repr(m) for m in POSTURE_METHODS))
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise PlanningError(f"segment duration T = {duration_s!r} s", fix="need 0 < T < inf")
    if method == "paper":
        return _paper(duration_s, theta_s_rad, theta_g_rad, omega_s_radps, omega_g_radps,
                      allow_overshoot)
    return _METHODS[method](duration_s, theta_s_rad, theta_g_rad, omega_s_radps, omega_g_radps)
