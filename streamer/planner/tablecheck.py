"""The sampled table checks itself before it is used: positions, posture and direction of travel.

A table is many independent samples of the trajectory (each row evaluates the arc-length
inverse, the speed law and the posture at its own time), so a fault in any of them shows as
rows that disagree with their neighbours.  Every step from row k to row k+1 (times clamped to
the end of the mission, as the rows are; h the step's time) is held to:

* **position**: (x, y)_{k+1} - (x, y)_k equals the trapezoid integral of the velocities within
  ``tol_k = TOL_ABS_M + h^2 A_k``.  A_k bounds the acceleration inside the step from the steps
  k-2 and k+2, which share no row with it (a wrong row cannot excuse itself): the larger of
  their mean accelerations |dv| / h plus twice the change between them.  The trapezoid rule
  errs by at most h^2 a / 8 for a step in acceleration inside the row and by h^3 j / 12 for a
  smooth one, well inside the bound;
* **posture**: theta likewise against the integral of omega (``TOL_ABS_RAD + h^2 alpha_k``);
* **direction**: the chord's direction lies within the turn of the velocity over the step (plus
  ``TOL_TURN_RAD`` and the position tolerance seen from the chord) of the velocity at row k.

Those bounds need rows that resolve the motion.  A step whose tolerance beyond the absolute
floor (``h^2 A_k``), or whose own velocity change times h, is more than ``RESOLVED`` of its chord
or angle (a tight turn at speed, the approach to a stop or a cusp), or which, or whose
neighbours k-2, k+2, turn the velocity by more than ``MAX_TURN_RAD`` (then its two neighbours
too: what is sharp inside a step reaches into theirs), is not judged at the table's rate: the
trajectory is sampled again at ``REFINE`` sub-steps between the step's own two rows (kept as
they are: they are what is checked) and those are held to the same rules, down to
``REFINE_LEVELS`` levels; what is still unresolved then (a true cusp) passes.  A step near rest
that only the floor makes loose is judged where it is: each sub-step would have the same floor,
a weaker check in sum; and a coarse step off by less than ``FLOOR_M`` / ``FLOOR_RAD`` passes at
once (no robot moves by that).  So a row whose velocity alone is turned by more than ``MAX_TURN_RAD``
cannot be told from such a loop; nor a velocity off by more than ``RESOLVED`` of the speed from
a kink; a smaller error, or a wrong position, fails.
Tables coarser than :data:`MIN_CHECK_RATE_HZ` are checked through the trajectory sampled at
that rate.

A stuck or jumping arc-length inverse (the defect this guards against: x standing still for
rows, then a 0.15 m jump) is off by a whole step, several thousand times its tolerance; the rows
of the shipped examples sit a factor of 20 or more inside theirs at 100 to 4000 Hz.  A failure is
a bug, never bad input: :class:`InternalError` names the segment and the row.  Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InternalError
from .trajectory import Trajectory

TOL_ABS_M = 1e-8      # rounding of positions of a few metres, and of the time grid
TOL_ABS_RAD = 1e-7    # the paper posture's coefficients cancel (condition up to 1e8)
TOL_TURN_RAD = 1e-6
MIN_CHORD_M = 1e-9    # shorter steps (at rest) have no direction worth checking
RESOLVED = 0.05       # a step whose tolerance exceeds this fraction of its own motion is refined
MAX_TURN_RAD = 0.1
REFINE = 16
REFINE_LEVELS = 3
MIN_CHECK_RATE_HZ = 100.0
FLOOR_M = 1e-6        # a coarse step off by less passes without refinement
FLOOR_RAD = 1e-6
CHECKED_COLUMNS = ("x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "omega_radps")


@dataclass(frozen=True)
class _Windows:
    """Runs of samples checked step by step: (windows, samples) arrays, and for each window
    the table row its first sample belongs to."""

    t_s: np.ndarray
    cols: dict[str, np.ndarray]
    segment: np.ndarray
    row: np.ndarray


def check_table(trajectory: Trajectory, rate_hz: float, rows: dict[str, np.ndarray]) -> None:
    """Check a table's ``rows`` (sampled from ``trajectory`` at ``rate_hz``: ``t_s``, ``segment``
    and :data:`CHECKED_COLUMNS` at least), refining where they do not resolve the motion.

    Raises :class:`InternalError` naming the segment and the row of the first failing step.
    """
    if rate_hz < MIN_CHECK_RATE_HZ:
        rows = trajectory.sample_columns(trajectory.times_at_rate_s(MIN_CHECK_RATE_HZ),
                                         CHECKED_COLUMNS)
    windows = _Windows(rows["t_s"][None, :], {k: rows[k][None, :] for k in CHECKED_COLUMNS},
                       rows["segment"][None, :], np.zeros(1, dtype=np.int64))
    if windows.t_s.shape[1] < 2:
        return
    where = _check_windows(windows, trajectory.duration_s)
    for _ in range(REFINE_LEVELS):
        if where[0].size == 0:
            return
        windows = _refine(trajectory, windows, where)
        where = _check_windows(windows, trajectory.duration_s)


def check_samples(t_s: np.ndarray, duration_s: float, columns: dict[str, np.ndarray],
                  segment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check consecutive samples (1-D ``columns`` of :data:`CHECKED_COLUMNS`, world frame, at
    ``t_s``, of a mission lasting ``duration_s``) and return the steps too coarse to judge (as
    (window, step) index arrays) for the caller to refine.

    Raises :class:`InternalError` naming the segment and the row of the first failing step.
    """
    windows = _Windows(t_s[None, :], {k: columns[k][None, :] for k in CHECKED_COLUMNS},
                       segment[None, :], np.zeros(1, dtype=np.int64))
    return _check_windows(windows, duration_s)


def _check_windows(w: _Windows, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    h = np.diff(np.clip(w.t_s, 0.0, duration_s), axis=-1)
    c = w.cols
    dx, dy, dtheta = (np.diff(c[k], axis=-1) for k in ("x_m", "y_m", "theta_rad"))
    vx, vy, omega = c["vx_mps"], c["vy_mps"], c["omega_radps"]
    err_m = np.hypot(dx - _trapezoid(vx, h), dy - _trapezoid(vy, h))
    tol_m = TOL_ABS_M + h * h * _accel_bound(h, np.diff(vx, axis=-1), np.diff(vy, axis=-1))
    err_rad = np.abs(dtheta - _trapezoid(omega, h))
    tol_rad = TOL_ABS_RAD + h * h * _accel_bound(h, np.diff(omega, axis=-1))
    chord_m = np.hypot(dx, dy)
    turn_rad = np.abs(_angle_between(vx[..., 1:], vy[..., 1:], vx[..., :-1], vy[..., :-1]))
    # the step's own velocity change counts here (never in the tolerance): a step in which
    # the velocity changes by more than RESOLVED of the distance over the time is resampled
    own_m = h * np.hypot(np.diff(vx, axis=-1), np.diff(vy, axis=-1))
    own_rad = h * np.abs(np.diff(omega, axis=-1))
    # what makes a step too coarse is the dynamic part of its tolerance: the absolute floor is
    # rounding, and it is no less than the floor of every sub-step refining would give it
    coarse = (((np.maximum(tol_m - TOL_ABS_M, own_m) > RESOLVED * chord_m) & (chord_m > MIN_CHORD_M))
              | ((np.maximum(tol_rad - TOL_ABS_RAD, own_rad) > RESOLVED * np.abs(dtheta))
                 & (np.abs(dtheta) > TOL_ABS_RAD))
              | (_neighbours_max(turn_rad) > MAX_TURN_RAD))
    # a step that turns sharply itself (a cusp or a loop inside it), and the steps beside it:
    # the sharp motion reaches into its neighbours' rows
    sharp = turn_rad > MAX_TURN_RAD
    coarse |= sharp
    coarse[..., 1:] |= sharp[..., :-1]
    coarse[..., :-1] |= sharp[..., 1:]
    judged = ~coarse
    _fail_first(judged & (err_m > tol_m), "position", err_m, tol_m, "m", w)
    _fail_first(judged & (err_rad > tol_rad), "posture", err_rad, tol_rad, "rad", w)
    off_rad = np.abs(_angle_between(dx, dy, vx[..., :-1], vy[..., :-1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        allowed_rad = turn_rad + TOL_TURN_RAD + 2.0 * tol_m / chord_m
    moving = (chord_m > MIN_CHORD_M) & (np.hypot(vx[..., :-1], vy[..., :-1]) > 0.0)
    _fail_first(judged & moving & (off_rad > allowed_rad), "direction of travel", off_rad,
                allowed_rad, "rad", w)
    # a coarse step whose error is below the floor passes as it is: refining cannot find more
    # than that, and it moves no robot (a wheel LSB of 0.01 rad/s on a 5 cm wheel is 0.5 um a ms)
    window, step = np.nonzero(coarse & ((err_m > FLOOR_M) | (err_rad > FLOOR_RAD)))
    return window, step


def _refine(trajectory: Trajectory, w: _Windows, where: tuple[np.ndarray, np.ndarray]) -> _Windows:
    """New windows of REFINE sub-steps over each coarse step."""
    window, step = where
    t0, t1 = w.t_s[window, step], w.t_s[window, step + 1]
    t = t0[:, None] + (t1 - t0)[:, None] * np.linspace(0.0, 1.0, REFINE + 1)
    cols = trajectory.sample_columns(t.ravel(), CHECKED_COLUMNS)
    fine = {k: cols[k].reshape(t.shape) for k in CHECKED_COLUMNS}
    for k, v in fine.items():  # the step's own two samples stay: they are what is checked
        v[:, 0], v[:, -1] = w.cols[k][window, step], w.cols[k][window, step + 1]
    return _Windows(t, fine, cols["segment"].reshape(t.shape), w.row[window] + step)


def _neighbours_max(v: np.ndarray) -> np.ndarray:
    """Per step k, the larger value of the steps k-2 and k+2 (no row in common with step k)."""
    first, last = v[..., :1], v[..., -1:]
    padded = np.concatenate([first, first, v, last, last], axis=-1)
    return np.maximum(padded[..., :-4], padded[..., 4:])


def _trapezoid(v: np.ndarray, h: np.ndarray) -> np.ndarray:
    return 0.5 * h * (v[..., 1:] + v[..., :-1])


def _accel_bound(h: np.ndarray, *dv: np.ndarray) -> np.ndarray:
    """Per step k, the larger mean acceleration |dv| / h of the steps k-2 and k+2, plus twice
    the change between them (0 where h is 0); ``dv`` are the components of the velocity steps,
    along the last axis."""
    def padded(r: np.ndarray) -> np.ndarray:
        first, last = r[..., :1], r[..., -1:]
        return np.concatenate([first, first, r, last, last], axis=-1)

    rates = [padded(np.divide(d, h, out=np.zeros_like(d), where=h > 0.0)) for d in dv]
    before = np.sqrt(sum(r[..., :-4] ** 2 for r in rates))
    after = np.sqrt(sum(r[..., 4:] ** 2 for r in rates))
    change = np.sqrt(sum((r[..., 4:] - r[..., :-4]) ** 2 for r in rates))
    return np.maximum(before, after) + 2.0 * change


def _angle_between(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    """Signed angle from b to a (rad, in [-pi, pi])."""
    return np.arctan2(bx * ay - by * ax, bx * ax + by * ay)


def _fail_first(bad: np.ndarray, what: str, err: np.ndarray, tol: np.ndarray, unit: str,
                w: _Windows) -> None:
    if not bad.any():
        return
    window, step = (int(i[0]) for i in np.nonzero(bad))
    row = int(w.row[window]) + step + 1 if w.t_s.shape[0] == 1 else int(w.row[window]) + 1
    at = (f"row {row}" if w.t_s.shape[0] == 1
          else f"row {row} (between rows {row - 1} and {row}, at a sub-step)")
    raise InternalError(
        f"the sampled table fails its {what} check in segment {int(w.segment[window, step + 1])} "
        f"at {at}, t = {float(w.t_s[window, step + 1]):.6f} s ({np.count_nonzero(bad)} steps "
        f"in all): the step is off by {float(err[window, step]):.3g} {unit}, more than the "
        f"{float(tol[window, step]):.3g} {unit} the samples' own accelerations allow")
