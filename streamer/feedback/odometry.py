"""Odometry from the measured wheel speeds: forward kinematics, then the pose integrated.

The samples arrive one controller at a time (ODrive, VESC, CANopen: each wheel at its own
phase) or all wheels at once (native).  The forward kinematics needs every wheel at the
same instant, so at each sample's time every wheel's speed is interpolated linearly
between that wheel's own samples (:class:`WheelResampler`; zero before a wheel's first
sample, the base starting at rest; its last value after its last sample).  Holding each
wheel's last value instead would make the wheels' speeds up to one feedback period old
by different amounts: with 100 Hz estimates per wheel the case study's odometry ends
7.1 mm from the integral of the motors' true speeds, where interpolation ends 0.3 mm
from it.

The body twist of those speeds (``Kinematics.forward``, the same numbers on every
machine) is integrated by the trapezoid rule between consecutive samples: first the
heading, then the world-frame velocity, rotated by the heading at each sample.  The
integration starts at the first sample, from the planned start pose.

Both carry their state from one chunk of samples to the next, so the ``--feedback-log``
writer (chunk by chunk, while streaming) and the report (all samples at once) compute
the same additions in the same order.  A row is interpolated once every wheel has a
sample at or after it, or once it is ``WAIT_LIMIT_S`` older than the newest sample (a
controller that went quiet does not hold the log back: its last value is held).
"""

from __future__ import annotations

import numpy as np

from ..kinematics import Kinematics, world_from_body

WAIT_LIMIT_S = 0.1


class WheelResampler:
    """Samples with NaN where a wheel was not measured -> every wheel at every sample time."""

    def __init__(self, n_wheels: int) -> None:
        self.n_wheels = n_wheels
        self._anchor: list[tuple[float, float] | None] = [None] * n_wheels  # last sample emitted
        self._t = np.zeros(0)
        self._radps = np.zeros((0, n_wheels))

    def advance(self, t_s: np.ndarray, radps: np.ndarray,
                final: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Add samples (t (k,), rad/s (k, n) with NaN); returns the rows ready (all of them when
        ``final``): (t (m,), rad/s (m, n)) with every wheel filled in."""
        t = np.concatenate([self._t, np.asarray(t_s, dtype=np.float64)])
        raw = np.vstack([self._radps, np.asarray(radps, dtype=np.float64)])
        if t.size == 0:
            return t, raw
        have = ~np.isnan(raw)
        ready = t.size
        if not final:
            horizon = min((float(t[have[:, w]][-1]) if have[:, w].any() else -np.inf)
                          for w in range(self.n_wheels))
            until = max(horizon, float(t[-1]) - WAIT_LIMIT_S)
            ready = int(np.searchsorted(t, until, side="right"))
        out = np.empty((ready, self.n_wheels))
        for wheel in range(self.n_wheels):
            out[:, wheel] = self._wheel(wheel, t, raw[:, wheel], have[:, wheel], ready)
        self._t, self._radps = t[ready:], raw[ready:]
        return t[:ready], out

    def _wheel(self, wheel: int, t: np.ndarray, column: np.ndarray, have: np.ndarray,
               ready: int) -> np.ndarray:
        xs, ys = t[have], column[have]
        anchor = self._anchor[wheel]
        if anchor is not None:
            xs, ys = np.concatenate([[anchor[0]], xs]), np.concatenate([[anchor[1]], ys])
        if xs.size == 0:
            return np.zeros(ready)
        values = np.interp(t[:ready], xs, ys, left=0.0 if anchor is None else ys[0])
        used = have[:ready]
        if used.any():
            last = int(np.flatnonzero(used)[-1])
            self._anchor[wheel] = (float(t[last]), float(column[last]))
        return values


class Odometry:
    """The pose integrated from measured wheel speeds, chunk after chunk of samples."""

    def __init__(self, kinematics: Kinematics, start_pose: tuple[float, float, float]) -> None:
        self.kinematics = kinematics
        self.resampler = WheelResampler(kinematics.n_wheels)
        self.pose = (float(start_pose[0]), float(start_pose[1]), float(start_pose[2]))
        self.samples = 0
        self._last: tuple[float, float, float, float] | None = None  # t s, omega, vx, vy world

    def advance(self, t_s: np.ndarray, radps: np.ndarray,
                final: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Add samples (t (k,) s, rad/s (k, n) with NaN for wheels a sample does not cover).

        Returns the rows ready (``WheelResampler``): their times (m,), every wheel's speed
        (m, n) and the pose (m, 3) (x m, y m, theta rad) at each.
        """
        t, wheels = self.resampler.advance(t_s, radps, final)
        if t.size == 0:
            return t, wheels, np.zeros((0, 3))
        vxb, vyb, omega = self.kinematics.forward(wheels)
        x0, y0, theta0 = self.pose
        if self._last is None:  # the integration starts at the first sample (dt = 0 there)
            self._last = (float(t[0]), 0.0, 0.0, 0.0)
        t_prev, omega_prev, vx_prev, vy_prev = self._last
        half_dt = 0.5 * np.maximum(np.diff(t, prepend=t_prev), 0.0)
        theta = _cumulative(theta0, half_dt * (_previous(omega_prev, omega) + omega))
        vx, vy = world_from_body(theta, vxb, vyb)
        x = _cumulative(x0, half_dt * (_previous(vx_prev, vx) + vx))
        y = _cumulative(y0, half_dt * (_previous(vy_prev, vy) + vy))
        self.pose = (float(x[-1]), float(y[-1]), float(theta[-1]))
        self._last = (float(t[-1]), float(omega[-1]), float(vx[-1]), float(vy[-1]))
        self.samples += int(t.size)
        return t, wheels, np.column_stack([x, y, theta])


def _previous(first: float, values: np.ndarray) -> np.ndarray:
    return np.concatenate([[first], values[:-1]])


def _cumulative(start: float, increments: np.ndarray) -> np.ndarray:
    """start + running sum, added one after the other (the same order chunk by chunk)."""
    return np.cumsum(np.concatenate([[start], increments]))[1:]


def integrate_odometry(kinematics: Kinematics, start_pose: tuple[float, float, float],
                       t_s: np.ndarray, radps: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray]:
    """:meth:`Odometry.advance` of all samples at once (final): (t, wheels, poses)."""
    return Odometry(kinematics, start_pose).advance(t_s, radps, final=True)
