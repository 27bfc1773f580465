"""Posture (paper Eq. 25-34) and the well-posed alternatives ``cycloidal``, ``quintic``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("scipy", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
from scipy.optimize import brentq  # noqa: E402

from streamer.errors import PlanningError
from streamer.planner import POSTURE_METHODS, plan_posture
from streamer.planner.posture import (MAX_CONDITION, paper_coefficients, paper_coefficients_closed_form,
                                      paper_denominator,
                                      paper_condition, paper_matrix)

angles = st.floats(-3.0, 3.0)
rates = st.floats(-2.0, 2.0)
# T of Eq. 33 away from its singular points pi, 3pi and ~11.53 s
regular_T = st.one_of(st.floats(0.3, 2.9), st.floats(3.4, 9.0))


@given(regular_T, angles, angles, rates, rates)
def test_eq34_closed_form_equals_the_eq33_solve(T, th_s, th_g, w_s, w_g):
    solved = paper_coefficients(T, th_s, th_g, w_s, w_g)
    closed = paper_coefficients_closed_form(T, th_s, th_g, w_s, w_g)
    scale = np.abs(solved).max() + 1.0
    np.testing.assert_allclose(closed, solved, rtol=0, atol=1e-9 * scale * paper_condition(T))


@pytest.mark.parametrize("T", [0.05, 0.1, 0.2])
def test_eq34_denominator_behaves_like_minus_t5_over_720_for_short_T(T):
    assert paper_denominator(T) == pytest.approx(-T**5 / 720, rel=0.01)


@pytest.mark.parametrize("T", [0.5, 1.0, 2.0, 5.0, 10.0])
def test_eq34_denominator_is_the_determinant_of_eq33(T):
    assert np.linalg.det(paper_matrix(T)) == pytest.approx(-T**4 / 6 * paper_denominator(T), rel=1e-9)


@pytest.mark.parametrize("bracket", [(11.0, 12.0), (18.0, 18.5), (24.5, 25.0)])
def test_eq34_denominator_vanishes_where_tan_half_T_is_6T_over_12_minus_T2(bracket):
    root = brentq(lambda T: math.tan(T / 2) - 6 * T / (12 - T * T), *bracket, xtol=1e-14)
    assert abs(paper_denominator(root)) < 1e-12 * root**2
    assert paper_condition(root) > MAX_CONDITION
    with pytest.raises(PlanningError, match="singular"):
        plan_posture("paper", root, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("k", [1, 3, 5])
def test_eq34_denominator_vanishes_at_odd_multiples_of_pi(k):
    assert abs(paper_denominator(k * math.pi)) < 1e-12 * k**2


@pytest.mark.parametrize("method", POSTURE_METHODS)
@given(T=regular_T, th_s=angles, th_g=angles, w_s=rates, w_g=rates)
def test_boundary_conditions_of_every_method(method, T, th_s, th_g, w_s, w_g):
    try:
        profile = plan_posture(method, T, th_s, th_g, w_s, w_g)
    except PlanningError:
        assume(method != "paper")  # only the paper's method may refuse (overshoot)
        raise
    ends = np.array([0.0, T])
    tol = 1e-7 if method == "paper" else 1e-10
    np.testing.assert_allclose(profile.theta_rad(ends), [th_s, th_g], atol=tol)
    np.testing.assert_allclose(profile.omega_radps(ends), [w_s, w_g], atol=tol)
    np.testing.assert_allclose(profile.alpha_radps2(ends), 0.0, atol=tol * (1 + 1 / T**2))


@pytest.mark.parametrize("method", POSTURE_METHODS)
def test_omega_and_alpha_are_derivatives_of_theta(method):
    profile = plan_posture(method, 1.9, 0.5, 1.0, 0.2, -0.1)
    t = np.linspace(0.05, 1.85, 40)
    h = 1e-5
    np.testing.assert_allclose((profile.theta_rad(t + h) - profile.theta_rad(t - h)) / (2 * h),
                               profile.omega_radps(t), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose((profile.omega_radps(t + h) - profile.omega_radps(t - h)) / (2 * h),
                               profile.alpha_radps2(t), rtol=1e-6, atol=1e-6)


def test_paper_cycloidal_reduces_to_the_papers_law():
    """Cycloidal is Eq. 25 with sin(t) -> sin(2 pi t / T); check alpha has exactly that form."""
    T = 1.7
    profile = plan_posture("cycloidal", T, 0.1, 0.9, 0.3, -0.2)
    t = np.linspace(0.0, T, 7)
    basis = np.stack([np.sin(2 * math.pi * t / T), t**2, t], axis=1)
    coef, *_ = np.linalg.lstsq(basis, profile.alpha_radps2(t), rcond=None)
    np.testing.assert_allclose(basis @ coef, profile.alpha_radps2(t), atol=1e-12)


# (T, theta_g) of pathological cases: singular T, near-singular with a 90 deg turn, short T
@pytest.mark.parametrize("T, th_g", [(math.pi, 0.0), (math.pi, math.pi / 2), (3.1, math.pi / 2),
                                     (3.0, math.pi / 2), (3 * math.pi, math.pi / 2), (11.53, math.pi / 2),
                                     (18.19, math.pi / 2), (0.05, math.pi / 2), (0.05, 0.0)])
def test_paper_refuses_singular_and_overshooting_segments(T, th_g):
    with pytest.raises(PlanningError) as info:
        plan_posture("paper", T, 0.0, th_g, 0.0, 0.0)
    message = str(info.value)
    assert f"T = {T:.6g} s" in message and "cycloidal" in message and "quintic" in message


@pytest.mark.parametrize("method", ["cycloidal", "quintic"])
@pytest.mark.parametrize("T", [math.pi, 3.1, 3 * math.pi, 11.53, 18.19, 0.05])
def test_alternatives_plan_every_T_without_overshoot(method, T):
    profile = plan_posture(method, T, 0.0, math.pi / 2, 0.0, 0.0)
    theta = profile.theta_rad(np.linspace(0.0, T, 2001))
    assert theta.min() >= -1e-12 and theta.max() <= math.pi / 2 + 1e-12
    assert np.all(np.diff(theta) >= -1e-12)  # rest-to-rest: monotone


def test_short_T_condition_grows_like_the_determinant_and_the_limit_sits_between():
    assert paper_condition(0.38) < MAX_CONDITION  # Table 2's shortest segment
    assert paper_condition(0.1) > MAX_CONDITION
    assert paper_condition(math.pi) > MAX_CONDITION


@pytest.mark.parametrize("method", ["cycloidal", "quintic"])
def test_alternatives_are_scale_invariant(method):
    k, T = 2.5, 1.3
    base = plan_posture(method, T, 0.2, 1.1, 0.4, -0.3)
    slow = plan_posture(method, k * T, 0.2, 1.1, 0.4 / k, -0.3 / k)
    t = np.linspace(0.0, T, 50)
    np.testing.assert_allclose(slow.theta_rad(k * t), base.theta_rad(t), atol=1e-12)
    np.testing.assert_allclose(slow.omega_radps(k * t), base.omega_radps(t) / k, atol=1e-12)


def test_unknown_method_and_bad_T_are_planning_errors():
    with pytest.raises(PlanningError, match="unknown posture method"):
        plan_posture("spline", 1.0, 0, 1, 0, 0)
    with pytest.raises(PlanningError, match="duration"):
        plan_posture("quintic", 0.0, 0, 1, 0, 0)


@pytest.mark.parametrize("T", [0.38, 1.0, 2.5, 3.5, 5.0, 8.0, 15.0])
def test_paper_keeps_faithful_segments_away_from_the_singular_T(T):
    """A 90 deg turn overshoots by at most ~0.13 rad at these T: planned, not refused."""
    profile = plan_posture("paper", T, 0.0, math.pi / 2, 0.0, 0.0)
    assert profile.method == "paper"
    assert profile.theta_rad(np.array(T)) == pytest.approx(math.pi / 2, abs=1e-9)


def test_every_posture_name_a_mission_accepts_has_a_law():
    from streamer.planner import posture
    assert tuple(posture._METHODS) == POSTURE_METHODS
