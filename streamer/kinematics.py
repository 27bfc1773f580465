"""Body twist <-> wheel speeds for omni and mecanum bases (layouts: streamer/MISSION.md, [robot]).

Each robot kind gives its inverse matrix (:mod:`streamer.robots`); it is built once per
robot and applied to a whole table in one numpy operation.  Wheel speeds here are rad/s *at the wheel*, before
``directions`` and ``gear_ratio``; those two are applied only when converting
to controller units (:func:`controller_radps`).

Sign conventions follow ros2_controllers: ``omni_wheel_drive_controller``
(wheel i at angle phi_i, ``w_i = (sin(phi_i) vx - cos(phi_i) vy - R omega) / r``)
and ``mecanum_drive_controller`` (order FL, FR, RL, RR, ``k = lx + ly``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .robots import RobotConfig, mecanum, omni, robot_kind



RANK_TOLERANCE = 1e-9  # det(M^T M) below this fraction of (trace / 3)^3: rank < 3


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


def _inverse_3x3(a: list[list[float]], kind: str) -> list[list[float]]:
    """The inverse of the symmetric positive semi-definite 3x3 ``a`` by its adjugate, in plain
    floats (a fixed order of operations: no LAPACK, no BLAS).  Raises ValueError when ``a`` is
    singular (relative to its size: a layout that cannot produce every body twist)."""
    cof = [[a[(i + 1) % 3][(j + 1) % 3] * a[(i + 2) % 3][(j + 2) % 3]
            - a[(i + 1) % 3][(j + 2) % 3] * a[(i + 2) % 3][(j + 1) % 3] for j in range(3)]
           for i in range(3)]
    det = a[0][0] * cof[0][0] + a[0][1] * cof[0][1] + a[0][2] * cof[0][2]
    size = (a[0][0] + a[1][1] + a[2][2]) / 3.0
    if not det > RANK_TOLERANCE * size * size * size:
        raise ValueError(f"{kind} wheel layout cannot produce every body twist (rank < 3)")
    return [[cof[j][i] / det for j in range(3)] for i in range(3)]  # adjugate = cofactors^T


def least_squares_forward(matrix: np.ndarray, kind: str = "robot") -> np.ndarray:
    """(M^T M)^-1 M^T of an (n, 3) inverse matrix M: its pseudo-inverse when M has rank 3,
    computed in plain floats so that it is the same on every machine.  Raises ValueError
    for rank < 3."""
    rows = np.asarray(matrix, dtype=np.float64).tolist()
    gram = [[sum(r[i] * r[j] for r in rows) for j in range(3)] for i in range(3)]
    inv = _inverse_3x3(gram, kind)
    return np.array([[sum(inv[j][k] * r[k] for k in range(3)) for r in rows] for j in range(3)])


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Linear map between the body twist (vx_body, vy_body, omega) and wheel rad/s.

    ``inverse_matrix`` is (n_wheels, 3) in (rad/s) per (m/s, m/s, rad/s);
    ``forward_matrix`` is its Moore-Penrose pseudo-inverse (3, n_wheels), the
    least-squares forward kinematics when there are more than three wheels, computed in
    closed form, (M^T M)^-1 M^T, in plain floats; ``forward`` applies it one column at a
    time.  Neither goes through LAPACK or BLAS, so odometry is the same on every machine.
    """

    kind: str
    inverse_matrix: np.ndarray
    forward_matrix: np.ndarray

    @classmethod
    def from_matrix(cls, kind: str, inverse_matrix: np.ndarray) -> "Kinematics":
        """Build from an (n, 3) inverse matrix; raises ValueError if it is rank deficient."""
        matrix = _readonly(inverse_matrix)
        if matrix.ndim != 2 or matrix.shape[1] != 3 or matrix.shape[0] < 3:
            raise ValueError(f"inverse matrix must be (n >= 3, 3), not {matrix.shape}")
        if not np.all(np.isfinite(matrix)):
            raise ValueError(f"{kind} wheel layout has a non-finite coefficient")
        return cls(kind, matrix, _readonly(least_squares_forward(matrix, kind)))

    @classmethod
    def omni(cls, wheel_angles_rad: tuple[float, ...], base_radius_m: float,
             wheel_radius_m: float, kind: str = "omni") -> "Kinematics":
        """Omni wheels at angles phi_i (rad), distance R (m) from the centre, radius r (m).

        Raises ValueError if the layout is degenerate (e.g. all wheels parallel).
        """
        return cls.from_matrix(kind, omni.inverse_rows(wheel_angles_rad, base_radius_m,
                                                       wheel_radius_m))

    @classmethod
    def mecanum(cls, half_length_m: float, half_width_m: float,
                wheel_radius_m: float) -> "Kinematics":
        """Mecanum base, wheel order FL, FR, RL, RR; lengths in m."""
        return cls.from_matrix("mecanum", mecanum.inverse_rows(half_length_m, half_width_m,
                                                               wheel_radius_m))

    @classmethod
    def from_robot(cls, robot: RobotConfig) -> "Kinematics":
        """The kinematics of a mission's ``[robot]`` (its kind's matrix, :mod:`streamer.robots`).

        Raises ValueError for an unknown kind or a degenerate layout.
        """
        return cls.from_matrix(robot.kind, robot_kind(robot.kind).inverse_matrix(robot))

    @cached_property
    def _forward_rows(self) -> list[list[float]]:
        return self.forward_matrix.tolist()

    @property
    def n_wheels(self) -> int:
        return int(self.inverse_matrix.shape[0])

    def inverse(self, vx_body_mps: np.ndarray, vy_body_mps: np.ndarray,
                omega_radps: np.ndarray) -> np.ndarray:
        """Wheel speeds (rows, n_wheels) in rad/s at the wheel for body-frame twists.

        Inputs are same-shape arrays (or scalars) in m/s, m/s, rad/s.
        """
        vx, vy, omega = np.broadcast_arrays(np.asarray(vx_body_mps, dtype=np.float64),
                                            np.asarray(vy_body_mps, dtype=np.float64),
                                            np.asarray(omega_radps, dtype=np.float64))
        # one wheel at a time on contiguous columns, not stack + matmul (a (rows, 3) @ (3, n)
        # product goes to BLAS, whose threads cost more than the work on 2 shared cores) nor
        # a broadcast over a length-n last axis (numpy's inner loop would be n long): 3x faster
        m = self.inverse_matrix
        wheel = np.empty(vx.shape + (self.n_wheels,))
        acc, tmp = np.empty(vx.shape), np.empty(vx.shape)
        for i, (kx, ky, kw) in enumerate(m.tolist()):
            np.multiply(vx, kx, out=acc)
            acc += np.multiply(vy, ky, out=tmp)
            acc += np.multiply(omega, kw, out=tmp)
            wheel[..., i] = acc
        return wheel

    def forward(self, wheel_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body twist (vx_body m/s, vy_body m/s, omega rad/s) from wheel rad/s (rows, n).

        Least squares for n > 3 (exact when the wheel speeds are consistent).
        Raises ValueError if the last axis is not n_wheels long.
        """
        wheels = np.asarray(wheel_radps, dtype=np.float64)
        if wheels.shape[-1:] != (self.n_wheels,):
            raise ValueError(f"expected {self.n_wheels} wheel columns, got shape {wheels.shape}")
        out = []
        acc_shape = wheels.shape[:-1]
        for row in self.forward_matrix.tolist():  # elementwise, no BLAS product (see inverse)
            acc, tmp = np.zeros(acc_shape), np.empty(acc_shape)
            for i, k in enumerate(row):
                acc += np.multiply(wheels[..., i], k, out=tmp)
            out.append(acc)
        return out[0], out[1], out[2]

    def forward_one(self, wheel_radps: list[float]) -> tuple[float, float, float]:
        """:meth:`forward` of one set of wheel speeds (rad/s) in plain floats, for code that
        works a sample at a time (the feedback log); the same numbers as :meth:`forward`."""
        twist = [0.0, 0.0, 0.0]
        for j, row in enumerate(self._forward_rows):
            acc = 0.0
            for i, k in enumerate(row):
                acc += wheel_radps[i] * k
            twist[j] = acc
        return twist[0], twist[1], twist[2]


def body_from_world(theta_rad: np.ndarray, vx_mps: np.ndarray,
                    vy_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate world-frame velocities (m/s) into the body frame of posture theta (rad)."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    return c * vx_mps + s * vy_mps, -s * vx_mps + c * vy_mps


def world_from_body(theta_rad: np.ndarray, vx_body_mps: np.ndarray,
                    vy_body_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate body-frame velocities (m/s) into the world frame (inverse of body_from_world)."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    return c * vx_body_mps - s * vy_body_mps, s * vx_body_mps + c * vy_body_mps


def controller_radps(wheel_radps: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """Motor-side rad/s: wheel rad/s (rows, n) times ``gear_ratio`` and ``directions``."""
    signs = np.asarray(robot.directions, dtype=np.float64)
    wheels = np.asarray(wheel_radps, dtype=np.float64)
    factors = robot.gear_ratio * signs
    if wheels.ndim != 2 or wheels.shape[1] != factors.size:
        return wheels * factors
    out = np.empty_like(wheels)
    for i, factor in enumerate(factors.tolist()):  # a column at a time: 3x faster than broadcasting
        np.multiply(wheels[:, i], factor, out=out[:, i])
    return out


def wheel_radps_from_controller(motor_radps: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """Inverse of :func:`controller_radps`: motor rad/s (rows, n) back to rad/s at the wheel."""
    signs = np.asarray(robot.directions, dtype=np.float64)
    return np.asarray(motor_radps, dtype=np.float64) / (robot.gear_ratio * signs)
