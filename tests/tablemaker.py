"""Synthetic setpoint tables for tests that do not need the planner."""

from __future__ import annotations

import numpy as np

from streamer.kinematics import Kinematics, body_from_world, world_from_body
from streamer.mission import RobotConfig, parse_mission
from streamer.table import SetpointTable

TWO_WAYPOINTS = """
[[waypoints]]
x = 0
y = 0
v = 0
heading = 0
[[waypoints]]
x = 1
y = 0
v = 1
heading = 0
"""
OMNI3_LINES = """kind = "omni3"
wheel_radius = 0.05
base_radius = 0.2
max_wheel_speed = 60
max_wheel_accel = 400"""
ROBOT_TOML = f"\n[robot]\n{OMNI3_LINES}\n{{extra}}\n{TWO_WAYPOINTS}"  # .format(extra=...)


def robot_from_lines(lines: str, source: str = "robot.toml") -> RobotConfig:
    """The RobotConfig the mission parser resolves from these [robot] lines."""
    return parse_mission(f"[robot]\n{lines}\n{TWO_WAYPOINTS}".encode(), source).robot


def robot(extra: str = "") -> RobotConfig:
    """An omni3 robot as the mission parser resolves it; ``extra`` adds [robot] lines."""
    return robot_from_lines(f"{OMNI3_LINES}\n{extra}")


def circle_table(rows: int = 201, rate_hz: float = 100.0, speed_mps: float = 0.5,
                 robot_config: RobotConfig | None = None, scale: float = 0.01) -> SetpointTable:
    """A table driving a circle of radius 1 m while turning: a smooth, non-trivial payload."""
    robot_config = robot_config or robot()
    t_s = np.arange(rows) / rate_hz
    angle = speed_mps * t_s
    x, y = np.cos(angle), np.sin(angle)
    vx, vy = -speed_mps * np.sin(angle), speed_mps * np.cos(angle)
    theta = 0.3 * angle
    omega = np.full(rows, 0.3 * speed_mps)
    vxb, vyb = body_from_world(theta, vx, vy)
    wheel = Kinematics.from_robot(robot_config).inverse(vxb, vyb, omega)
    return SetpointTable(rate_hz=rate_hz, robot=robot_config, mission_sha256="ab" * 32,
                         scale_radps_per_lsb=scale, t_s=t_s, x_m=x, y_m=y, theta_rad=theta,
                         vx_mps=vx, vy_mps=vy, omega_radps=omega, vx_body_mps=vxb,
                         vy_body_mps=vyb, wheel_radps=wheel,
                         segment=(t_s >= t_s[rows // 2]).astype(np.int32), source="circle.toml")


def integrate_pose(kinematics: Kinematics, wheel_radps: np.ndarray, period_s: float,
                   pose0: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Test oracle: dead-reckon a pose from wheel speeds held for ``period_s`` each (zero-order hold).

    ``wheel_radps`` is (rows, n); returns (rows + 1, 3) poses (x m, y m, theta rad),
    row 0 being ``pose0``.  Each step rotates the body twist by the posture at
    the middle of the step, which is exact for constant twist up to O(dt^2) per
    step in the heading.
    """
    vxb, vyb, omega = kinematics.forward(np.atleast_2d(wheel_radps))
    theta = pose0[2] + np.concatenate([[0.0], np.cumsum(omega * period_s)])
    theta_mid = 0.5 * (theta[:-1] + theta[1:])
    vx, vy = world_from_body(theta_mid, vxb, vyb)
    x = pose0[0] + np.concatenate([[0.0], np.cumsum(vx * period_s)])
    y = pose0[1] + np.concatenate([[0.0], np.cumsum(vy * period_s)])
    return np.column_stack([x, y, theta])

