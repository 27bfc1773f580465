"""The wheels along a fixed path: wheel speed and acceleration as functions of the path speed.

With the posture a function of the arc length s (``pathposture``), the body twist at path speed
sdot is linear in it, so every wheel speed is

    w_j = A_j(s) sdot,          A_j = M_j . (R(-theta) T, theta'),
    dw_j/dt = A_j(s) sddot + B_j(s) sdot^2,
                                B_j = dA_j/ds = M_j . ((kappa - theta') R(-theta) N, theta''),

with M the inverse kinematics (rad/s per m/s, m/s, rad/s), T and N the unit tangent and normal,
kappa the signed curvature and theta(s) the posture: B holds the centripetal part and the
rotation.  :func:`segment_grid` picks the grid in s for one segment and gives A and B on it.

The grid is equidistributed in the curve parameter u with a density that asks for at most
``STEP_M`` of arc length, ``STEP_RAD`` of turn of the tangent and ``STEP_RAD`` of posture per
step; it always holds the speed's stationary points of the curve (a cusp's apex: the path speed is
zero there), with steps shrinking geometrically towards a sharp one.  Everything is elementwise
numpy in a fixed order (no BLAS, no LAPACK), so the grid and its numbers are the same on every
machine.  Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bezier import ArcLengthPath
from .pathposture import PathPosture

STEP_M = 0.01         # arc length per grid step at most
STEP_RAD = 0.02       # turn of the tangent, and of the posture, per grid step at most
MIN_STEPS = 24        # per segment, however short and straight
FINE_U = 1024         # samples of the density in u
SHARP_SPEED = 0.1     # a speed minimum below this fraction of the largest |P'| is refined
REFINE_LEVELS = 12    # halvings towards a sharp speed minimum (a cusp)


@dataclass(frozen=True, eq=False)
class SegmentGrid:
    """Grid points k = 0..m of one segment: local arc length and the wheel coefficients."""

    s_m: np.ndarray          # (m + 1,) strictly increasing, 0 .. S
    a_radpm: np.ndarray      # (m + 1, n): A_j, rad/s of wheel per m/s of path speed
    b_radpm2: np.ndarray     # (m + 1, n): B_j = dA_j/ds
    cusp: np.ndarray         # (m + 1,) bool: the tangent is undefined here (path speed must be 0)


def _density_grid_u(path: ArcLengthPath, posture: PathPosture) -> np.ndarray:
    """Grid in u from the equidistributed density (see the module docstring), with the curve's
    speed minima and the geometric refinement towards the sharp ones."""
    curve = path.curve
    minima = curve.speed_minima_u()
    u0 = np.unique(np.concatenate([np.linspace(0.0, 1.0, FINE_U + 1), minima]))
    d1, d2 = curve.d1_m(u0), curve.d2_m(u0)
    speed = np.sqrt(d1[:, 0] * d1[:, 0] + d1[:, 1] * d1[:, 1])
    cross = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        turn = np.where(speed > 0.0, cross / (speed * speed), 0.0)
    rate = np.abs(posture.rate_radpm(path.arc_length_m(u0)))
    density = speed / STEP_M + (turn + rate * speed) / STEP_RAD
    count = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(u0))])
    steps = max(MIN_STEPS, int(np.ceil(count[-1])))
    u = np.interp(np.linspace(0.0, count[-1], steps + 1), count, u0)
    extra = [minima]
    top = float(speed.max())
    for um in minima.tolist():
        if float(curve.speed_m(np.array(um))) < SHARP_SPEED * top:
            k = int(np.searchsorted(u, um))
            h = float(min(u[min(k, u.size - 1)] - u[max(k - 1, 0)], 1.0 / steps))
            steps_down = h * 0.5 ** np.arange(1, REFINE_LEVELS + 1)
            extra.append(np.concatenate([um - steps_down, um + steps_down]))
    u = np.unique(np.clip(np.concatenate([u, *extra]), 0.0, 1.0))
    return u


def segment_grid(path: ArcLengthPath, posture: PathPosture, matrix: np.ndarray) -> SegmentGrid:
    """The grid of one segment and A, B on it (``matrix``: the (n, 3) inverse kinematics)."""
    u = _density_grid_u(path, posture)
    s = path.arc_length_m(u)
    s[0], s[-1] = 0.0, path.length_m
    keep = np.concatenate([[True], np.diff(s) > 1e-12 * path.length_m])
    keep[-1] = True
    if not keep[-2] and u.size > 2:  # the end stays; drop the point just before it instead
        keep[-2] = False
    u, s = u[keep], s[keep]
    s = np.maximum.accumulate(s)
    d1 = path.curve.d1_m(u)
    speed = np.sqrt(d1[:, 0] * d1[:, 0] + d1[:, 1] * d1[:, 1])
    kappa = path.curve.curvature_per_m(u)
    cusp = ~np.isfinite(kappa)
    safe = np.where(speed > 0.0, speed, 1.0)
    tx, ty = np.where(cusp, 0.0, d1[:, 0] / safe), np.where(cusp, 0.0, d1[:, 1] / safe)
    theta = posture.theta_rad(s)
    rate, bend = posture.rate_radpm(s), posture.curvature_radpm2(s)
    c, sn = np.cos(theta), np.sin(theta)
    tbx, tby = c * tx + sn * ty, c * ty - sn * tx      # R(-theta) T, the tangent in the body
    turn = np.where(cusp, 0.0, kappa) - rate           # how fast the body tangent turns per m
    a = np.empty((u.size, matrix.shape[0]))
    b = np.empty_like(a)
    for j, (mx, my, mw) in enumerate(matrix.tolist()):
        a[:, j] = mx * tbx + my * tby + mw * rate
        b[:, j] = turn * (my * tbx - mx * tby) + mw * bend  # R(-theta) N = (-tby, tbx)
    return SegmentGrid(s_m=s, a_radpm=a, b_radpm2=b, cusp=cusp)
