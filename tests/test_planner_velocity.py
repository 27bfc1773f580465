"""Line velocity (paper Eq. 13-24): sinusoidal acceleration, zero at both ends."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from streamer.errors import PlanningError
from streamer.planner import plan_speed

lengths = st.floats(1e-3, 50.0)
speeds = st.floats(0.0, 5.0)


@given(lengths, speeds, speeds)
def test_boundary_conditions_and_eq21_to_23(length_m, v_s, v_g):
    if v_s + v_g < 1e-3:
        return
    law = plan_speed(length_m, v_s, v_g)
    T = law.duration_s
    assert T == pytest.approx(2 * length_m / (v_s + v_g), rel=1e-15)
    assert law.phi_radps == pytest.approx(math.pi / T)
    assert law.accel_amp_mps2 == pytest.approx(math.pi * (v_g**2 - v_s**2) / (4 * length_m), rel=1e-12, abs=1e-15)
    ends = np.array([0.0, T])
    np.testing.assert_allclose(law.distance_m(ends), [0.0, length_m], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(law.speed_mps(ends), [v_s, v_g], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(law.accel_mps2(ends), 0.0, atol=1e-14 * (1 + abs(law.accel_amp_mps2)))


@given(lengths, speeds, speeds)
def test_speed_stays_between_the_end_speeds_and_distance_grows(length_m, v_s, v_g):
    if v_s + v_g < 1e-3:
        return
    law = plan_speed(length_m, v_s, v_g)
    t = np.linspace(0.0, law.duration_s, 501)
    v = law.speed_mps(t)
    assert np.all(v >= min(v_s, v_g) - 1e-12) and np.all(v <= max(v_s, v_g) + 1e-12)
    assert np.all(np.diff(law.distance_m(t)) >= -1e-15)


def test_the_three_laws_are_derivatives_of_each_other():
    law = plan_speed(3.5, 2.0, 1.65)  # Table 3 segment 1 in SI
    t = np.linspace(0.01, law.duration_s - 0.01, 50)
    h = 1e-6
    np.testing.assert_allclose((law.distance_m(t + h) - law.distance_m(t - h)) / (2 * h), law.speed_mps(t), rtol=1e-8)
    np.testing.assert_allclose((law.speed_mps(t + h) - law.speed_mps(t - h)) / (2 * h), law.accel_mps2(t),
                               rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("length_m, v_s, v_g", [(0.0, 1.0, 1.0), (1.0, 0.0, 0.0), (1.0, -1.0, 2.0)])
def test_undefined_duration_is_a_planning_error(length_m, v_s, v_g):
    with pytest.raises(PlanningError, match="no speed law"):
        plan_speed(length_m, v_s, v_g)
