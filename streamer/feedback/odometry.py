"""Odometry from the measured wheel speeds: forward kinematics, then the pose integrated.

The samples arrive one controller at a time (ODrive, VESC, CANopen) or all wheels at
once (native); at every sample the base's wheel speeds are the last measured value of
each wheel (zero before a wheel's first sample: the base starts at rest).  Their body
twist (``Kinematics.forward``, the same numbers on every machine) is integrated by the
trapezoid rule between consecutive samples: first the heading, then the world-frame
velocity, rotated by the heading at each sample.  The integration starts at the first
sample, from the planned start pose.

:class:`Odometry` carries its state from one chunk of samples to the next, so the
``--feedback-log`` writer (chunk by chunk, while streaming) and the report (all samples
at once) compute the same additions in the same order.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import Kinematics, world_from_body


def hold_last(radps: np.ndarray, carry: np.ndarray) -> np.ndarray:
    """(k, n) samples with NaN where a wheel was not measured -> each wheel's last value
    (``carry`` (n,) before the first one)."""
    k, n = radps.shape
    out = np.empty_like(radps)
    positions = np.arange(k)
    for wheel in range(n):
        column = radps[:, wheel]
        last = np.maximum.accumulate(np.where(np.isnan(column), -1, positions))
        out[:, wheel] = np.where(last >= 0, column[np.maximum(last, 0)], carry[wheel])
    return out


class Odometry:
    """The pose integrated from measured wheel speeds, chunk after chunk of samples."""

    def __init__(self, kinematics: Kinematics, start_pose: tuple[float, float, float]) -> None:
        self.kinematics = kinematics
        self.held = np.zeros(kinematics.n_wheels)  # rad/s at each wheel, last measured
        self.pose = tuple(map(float, start_pose))   # x m, y m, theta rad at the last sample
        self.samples = 0
        self._last: tuple[float, float, float, float] | None = None  # t s, omega, vx, vy world

    def advance(self, t_s: np.ndarray, radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integrate the samples at ``t_s`` (k,), ``radps`` (k, n) with NaN for wheels a
        sample does not cover.  Returns the held wheel speeds (k, n) and the pose (k, 3)
        (x m, y m, theta rad) at each sample."""
        t = np.asarray(t_s, dtype=np.float64)
        if t.size == 0:
            return np.zeros((0, self.kinematics.n_wheels)), np.zeros((0, 3))
        held = hold_last(np.asarray(radps, dtype=np.float64), self.held)
        vxb, vyb, omega = self.kinematics.forward(held)
        x0, y0, theta0 = self.pose
        if self._last is None:  # the integration starts at the first sample (dt = 0 there)
            self._last = (float(t[0]), 0.0, 0.0, 0.0)
        t_prev, omega_prev, vx_prev, vy_prev = self._last
        dt = np.maximum(np.diff(t, prepend=t_prev), 0.0)
        theta = np.cumsum(np.concatenate([[theta0], 0.5 * dt * (np.concatenate(
            [[omega_prev], omega[:-1]]) + omega)]))[1:]
        vx, vy = world_from_body(theta, vxb, vyb)
        x = np.cumsum(np.concatenate([[x0], 0.5 * dt * (np.concatenate([[vx_prev], vx[:-1]]) + vx)]))
        y = np.cumsum(np.concatenate([[y0], 0.5 * dt * (np.concatenate([[vy_prev], vy[:-1]]) + vy)]))
        poses = np.column_stack([x[1:], y[1:], theta])
        self.held = held[-1].copy()
        self.pose = (float(x[-1]), float(y[-1]), float(theta[-1]))
        self._last = (float(t[-1]), float(omega[-1]), float(vx[-1]), float(vy[-1]))
        self.samples += int(t.size)
        return held, poses


def integrate_odometry(kinematics: Kinematics, start_pose: tuple[float, float, float],
                       t_s: np.ndarray, radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Odometry.advance` of all samples at once: (held (k, n), pose (k, 3))."""
    return Odometry(kinematics, start_pose).advance(t_s, radps)
