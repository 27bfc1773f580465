"""Bezier path (paper Eq. 3-12): control points, arc length by quadrature and its inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("scipy", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
from scipy.integrate import quad  # noqa: E402
from scipy.optimize import brentq

from streamer.mission import load_mission
from streamer.planner import ArcLengthPath, CubicBezier, control_points
from tests.helpers import EXAMPLES


def exact_length_m(curve: CubicBezier, u_end: float = 1.0) -> float:
    """Arc length by scipy's adaptive quadrature, split at the speed minima (cusps)."""
    def speed(u: float) -> float:
        return float(curve.speed_m(np.array(u)))
    points = [p for p in curve.speed_minima_u() if p < u_end] or None
    return quad(speed, 0.0, u_end, epsabs=1e-14, epsrel=1e-13, limit=400, points=points)[0]


def exact_point_at_s(curve: CubicBezier, s_m: float, length_m: float) -> np.ndarray:
    if s_m <= 0.0:
        return curve.point_m(0.0)
    if s_m >= length_m:
        return curve.point_m(1.0)
    u = brentq(lambda x: exact_length_m(curve, x) - s_m, 0.0, 1.0, xtol=1e-15, rtol=1e-15)
    return curve.point_m(u)


def polyline_length_m(points: np.ndarray, n: int = 1_000_000) -> float:
    """The paper's own method (Section 4) with n = 10^6, written independently of the code."""
    u = np.linspace(0.0, 1.0, n + 1)[:, None]
    p = ((1 - u) ** 3 * points[0] + 3 * (1 - u) ** 2 * u * points[1]
         + 3 * (1 - u) * u**2 * points[2] + u**3 * points[3])
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


CUSP = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 1.0], [1.0, 0.0]])  # P'(1/2) = 0 exactly
NEAR_CUSP = CUSP + np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1e-6], [0.0, 0.0]])
FIG2 = control_points((0.02, 0.04), (0.04, 0.06), math.radians(60), math.radians(120), 0.25, 0.25)


def test_fig2_intermediate_points_follow_eq7_to_9():
    lam_cm = 0.25 * math.sqrt(8.0)  # D x distance between (2,4) and (4,6) cm
    expected_cm = [(2, 4), (2 + lam_cm * math.cos(math.radians(60)), 4 + lam_cm * math.sin(math.radians(60))),
                   (4 - lam_cm * math.cos(math.radians(120)), 6 - lam_cm * math.sin(math.radians(120))), (4, 6)]
    mission = load_mission(EXAMPLES / "fig2.toml")
    a, b = mission.waypoints
    cps = control_points((a.x_m, a.y_m), (b.x_m, b.y_m), a.heading_rad, b.heading_rad, *mission.segment_d(0))
    np.testing.assert_allclose(cps * 100.0, expected_cm, rtol=0, atol=1e-12)


@pytest.mark.parametrize("points", [FIG2, NEAR_CUSP, CUSP, np.array([[0, 0], [1, 0], [2, 0], [3, 0.0]])],
                         ids=["fig2", "near-cusp", "cusp", "straight"])
def test_arc_length_matches_adaptive_quadrature(points):
    curve = CubicBezier(points)
    length = ArcLengthPath.build(curve).length_m
    assert length == pytest.approx(exact_length_m(curve), rel=1e-11)


def test_arc_length_matches_the_papers_polyline_at_a_million_points():
    path = ArcLengthPath.build(CubicBezier(FIG2))
    # the polyline under-estimates by O(1/n^2): ~1e-13 relative at n = 10^6
    assert path.length_m == pytest.approx(polyline_length_m(FIG2), rel=1e-9)


@pytest.mark.parametrize("points", [FIG2 * 100.0, NEAR_CUSP, CUSP], ids=["fig2-in-m", "near-cusp", "cusp"])
def test_position_at_arc_length_is_within_a_micrometre(points):
    curve = CubicBezier(points)
    path = ArcLengthPath.build(curve)
    s = np.linspace(0.0, path.length_m, 41)
    s[20] = 0.5 * path.length_m  # the (near-)cusp sits at half the length by symmetry
    got = curve.point_m(path.u_at(s))
    want = np.array([exact_point_at_s(curve, si, path.length_m) for si in s])
    assert np.max(np.linalg.norm(got - want, axis=1)) < 1e-6


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=8, max_size=8),
       st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_inverse_round_trips_the_arc_length(coords, fractions):
    points = np.array(coords).reshape(4, 2)
    path = ArcLengthPath.build(CubicBezier(points))
    if path.length_m < 1e-6:
        return
    s = np.array(fractions) * path.length_m
    np.testing.assert_allclose(path.arc_length_m(path.u_at(s)), s, rtol=0, atol=1e-10 * path.length_m + 1e-15)


def test_inverse_clips_outside_the_curve():
    path = ArcLengthPath.build(CubicBezier(FIG2))
    np.testing.assert_array_equal(path.u_at(np.array([-1.0, 0.0, path.length_m, 2.0])), [0, 0, 1, 1])


@pytest.mark.parametrize("heading_deg", [0.0, 45.0, 135.0, 180.0, -143.2394, -30.0])
def test_heading_keeps_the_quadrant(heading_deg):
    a = math.radians(heading_deg)
    points = control_points((0.0, 0.0), (math.cos(a), math.sin(a)), a, a, 0.3, 0.3)
    heading = CubicBezier(points).heading_rad(np.linspace(0.0, 1.0, 5))
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - a))), 0.0, atol=1e-12)


def test_curvature_radius_is_infinite_on_a_straight_even_with_rounded_headings():
    # Table 3 segment 4: (1000, 425) -> (900, 425) cm at heading 180 deg, where sin(pi) != 0
    points = control_points((10.0, 4.25), (9.0, 4.25), math.pi, math.pi, 1 / 3, 1 / 3)
    with np.errstate(all="raise"):
        radius = CubicBezier(points).curvature_radius_m(np.linspace(0.0, 1.0, 11))
    assert np.all(np.isposinf(radius))


@pytest.mark.parametrize("turn, sign", [(90.0, 1.0), (-90.0, -1.0)])
def test_curvature_radius_sign_and_eq12(turn, sign):
    points = control_points((0.0, 0.0), (1.0, sign * 1.0), 0.0, math.radians(turn), 0.5, 0.5)
    curve = CubicBezier(points)
    u = np.linspace(0.0, 1.0, 9)
    radius = curve.curvature_radius_m(u)
    assert np.all(np.sign(radius) == sign)
    # Eq. 12 by central differences of the position
    h = 1e-5
    uu = np.clip(u, h, 1 - h)
    p0, p1, p2 = curve.point_m(uu - h), curve.point_m(uu), curve.point_m(uu + h)
    d, dd = (p2 - p0) / (2 * h), (p2 - 2 * p1 + p0) / h**2
    eq12 = 1.0 / ((dd[:, 1] * d[:, 0] - d[:, 1] * dd[:, 0]) * (d[:, 0] ** 2 + d[:, 1] ** 2) ** -1.5)
    np.testing.assert_allclose(curve.curvature_radius_m(uu), eq12, rtol=1e-5)


def test_exact_cusp_has_zero_radius_and_no_warning():
    with np.errstate(all="raise"):
        assert CubicBezier(CUSP).curvature_radius_m(np.array([0.5]))[0] == 0.0


@pytest.mark.parametrize("name", ["table2", "table3"])
def test_control_points_are_g1_at_every_joint(name):
    mission = load_mission(EXAMPLES / f"{name}.toml")
    wps = mission.waypoints
    for i, (a, b) in enumerate(zip(wps, wps[1:])):
        cps = control_points((a.x_m, a.y_m), (b.x_m, b.y_m), a.heading_rad, b.heading_rad, *mission.segment_d(i))
        curve = CubicBezier(cps)
        for u, wp in ((0.0, a), (1.0, b)):
            np.testing.assert_allclose(curve.point_m(u), (wp.x_m, wp.y_m), atol=1e-15)
            d = curve.d1_m(u)
            assert math.atan2(math.sin(math.atan2(d[1], d[0]) - wp.heading_rad),
                              math.cos(math.atan2(d[1], d[0]) - wp.heading_rad)) == pytest.approx(0, abs=1e-12)


@pytest.mark.parametrize("points, needs_newton", [(FIG2, False), (NEAR_CUSP, None), (CUSP, True)],
                         ids=["fig2", "near-cusp", "cusp"])
def test_fitted_inverse_agrees_with_newton_and_falls_back_only_at_a_cusp(points, needs_newton):
    curve = CubicBezier(points)
    fitted, newton = ArcLengthPath.build(curve), ArcLengthPath.build(curve, inverse=False)
    assert fitted.inverse is not None and newton.inverse is None
    if needs_newton is not None:
        assert bool(fitted.inverse.fallback.any()) is needs_newton
    # densely around the middle, where a (near-)cusp puts the square-root branch of u(s)
    s = np.concatenate([np.linspace(0.0, 1.0, 201), 0.5 + np.linspace(-1e-3, 1e-3, 201)])
    s *= fitted.length_m
    u_fit, u_newton = fitted.u_at(s), newton.u_at(s)
    gap_m = np.linalg.norm(curve.point_m(u_fit) - curve.point_m(u_newton), axis=1)
    assert gap_m.max() < 1e-9 * max(fitted.length_m, 1.0)
    np.testing.assert_allclose(fitted.arc_length_m(u_fit), s, rtol=0, atol=1e-12 * fitted.length_m)
