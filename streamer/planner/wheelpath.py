"""The wheels along a fixed path: wheel speed and acceleration as functions of the path speed.

With the posture a function of the arc length s (``pathposture``), the body twist at path speed
sdot is linear in it, so every wheel speed is

    w_j = A_j(s) sdot,          A_j = M_j . (R(-theta) T, theta'),
    dw_j/dt = A_j(s) sddot + B_j(s) sdot^2,
                                B_j = dA_j/ds = M_j . ((kappa - theta') R(-theta) N, theta''),

with M the inverse kinematics (rad/s per m/s, m/s, rad/s), T and N the unit tangent and normal,
kappa the signed curvature and theta(s) the posture: B holds the centripetal part and the
rotation.  :func:`mission_grid` picks the grid in s of every segment and gives A and B on it.

A segment's grid is equidistributed in the curve parameter u with a density that asks for at
most ``STEP_M`` of arc length, ``STEP_RAD`` of turn of the tangent and ``STEP_RAD`` of posture
per step; it always holds the curve's speed minima (a cusp's apex, where the path speed must be
zero), with steps shrinking geometrically towards a sharp one.  The segments are done together
(one numpy pass over all their points); everything is elementwise numpy in a fixed order (no
BLAS, no LAPACK), so the grid and its numbers are the same on every machine.  Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .bezier import ArcLengthPath
from .pathposture import PathPosture

STEP_M = 0.02         # arc length per grid step at most
STEP_RAD = 0.03       # turn of the tangent, and of the posture, per grid step at most
MIN_STEPS = 24        # per segment, however short and straight
FINE_U = 512          # intervals of the density's samples in u
SHARP_SPEED = 0.1     # a speed minimum below this fraction of the largest |P'| is refined
REFINE_LEVELS = 12    # halvings towards a sharp speed minimum (a cusp)
MERGE_U = 1e-9        # grid points closer than this in u are one
CUSP_SPEED = 1e-9     # |P'| below this fraction of the size of the curve's derivative: a cusp
MAX_STEPS = 1_000_000  # per segment: more is a posture turning absurdly fast along the path
_U0 = np.linspace(0.0, 1.0, FINE_U + 1)


class GridError(Exception):
    """A segment would need more than MAX_STEPS grid steps (``segment``, ``steps``)."""

    def __init__(self, segment: int, steps: float) -> None:
        super().__init__(f"segment {segment} needs {steps:.3g} grid steps")
        self.segment, self.steps = segment, steps


@dataclass(frozen=True, eq=False)
class MissionGrid:
    """The grid points of every segment, back to back (a joint's point once per segment)."""

    u: np.ndarray          # (P,) curve parameter
    s_m: np.ndarray        # (P,) arc length within the point's segment, strictly increasing there
    a_radpm: np.ndarray    # (P, n): A_j, rad/s of wheel per m/s of path speed
    b_radpm2: np.ndarray   # (P, n): B_j = dA_j/ds
    cusp: np.ndarray       # (P,) bool: the tangent is undefined here (the path speed must be 0)
    first: np.ndarray      # (segments + 1,) index of each segment's first point; P at the end
    owner: np.ndarray      # (P,) the point's segment

    def segment(self, i: int) -> slice:
        return slice(int(self.first[i]), int(self.first[i + 1]))


def _power(paths: Sequence[ArcLengthPath]) -> np.ndarray:
    """(segments, 6): P'(u) = a + b u + c u^2 per curve, as ax ay bx by cx cy."""
    return np.array([np.ravel(p.curve.d1_power) for p in paths])


def _derivatives(coef: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """(dx, dy, ddx, ddy) per u with its row of power coefficients ``coef`` (same leading shape)."""
    ax, ay, bx, by, cx, cy = (coef[..., j] for j in range(6))
    return (ax + u * (bx + u * cx), ay + u * (by + u * cy), bx + 2.0 * u * cx, by + 2.0 * u * cy)


def _grid_u(paths: Sequence[ArcLengthPath], postures: Sequence[PathPosture],
            coef: np.ndarray) -> list[np.ndarray]:
    """Each segment's grid in u (see the module docstring): the steps each fine interval of u
    needs (its arc length, the angle between the tangents at its ends, its turn of posture) are
    added up and spread evenly."""
    dx, dy, _, _ = _derivatives(coef[:, None, :], _U0[None, :])
    speed = np.sqrt(dx * dx + dy * dy)
    ds = 0.5 * (speed[:, 1:] + speed[:, :-1]) / FINE_U
    # at a cusp the tangent flips within one fine interval: at most pi, however small |P'| is
    turn = np.abs(np.arctan2(dx[:, :-1] * dy[:, 1:] - dy[:, :-1] * dx[:, 1:],
                             dx[:, :-1] * dx[:, 1:] + dy[:, :-1] * dy[:, 1:]))
    s0 = np.concatenate([np.zeros((len(paths), 1)), np.cumsum(ds, axis=1)], axis=1)
    out = []
    for j, (path, posture) in enumerate(zip(paths, postures)):
        theta = posture.theta_rad(s0[j] * (path.length_m / s0[j, -1]))
        need = ds[j] / STEP_M + (turn[j] + np.abs(np.diff(theta))) / STEP_RAD
        count = np.concatenate([[0.0], np.cumsum(need)])
        if not count[-1] <= MAX_STEPS:
            raise GridError(j, float(count[-1]))
        steps = max(MIN_STEPS, int(np.ceil(count[-1])))
        u = np.interp(np.linspace(0.0, count[-1], steps + 1), count, _U0)
        out.append(_merged(u, _near_minima(path, float(speed[j].max()), steps)))
    return out


def _merged(u: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """The grid ``u`` with the points ``extra`` (the speed minima and refinements: they stay); a
    point within MERGE_U of the one before it goes (a step that short has no acceleration worth
    the name: x_{k+1} - x_k would be rounding over it), the one before instead if only it may."""
    points = np.concatenate([extra, u])
    fixed = np.concatenate([np.ones(extra.size, bool), np.zeros(u.size, bool)])
    fixed[extra.size] = fixed[-1] = True                   # u = 0 and u = 1
    order = np.lexsort((~fixed, points))                  # equal points: the fixed one first
    points, fixed = points[order], fixed[order]
    close = np.diff(points) <= MERGE_U                    # step k .. k + 1
    drop = np.zeros(points.size, dtype=bool)
    drop[1:] = close & ~fixed[1:]                          # the later one, if it may go
    drop[:-1] |= close & fixed[1:] & ~fixed[:-1]           # else the earlier one
    return points[~drop]


def _near_minima(path: ArcLengthPath, top_speed_m: float, steps: int) -> np.ndarray:
    """The curve's speed minima, and geometric steps towards the sharp ones (cusps)."""
    minima = path.curve.speed_minima_u()
    extra = [minima]
    for um in minima.tolist():
        if float(path.curve.speed_m(np.array(um))) < SHARP_SPEED * top_speed_m:
            down = 0.5 ** np.arange(1, REFINE_LEVELS + 1) / steps
            extra.append(np.clip(np.concatenate([um - down, um + down]), 0.0, 1.0))
    return np.concatenate(extra)


def _arc_lengths(paths: Sequence[ArcLengthPath], grids_u: list[np.ndarray]
                 ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Each grid in u and its arc lengths, strictly increasing: a point with no arc length
    after the one before is dropped (next to a cusp the refinement's steps are ~1e-12 m), except
    a speed minimum or the end, which stays in place of the one before."""
    out_u, out_s = [], []
    for path, u in zip(paths, grids_u):
        s = path.arc_length_m(u)
        s[0], s[-1] = 0.0, path.length_m
        s = np.maximum.accumulate(s)
        keep = np.concatenate([[True], np.diff(s) > 0.0])
        if not keep[-1]:
            keep[-2], keep[-1] = False, True
        out_u.append(u[keep])
        out_s.append(s[keep])
    return out_u, out_s


@dataclass(frozen=True, eq=False)
class WheelModel:
    """A and B anywhere on the mission's segments: their paths, postures and the kinematics."""

    paths: Sequence[ArcLengthPath]
    postures: Sequence[PathPosture]
    matrix: np.ndarray   # (n, 3) inverse kinematics

    def coefficients(self, owner: np.ndarray, u: np.ndarray, s_m: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, cusp) at curve parameters ``u`` (arc length ``s_m``) of segments ``owner``."""
        coef = _power(self.paths)
        theta, rate, bend = np.empty_like(u), np.empty_like(u), np.empty_like(u)
        for j, q in enumerate(self.postures):
            pick = owner == j
            g = s_m[pick]
            theta[pick], rate[pick], bend[pick] = q.theta_rad(g), q.rate_radpm(g), q.curvature_radpm2(g)
        dx, dy, ddx, ddy = _derivatives(coef[owner], u)
        speed = np.sqrt(dx * dx + dy * dy)
        # where |P'| is down to rounding the tangent's direction is lost: the apex of a cusp,
        # where the path speed must be zero anyway (its curvature is unbounded)
        top = np.abs(coef).sum(axis=1)
        cusp = speed <= CUSP_SPEED * top[owner]
        safe = np.where(cusp, 1.0, speed)
        kappa = np.where(cusp, 0.0, (dx * ddy - dy * ddx) / (safe * safe * safe))
        tx, ty = dx / safe, dy / safe
        c, sn = np.cos(theta), np.sin(theta)
        tbx, tby = c * tx + sn * ty, c * ty - sn * tx      # R(-theta) T, the tangent in the body
        turn = kappa - rate                                # how fast the body tangent turns per m
        a = np.empty((u.size, self.matrix.shape[0]))
        b = np.empty_like(a)
        for j, (mx, my, mw) in enumerate(self.matrix.tolist()):
            a[:, j] = mx * tbx + my * tby + mw * rate
            b[:, j] = turn * (my * tbx - mx * tby) + mw * bend  # R(-theta) N = (-tby, tbx)
        return a, b, cusp

    def arc_length_m(self, owner: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Arc length within its segment of each (owner, u)."""
        s = np.empty_like(u)
        for j, path in enumerate(self.paths):
            pick = owner == j
            s[pick] = path.arc_length_m(u[pick])
        return s


def mission_grid(model: WheelModel, extra_u: Sequence[np.ndarray] | None = None) -> MissionGrid:
    """The grid of every segment and A, B on it; ``extra_u`` (per segment) are kept in the grid
    besides its own points (a refinement)."""
    paths = model.paths
    base = _grid_u(paths, model.postures, _power(paths))
    if extra_u is not None:
        base = [_merged(u, np.asarray(e, dtype=float)) for u, e in zip(base, extra_u)]
    grids_u, grids_s = _arc_lengths(paths, base)
    first = np.cumsum([0] + [u.size for u in grids_u])
    owner = np.repeat(np.arange(len(paths)), np.diff(first))
    u, s = np.concatenate(grids_u), np.concatenate(grids_s)
    a, b, cusp = model.coefficients(owner, u, s)
    return MissionGrid(u=u, s_m=s, a_radpm=a, b_radpm2=b, cusp=cusp, first=first, owner=owner)
