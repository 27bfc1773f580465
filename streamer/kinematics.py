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

import numpy as np

from .robots import RobotConfig, mecanum, omni, robot_kind



def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Linear map between the body twist (vx_body, vy_body, omega) and wheel rad/s.

    ``inverse_matrix`` is (n_wheels, 3) in (rad/s) per (m/s, m/s, rad/s);
    ``forward_matrix`` is its Moore-Penrose pseudo-inverse (3, n_wheels), the
    least-squares forward kinematics when there are more than three wheels.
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
        if np.linalg.matrix_rank(matrix) < 3:
            raise ValueError(f"{kind} wheel layout cannot produce every body twist (rank < 3)")
        return cls(kind, matrix, _readonly(np.linalg.pinv(matrix)))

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
        twist = wheels @ self.forward_matrix.T
        return twist[..., 0], twist[..., 1], twist[..., 2]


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
