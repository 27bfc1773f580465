"""What the wheels were told, on the time axis of the feedback: the commanded table and the
planned pose.

Row k of the table is sent ``k * period_s`` after row 0; the time ``t_s`` of a feedback
sample is its receive time minus the send time of row 0.  The controller holds a row
until the next one, so the command at ``t_s`` is row ``floor(t_s / period_s)`` (before
row 0 the start sequence commands zero; after the last row, the last row is held: zero
for a table that ends at rest).  The planned pose is the table's, interpolated between
rows (it is continuous), and held at either end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tableview import StreamTable


def _readonly(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=np.float64)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class CommandedPlan:
    """The commanded wheel speeds (rows, n) in rad/s at the wheel, one row per ``period_s``
    from row 0 at t = 0, and the planned pose (x m, y m, theta rad) of each row."""

    period_s: float
    wheel_radps: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    theta_rad: np.ndarray

    def __post_init__(self) -> None:
        rows = self.wheel_radps.shape[0]
        if self.wheel_radps.ndim != 2 or rows < 1 or not self.period_s > 0:
            raise ValueError(f"need (rows >= 1, n) wheel speeds and a period > 0, not "
                             f"{self.wheel_radps.shape} and {self.period_s}")
        if not self.x_m.shape == self.y_m.shape == self.theta_rad.shape == (rows,):
            raise ValueError("the pose columns must have one value per row")

    @classmethod
    def from_table(cls, table: StreamTable) -> "CommandedPlan":
        """The plan of a finished table (its rows at its rate)."""
        return cls(float(table.period_s), _readonly(table.wheel_radps), _readonly(table.x_m),
                   _readonly(table.y_m), _readonly(table.theta_rad))

    @property
    def rows(self) -> int:
        return int(self.wheel_radps.shape[0])

    @property
    def n_wheels(self) -> int:
        return int(self.wheel_radps.shape[1])

    @property
    def end_s(self) -> float:
        """When the last row was sent (t of row rows - 1)."""
        return (self.rows - 1) * self.period_s

    def held_wheel_radps(self, t_s: np.ndarray) -> np.ndarray:
        """The command in force at each ``t_s`` (k,): (k, n) rad/s at the wheel."""
        index = np.floor(np.asarray(t_s, dtype=np.float64) / self.period_s)
        before = index < 0
        rows = np.clip(index, 0, self.rows - 1).astype(np.int64)
        out = self.wheel_radps[rows]
        out[before] = 0.0
        return out

    def pose_at(self, t_s: np.ndarray) -> np.ndarray:
        """The planned pose at each ``t_s`` (k,): (k, 3) x m, y m, theta rad."""
        grid = np.arange(self.rows) * self.period_s
        t = np.asarray(t_s, dtype=np.float64)
        return np.column_stack([np.interp(t, grid, column)
                                for column in (self.x_m, self.y_m, self.theta_rad)])

    @property
    def start_pose(self) -> tuple[float, float, float]:
        return float(self.x_m[0]), float(self.y_m[0]), float(self.theta_rad[0])


def sent_plan(table: StreamTable, last_row: int, max_wheel_accel_radps2: float) -> CommandedPlan:
    """What a stream that stopped after ``last_row`` commanded: rows 0 .. ``last_row`` at their
    times, then the safe stop's ramp from that row (``streamer.safestop.ramp_to_zero``, one
    row per period), then zero.  The planned pose along the ramp is the pose the ramp's
    wheel speeds drive the base to from that row's pose (forward kinematics, trapezoid).
    The whole table when it ended at rest after its last row."""
    from ..kinematics import Kinematics
    from ..safestop import ramp_to_zero
    from .odometry import integrate_odometry
    full = CommandedPlan.from_table(table)
    last = min(max(int(last_row), 0), full.rows - 1)
    ramp = ramp_to_zero(full.wheel_radps[last], max_wheel_accel_radps2, float(table.rate_hz))
    if last == full.rows - 1 and not len(ramp):
        return full
    wheels = np.vstack([full.wheel_radps[:last + 1], np.atleast_2d(ramp),
                        np.zeros((1, full.n_wheels))])
    start = (float(full.x_m[last]), float(full.y_m[last]), float(full.theta_rad[last]))
    after = wheels[last:]
    t_s = np.arange(after.shape[0]) * full.period_s
    _, _, poses = integrate_odometry(Kinematics.from_robot(table.robot), start, t_s, after)
    return CommandedPlan(full.period_s, _readonly(wheels),
                         *(_readonly(np.concatenate([column[:last], poses[:, i]]))
                           for i, column in enumerate((full.x_m, full.y_m, full.theta_rad))))
