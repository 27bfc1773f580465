"""Reachability analysis on the mission's grid: the fastest x = sdot^2 at every grid point.

On the grid of ``wheelpath`` (points s_k, x_k = sdot^2, one constant path acceleration u_k per
step, so x_{k+1} = x_k + 2 (s_{k+1} - s_k) u_k) every wheel must hold

    |A_j(s_k) sdot_k| <= max_wheel_speed,
    |A_j(s_k) u_k + B_j(s_k) x_k| <= max_wheel_accel  and the same at s_{k+1} with x_{k+1},

i.e. a few linear inequalities in (x_k, u_k) per step.  This is reachability analysis as in
TOPP-RA (Pham & Pham 2018): a backward pass gives each point's largest x from which the end can
still be reached (braking as hard as the wheels allow, capped by the speed limit and by every
interior waypoint's ``v``); a forward pass then accelerates as hard as the wheels allow while
staying below it.  With only the path speed left, each step's linear program has two unknowns
and is solved in closed form (``reachability``); everything else is vectorised numpy, and
nothing goes to BLAS or LAPACK.

The limits are applied with ``MARGIN`` of headroom, which covers the wheels between the grid
points and the table's finite differences; where a wheel at a step's midpoint comes closer to
a limit than half of it, the step is halved and the passes rerun (``REFINE_ROUNDS`` at most).
The result checks itself against the limits at every grid point (:class:`InternalError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InternalError, PlanningError
from ..kinematics import Kinematics
from ..mission import Mission
from .reachability import Lines, sweep
from .wheelpath import MERGE_U, GridError, MissionGrid, WheelModel, mission_grid

MARGIN = 2e-3   # the limits planned for are max_wheel_speed and max_wheel_accel times 1 - MARGIN
REFINE_ROUNDS = 4  # halvings of the steps whose wheels bulge past the margin between their ends
ZERO_ALPHA = 1e-6  # |A_j| below this fraction of the largest |A| at a point: u does not move wheel j


@dataclass(frozen=True, eq=False)
class _Steps:
    """The mission's grid steps (all segments back to back): the forward and backward maps."""

    left: np.ndarray           # (K,) the grid point each step starts at (it ends at the next)
    ds_m: np.ndarray           # (K,)
    lines: Lines               # (K, R): x_{k+1} <= slope x_k + reach, one row per wheel bound
    cap: np.ndarray            # (K + 1,) largest x at each point (speed limit, waypoint v, accel)


def _step_rows(grid: MissionGrid, left: np.ndarray, max_accel: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per step from point ``left`` to the next: (ds, slope, reach, largest x it allows at its
    start)."""
    right = left + 1
    ds = (grid.s_m[right] - grid.s_m[left])[:, None]
    a, b = grid.a_radpm, grid.b_radpm2
    alpha = np.concatenate([a[left], a[right] + 2.0 * ds * b[right]], axis=1)  # coefficient of u_k
    beta = np.concatenate([b[left], b[right]], axis=1)                         # coefficient of x_k
    # a wheel (nearly) square to the body's motion: its acceleration hardly depends on u, so the
    # row bounds x alone (|beta x| <= max accel); dividing by its alpha would cancel catastrophically
    scale = np.abs(a).max(axis=1)
    scale_rows = np.concatenate([np.broadcast_to(scale[left, None], a[left].shape),
                                 np.broadcast_to(scale[right, None], a[right].shape)], axis=1)
    live = np.abs(alpha) > ZERO_ALPHA * scale_rows
    safe = np.where(live, alpha, 1.0)
    g = np.where(live, beta / safe, 0.0)         # u <= h - g x and u >= -h - g x
    h = np.where(live, max_accel / np.abs(safe), np.inf)
    # the step is feasible at x_k iff every lower bound on u is below every upper bound: for
    # rows r, r' that is -h_r - g_r x <= h_r' - g_r' x, i.e. x |g_r - g_r'| <= h_r + h_r'
    first, second = np.triu_indices(g.shape[1], 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        pair = (h[:, first] + h[:, second]) / np.abs(g[:, first] - g[:, second])
        flat = np.where(~live & (beta != 0.0), max_accel / np.abs(beta), np.inf)
    x_cap = np.minimum(pair.min(axis=1), flat.min(axis=1))
    return ds[:, 0], 1.0 - 2.0 * ds * g, 2.0 * ds * h, x_cap


def _point_caps(grid: MissionGrid, max_speed: float) -> np.ndarray:
    """Largest x at each grid point from the speed limit (0 at a cusp)."""
    peak = np.abs(grid.a_radpm).max(axis=1)
    with np.errstate(divide="ignore"):
        cap = np.where(peak > 0.0, (max_speed / np.where(peak > 0.0, peak, 1.0)) ** 2, np.inf)
    return np.where(grid.cusp, 0.0, cap)


def _mission_steps(mission: Mission, grid: MissionGrid, scale: float,
                   bounds: Sequence[float] | None = None) -> _Steps:
    """The steps of the whole mission: a segment's last point is the next one's first."""
    robot = mission.robot
    max_speed = robot.max_wheel_speed_radps * (1.0 - MARGIN) * scale
    max_accel = robot.max_wheel_accel_radps2 * (1.0 - MARGIN) * scale
    last = grid.first[1:] - 1                         # each segment's last point
    left = np.delete(np.arange(grid.s_m.size), last)  # the steps' first points
    ds, slope, reach, x_cap = _step_rows(grid, left, max_accel)
    point_cap = _point_caps(grid, max_speed)
    # mission point k: the step's start (k < K), the end of the last segment (k = K)
    cap = np.append(np.minimum(point_cap[left], x_cap), point_cap[-1])
    v = [wp.speed_mps for wp in mission.waypoints] if bounds is None else list(bounds)
    for j in range(1, len(v) - 1):  # a joint: both sides, and the interior v
        k = int(grid.first[j]) - j
        cap[k] = min(cap[k], point_cap[last[j - 1]], v[j] ** 2)
    return _Steps(left=left, ds_m=ds, lines=Lines(slope, reach), cap=cap)


def _backward(steps: _Steps, x_end: float) -> np.ndarray:
    """Each point's largest x from which the end (x_end) is reachable, braking hardest."""
    cap = steps.cap
    hi = sweep(steps.lines.inverted().reversed(), cap[-2::-1], cap[:0:-1], min(float(cap[-1]), x_end))
    return np.array(hi[::-1])


def _forward(steps: _Steps, hi: np.ndarray, x_start: float) -> np.ndarray:
    """Accelerate as hard as the wheels allow, below the backward pass's bound."""
    return np.array(sweep(steps.lines, hi[1:], hi[:-1], x_start))


@dataclass(frozen=True, eq=False)
class Profile:
    """The fastest x = sdot^2 at every mission point on the (refined) grid."""

    grid: MissionGrid
    steps: _Steps
    x: np.ndarray     # (K + 1,): mission point k starts step k; the last one ends the mission

    @property
    def ds_m(self) -> np.ndarray:
        return self.steps.ds_m

    def segment_steps(self, i: int) -> slice:
        """Segment i's steps (its points are the slice plus one more)."""
        return slice(int(self.grid.first[i]) - i, int(self.grid.first[i + 1]) - i - 1)


def solve(mission: Mission, model: WheelModel, scale: float = 1.0,
          bounds: Sequence[float] | None = None) -> Profile:
    """The fastest profile with the limits times ``scale`` (and 1 - MARGIN); ``bounds`` are the
    waypoints' speed bounds (default their ``v``; the first and last are the boundary speeds).

    Raises :class:`PlanningError` for boundary speeds the wheels cannot honour, a grid too fine
    to build; :class:`InternalError` if the result breaks the limits it was planned within."""
    extra: list[np.ndarray] = [np.zeros(0)] * len(model.paths)
    for _ in range(REFINE_ROUNDS + 1):
        grid = _grid(mission, model, extra)
        steps = _mission_steps(mission, grid, scale, bounds)
        x = _passes(mission, steps)
        split = _bulging_steps(mission, model, grid, steps, x, scale)
        if not split.any():
            break
        mid = 0.5 * (grid.u[steps.left[split]] + grid.u[steps.left[split] + 1])
        owner = grid.owner[steps.left[split]]
        extra = [np.concatenate([e, mid[owner == j]]) for j, e in enumerate(extra)]
    _check_limits(mission, grid, steps, x, scale)
    return Profile(grid, steps, x)


def inverse_matrix(mission: Mission) -> np.ndarray:
    """The robot's (n, 3) inverse kinematics; PlanningError for a degenerate layout."""
    try:
        return Kinematics.from_robot(mission.robot).inverse_matrix
    except ValueError as err:
        raise PlanningError(str(err), source=mission.source, field="robot.wheel_angles",
                            fix="spread the wheels so that they can drive x, y and rotation") from err


def _grid(mission: Mission, model: WheelModel, extra: list[np.ndarray]) -> MissionGrid:
    try:
        return mission_grid(model, extra)
    except GridError as err:
        i = err.segment
        raise PlanningError(
            f"segment {i} (waypoints[{i}] -> waypoints[{i + 1}]) turns so fast along the path that "
            f"it would need {err.steps:.3g} grid steps (the posture turns omega / v per metre at "
            "a waypoint)", source=mission.source, field=f"waypoints[{i}].omega",
            fix="lower the waypoints' omega or raise their v") from err


def _passes(mission: Mission, steps: _Steps) -> np.ndarray:
    """x at every point: the backward pass, then the forward pass; the boundary speeds checked."""
    v_start, v_end = mission.waypoints[0].speed_mps, mission.waypoints[-1].speed_mps
    hi = _backward(steps, v_end * v_end)
    if v_start * v_start > hi[0] * (1.0 + 1e-9):
        raise PlanningError(
            f"starts at v = {v_start:g} m/s, faster than the wheel limits allow there or than "
            f"they can brake from in time (at most {math.sqrt(max(hi[0], 0.0)):.4g} m/s)",
            source=mission.source, field="waypoints[0].v",
            fix="lower the first waypoint's v, or raise [robot] max_wheel_speed / max_wheel_accel")
    x = _forward(steps, hi, min(v_start * v_start, float(hi[0])))
    if x[-1] < v_end * v_end * (1.0 - 1e-9):
        raise PlanningError(
            f"ends at v = {v_end:g} m/s, which the wheels cannot reach along this path (at most "
            f"{math.sqrt(x[-1]):.4g} m/s)", source=mission.source,
            field=f"waypoints[{len(mission.waypoints) - 1}].v",
            fix="lower the last waypoint's v, or raise [robot] max_wheel_accel")
    x[-1] = v_end * v_end
    return x


def _bulging_steps(mission: Mission, model: WheelModel, grid: MissionGrid, steps: _Steps,
                   x: np.ndarray, scale: float) -> np.ndarray:
    """The steps whose wheels at the midpoint (in u) are within MARGIN / 2 of a limit: between
    its ends a wheel's acceleration A(s) u + B(s) x(s) is not linear in s."""
    left = steps.left
    wide = grid.u[left + 1] - grid.u[left] > 4.0 * MERGE_U
    pick = np.flatnonzero(wide)
    lo, hi = left[pick], left[pick] + 1
    u_mid = 0.5 * (grid.u[lo] + grid.u[hi])
    owner = grid.owner[lo]
    s_mid = model.arc_length_m(owner, u_mid)
    a, b, _ = model.coefficients(owner, u_mid, s_mid)
    accel = (x[pick + 1] - x[pick]) / (2.0 * steps.ds_m[pick])
    x_mid = np.maximum(x[pick] + 2.0 * accel * (s_mid - grid.s_m[lo]), 0.0)
    robot = mission.robot
    speed_ratio = np.abs(a).max(axis=1) * np.sqrt(x_mid) / (robot.max_wheel_speed_radps * scale)
    accel_ratio = (np.abs(a * accel[:, None] + b * x_mid[:, None]).max(axis=1)
                   / (robot.max_wheel_accel_radps2 * scale))
    split = np.zeros(left.size, dtype=bool)
    split[pick] = np.maximum(speed_ratio, accel_ratio) > 1.0 - 0.5 * MARGIN
    return split


def _check_limits(mission: Mission, grid: MissionGrid, steps: _Steps, x: np.ndarray,
                  scale: float) -> None:
    """The plan's own check: every wheel within the robot's limits at both ends of every step.

    Raises :class:`InternalError` (a bug, not bad input) naming the first step that is not."""
    left, right = steps.left, steps.left + 1
    u = (x[1:] - x[:-1]) / (2.0 * steps.ds_m)
    a, b = grid.a_radpm, grid.b_radpm2
    speed = np.abs(a[left]) * np.sqrt(x[:-1])[:, None]
    accel = np.maximum(np.abs(a[left] * u[:, None] + b[left] * x[:-1, None]),
                       np.abs(a[right] * u[:, None] + b[right] * x[1:, None]))
    robot = mission.robot
    bad = ((speed.max(axis=1) > robot.max_wheel_speed_radps * scale * (1.0 + 1e-9))
           | (accel.max(axis=1) > robot.max_wheel_accel_radps2 * scale * (1.0 + 1e-9)))
    if bad.any():
        k = int(np.argmax(bad))
        raise InternalError(f"the fastest plan of {mission.source} breaks the wheel limits it was "
                            f"planned within at step {k} ({float(np.sum(steps.ds_m[:k])):.6g} m along "
                            f"the path): wheel speed {float(speed[k].max()):.6g} rad/s, accel "
                            f"{float(accel[k].max()):.6g} rad/s^2")


