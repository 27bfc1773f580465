"""Inverse/forward kinematics: round trips and hand-worked cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamer.kinematics import (Kinematics, body_from_world, controller_radps,
                                 wheel_radps_from_controller, world_from_body)
from tests.tablemaker import integrate_pose, robot_from_lines

R_WHEEL = 0.05
R_BASE = 0.2
LX, LY = 0.25, 0.15

ROBOTS = {
    "omni3": 'kind = "omni3"\nbase_radius = 0.2',
    "omni4_x": 'kind = "omni4"\nbase_radius = 0.2',
    "omni4_plus": 'kind = "omni4"\nbase_radius = 0.2\nwheel_offset = 0',
    "omni5": 'kind = "omni"\nbase_radius = 0.2\nwheel_angles = [10, 80, 170, 200, 300]',
    "mecanum": 'kind = "mecanum"\nhalf_length = 0.25\nhalf_width = 0.15',
}


def robot_of(name: str, extra: str = ""):
    lines = f"{ROBOTS[name]}\nwheel_radius = {R_WHEEL}\nmax_wheel_speed = 60\nmax_wheel_accel = 400\n{extra}"
    return robot_from_lines(lines, source=f"{name}.toml")


@pytest.fixture(params=sorted(ROBOTS))
def kinematics(request: pytest.FixtureRequest) -> Kinematics:
    return Kinematics.from_robot(robot_of(request.param))


twists = st.tuples(*(st.floats(-10.0, 10.0, allow_nan=False) for _ in range(3)))


@pytest.mark.parametrize("name", sorted(ROBOTS))
@settings(max_examples=50, deadline=None)
@given(twist=twists)
def test_inverse_then_forward_returns_the_twist(name: str, twist: tuple[float, float, float]) -> None:
    kin = Kinematics.from_robot(robot_of(name))
    wheels = kin.inverse(*twist)
    assert wheels.shape == (kin.n_wheels,)
    np.testing.assert_allclose(kin.forward(wheels), twist, rtol=0, atol=1e-12)


def test_whole_table_in_one_operation(kinematics: Kinematics) -> None:
    rng = np.random.default_rng(1)
    vx, vy, omega = rng.uniform(-3, 3, (3, 5000))
    wheels = kinematics.inverse(vx, vy, omega)
    assert wheels.shape == (5000, kinematics.n_wheels)
    # row by row gives the same numbers as the whole-table product
    np.testing.assert_allclose(wheels[1234], kinematics.inverse(vx[1234], vy[1234], omega[1234]),
                               rtol=0, atol=1e-12)
    back = kinematics.forward(wheels)
    for got, want in zip(back, (vx, vy, omega)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


S = math.sqrt(3) / 2
H = math.sqrt(2) / 2
HAND = {
    # name: (pure x, pure y, pure rotation) wheel speeds times r, worked by hand
    "omni3": ([1, -0.5, -0.5], [0, S, -S], [-R_BASE] * 3),
    "omni4_x": ([H, H, -H, -H], [-H, H, H, -H], [-R_BASE] * 4),
    "omni4_plus": ([0, 1, 0, -1], [-1, 0, 1, 0], [-R_BASE] * 4),
    "mecanum": ([1, 1, 1, 1], [-1, 1, 1, -1], [-(LX + LY), LX + LY, -(LX + LY), LX + LY]),
}


@pytest.mark.parametrize("name", sorted(HAND))
@pytest.mark.parametrize("axis", [0, 1, 2], ids=["pure_x", "pure_y", "pure_rotation"])
def test_hand_worked_cases(name: str, axis: int) -> None:
    kin = Kinematics.from_robot(robot_of(name))
    twist = [0.0, 0.0, 0.0]
    twist[axis] = 1.5
    expected = 1.5 * np.array(HAND[name][axis]) / R_WHEEL
    np.testing.assert_allclose(kin.inverse(*twist), expected, rtol=0, atol=1e-12)


def rolling_speed_from_geometry(phi: float, twist: tuple[float, float, float],
                                theta0: float = 0.7, dt: float = 1e-5) -> float:
    """Speed (m/s) of the wheel at angle ``phi`` along its rolling direction, from geometry only.

    The hub sits at R (cos phi, sin phi) in the body; the base moves rigidly with the body
    twist for +-dt from heading ``theta0``; the hub's world velocity is the central difference
    of its world positions (exact to dt**2: the centre's own turning is second order), projected on the rolling direction (the tangent of the base
    circle, clockwise: (sin phi, -cos phi) in the body, as ros2's omni_wheel_drive_controller
    orients it) turned with the base.
    """
    vx_body, vy_body, omega = twist

    def turn(theta: float) -> np.ndarray:
        return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])

    hub = R_BASE * np.array([math.cos(phi), math.sin(phi)])
    centre_velocity = turn(theta0) @ np.array([vx_body, vy_body])  # the body's velocity, in the world

    def world(t: float) -> np.ndarray:  # the hub's world position (the centre's curvature cancels)
        return t * centre_velocity + turn(theta0 + omega * t) @ hub

    velocity = (world(dt) - world(-dt)) / (2 * dt)
    return float(velocity @ (turn(theta0) @ np.array([math.sin(phi), -math.cos(phi)])))


@settings(max_examples=40, deadline=None)
@given(twist=twists)
def test_omni_wheel_speeds_are_the_rolling_speed_of_each_hub(twist: tuple[float, float, float]) -> None:
    kin = Kinematics.from_robot(robot_of("omni5"))
    expected = [rolling_speed_from_geometry(phi, twist) / R_WHEEL
                for phi in np.radians([10, 80, 170, 200, 300])]
    np.testing.assert_allclose(kin.inverse(*twist), expected, rtol=1e-6, atol=1e-6)


def test_forward_is_least_squares_for_inconsistent_wheels() -> None:
    kin = Kinematics.from_robot(robot_of("mecanum"))
    wheels = np.array([[3.0, -1.0, 2.0, 5.0]])
    twist = np.column_stack(kin.forward(wheels))[0]
    best, *_ = np.linalg.lstsq(kin.inverse_matrix, wheels[0], rcond=None)
    np.testing.assert_allclose(twist, best, rtol=0, atol=1e-12)


def test_the_closed_form_forward_matrix_is_the_pseudo_inverse(kinematics: Kinematics) -> None:
    # oracle: LAPACK's SVD pseudo-inverse (the code under test uses neither LAPACK nor BLAS)
    pinv = np.linalg.pinv(kinematics.inverse_matrix)
    np.testing.assert_allclose(kinematics.forward_matrix, pinv, rtol=0,
                               atol=1e-12 * float(np.max(np.abs(pinv))))


@settings(max_examples=100, deadline=None)
@given(angles=st.lists(st.floats(0.0, 2 * math.pi), min_size=3, max_size=8),
       base=st.floats(0.05, 1.0), radius=st.floats(0.01, 0.2))
def test_the_forward_matrix_is_the_pseudo_inverse_of_any_good_layout(angles, base, radius) -> None:
    rows = np.column_stack([np.sin(angles), -np.cos(angles), np.full(len(angles), -base)]) / radius
    singular = np.linalg.svd(rows, compute_uv=False)
    if singular[-1] < 1e-3 * singular[0]:  # near-degenerate layouts: no well-defined comparison
        return
    kin = Kinematics.from_matrix("omni", rows)
    pinv = np.linalg.pinv(rows)
    np.testing.assert_allclose(kin.forward_matrix, pinv, rtol=0,
                               atol=1e-9 * float(np.max(np.abs(pinv))))


def test_forward_one_gives_the_same_bits_as_forward(kinematics: Kinematics) -> None:
    rng = np.random.default_rng(7)
    wheels = rng.uniform(-40, 40, (200, kinematics.n_wheels))
    batch = np.column_stack(kinematics.forward(wheels))
    one = np.array([kinematics.forward_one(row) for row in wheels.tolist()])
    assert batch.tobytes() == one.tobytes()


_FORWARD_DIGEST = """
import hashlib, numpy as np
from streamer.kinematics import Kinematics
kin = Kinematics.omni(tuple(np.radians([10.0, 80.0, 170.0, 200.0, 300.0])), 0.2, 0.05)
wheels = np.random.default_rng(3).uniform(-40, 40, (5000, 5))
print(hashlib.sha256(kin.forward_matrix.tobytes() + np.column_stack(kin.forward(wheels)).tobytes())
      .hexdigest())
"""


def test_forward_kinematics_is_byte_identical_with_and_without_the_openblas_variables() -> None:
    import subprocess
    import sys

    from tests.helpers import REPO, cli_env
    digests = []
    for blas in ({"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"}, {}):
        env = {k: v for k, v in cli_env().items() if not k.startswith("OPENBLAS_")}
        env.update(blas)
        digests.append(subprocess.run([sys.executable, "-c", _FORWARD_DIGEST], env=env, cwd=REPO,
                                      capture_output=True, text=True, timeout=120,
                                      check=True).stdout)
    assert digests[0] == digests[1] and len(digests[0]) == 65


def test_degenerate_layout_is_refused() -> None:
    with pytest.raises(ValueError, match="rank"):
        Kinematics.omni((0.0, 0.0, 0.0), R_BASE, R_WHEEL)


def test_forward_checks_the_wheel_count(kinematics: Kinematics) -> None:
    with pytest.raises(ValueError, match="wheel columns"):
        kinematics.forward(np.zeros((2, kinematics.n_wheels + 1)))


@given(theta=st.floats(-10, 10), other=st.floats(-10, 10), vx=st.floats(-5, 5), vy=st.floats(-5, 5))
def test_body_frame_rotation(theta: float, other: float, vx: float, vy: float) -> None:
    vxb, vyb = body_from_world(theta, vx, vy)
    # oracle: a world vector seen from a body turned by theta is the complex number times e^-i theta
    seen = complex(vx, vy) * complex(math.cos(-theta), math.sin(-theta))
    assert (vxb, vyb) == (pytest.approx(seen.real, abs=1e-12), pytest.approx(seen.imag, abs=1e-12))
    # turning by theta then by other is turning by theta + other
    np.testing.assert_allclose(body_from_world(other, *world_from_body(-theta, vx, vy)),
                               body_from_world(other + theta, vx, vy), rtol=0, atol=1e-11)
    np.testing.assert_allclose(world_from_body(theta, vxb, vyb), (vx, vy), rtol=0, atol=1e-12)


def test_directions_and_gear_apply_only_in_controller_units() -> None:
    robot = robot_of("omni3", "gear_ratio = 19.2\ndirections = [1, -1, 1]")
    kin = Kinematics.from_robot(robot)
    wheels = kin.inverse(1.0, 0.0, 0.0)
    np.testing.assert_allclose(wheels, np.array([1, -0.5, -0.5]) / R_WHEEL)  # kinematics untouched
    motor = controller_radps(wheels, robot)
    np.testing.assert_allclose(motor, wheels * 19.2 * np.array([1, -1, 1]))
    np.testing.assert_allclose(wheel_radps_from_controller(motor, robot), wheels)


def test_integrate_pose_closes_a_circle() -> None:
    kin = Kinematics.from_robot(robot_of("omni3"))
    period_s = 1e-3
    steps = round(2 * math.pi / period_s)
    # constant body twist: forward 1 m/s while turning 1 rad/s -> a unit circle
    wheels = np.tile(kin.inverse(1.0, 0.0, 1.0), (steps, 1)) * (2 * math.pi / (steps * period_s))
    poses = integrate_pose(kin, wheels, period_s, pose0=(0.5, -0.25, 0.0))
    assert poses.shape == (steps + 1, 3)
    np.testing.assert_allclose(poses[-1], (0.5, -0.25, 2 * math.pi), atol=1e-6)
    # a quarter of the way round it is at (1, 1) from the start, facing +y
    np.testing.assert_allclose(poses[steps // 4, :2], (1.5, 0.75), atol=1e-3)
