"""The feedback report against synthetic feedback made in the test (tests/feedback_synth.py):
a first-order lag of the commanded speeds, a wheel 2 % too large, noise; the odometry against
an integration written with scipy and LAPACK."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from streamer.feedback import CommandedPlan, FeedbackSamples, analyse, track_wheel
from streamer.feedback.odometry import Odometry
from streamer.kinematics import Kinematics
from tests import feedback_synth as fs


@pytest.fixture(scope="module")
def table():
    return fs.table3()


@pytest.fixture(scope="module")
def plan(table):
    return CommandedPlan.from_table(table)


@pytest.fixture(scope="module")
def kin(table):
    return Kinematics.from_robot(table.robot)


def _report(plan, kin, tau_s, rate_hz, per_wheel, scales=None, noise=0.05, seed=1):
    fine_t, fine = fs.motor_response(plan, tau_s, scales)
    store = fs.sample(fine_t, fine, rate_hz, per_wheel=per_wheel, noise_radps=noise, seed=seed)
    return store, analyse(store, plan, kin, fs.ORIGIN_NS, "synthetic")


@pytest.mark.parametrize("rate_hz,per_wheel", [(1000.0, False), (100.0, True), (50.0, True)],
                         ids=["native-1kHz", "odrive-100Hz", "vesc-50Hz"])
def test_a_30_ms_first_order_lag_is_reported_as_30_ms_within_3_ms_on_every_wheel(
        plan, kin, rate_hz, per_wheel):
    _, report = _report(plan, kin, 0.030, rate_hz, per_wheel, scales={0: 1.02})
    for wheel in report.wheels:
        assert wheel.lag_s == pytest.approx(0.030, abs=0.003)
    gains = [w.gain for w in report.wheels]
    assert gains == pytest.approx([1.02, 1.0, 1.0], abs=0.005)


@pytest.mark.parametrize("tau_s", [0.005, 0.060])
def test_other_lags_are_reported_within_a_tenth(plan, kin, tau_s):
    _, report = _report(plan, kin, tau_s, 200.0, True)
    for wheel in report.wheels:
        assert wheel.lag_s == pytest.approx(tau_s, rel=0.1)


def _delayed_store(plan, delay_s, rate_hz=500.0, offset=(0.0, 0.0, 0.0)):
    """The held command itself, received ``delay_s`` late (a pure delay), plus offsets."""
    rng = np.random.default_rng(5)  # the controller's clock is not the host's: any phase
    t_s = np.arange(0.0, plan.end_s + 0.3, 1.0 / rate_hz) + rng.uniform(0.0, 1e-3, 1)
    t_s += rng.uniform(-0.25e-3, 0.25e-3, t_s.size)
    values = plan.held_wheel_radps(t_s - delay_s) + np.asarray(offset)
    store = FeedbackSamples(plan.n_wheels, t_s.size)
    for t, row in zip(t_s, values.tolist()):
        store.append(fs.ORIGIN_NS + int(round(t * 1e9)), 0, row)
    return store


@pytest.mark.parametrize("delay_s", [0.0, 0.0125, 0.037])
def test_a_pure_delay_is_found_below_one_row(plan, kin, delay_s):
    report = analyse(_delayed_store(plan, delay_s), plan, kin, fs.ORIGIN_NS, "delay")
    for wheel in report.wheels:
        assert wheel.lag_s == pytest.approx(delay_s, abs=0.3e-3)
        assert wheel.gain == pytest.approx(1.0, abs=1e-3)


def test_errors_are_measured_minus_the_command_in_force(plan, kin):
    report = analyse(_delayed_store(plan, 0.0, offset=(0.0, 0.3, -0.125)), plan, kin,
                     fs.ORIGIN_NS, "offset")
    assert [w.rms_radps for w in report.wheels] == pytest.approx([0.0, 0.3, 0.125], abs=1e-9)
    assert [w.max_radps for w in report.wheels] == pytest.approx([0.0, 0.3, 0.125], abs=1e-9)
    # samples from row 0 to the last row plus the longest lag looked for (0.5 s; these end 0.3 s after)
    assert report.wheels[0].samples == report.received  # all of them: 0.3 s after the end < 0.5 s


def test_a_wheel_never_commanded_has_no_lag_and_a_lag_past_the_search_is_not_invented():
    rows = 2000
    wheel = np.zeros((rows, 2))
    wheel[:, 0] = np.exp(-0.5 * ((np.arange(rows) * 1e-3 - 0.6) / 0.1) ** 2)  # one bump
    plan = CommandedPlan(1e-3, wheel, np.zeros(rows), np.zeros(rows), np.zeros(rows))
    t_s = np.arange(0.0, 2.5, 2e-3)
    measured = plan.held_wheel_radps(t_s - 0.8)  # 0.8 s late: past the 0.5 s searched
    idle = track_wheel(plan, 1, t_s, measured[:, 1])
    assert (idle.lag_s, idle.gain) == (None, None)
    late = track_wheel(plan, 0, t_s, measured[:, 0])
    assert late.lag_s is None
    found = track_wheel(plan, 0, t_s, measured[:, 0], max_lag_s=1.0)
    assert found.lag_s == pytest.approx(0.8, abs=1e-3)


@pytest.mark.parametrize("per_wheel", [False, True], ids=["all-wheels", "per-wheel"])
def test_the_odometry_is_the_integral_of_the_measured_speeds(plan, kin, per_wheel):
    store, report = _report(plan, kin, 0.030, 250.0, per_wheel, scales={0: 1.02})
    t_ns, radps = store.rows()
    t_s = (t_ns - fs.ORIGIN_NS) * 1e-9
    poses = fs.oracle_odometry(kin.inverse_matrix, plan.start_pose, t_s,
                                fs.interpolate_each_wheel(t_s, radps))
    assert report.odometry is not None
    assert report.odometry.final_pose == pytest.approx(tuple(poses[-1]), abs=1e-6)
    planned = plan.pose_at(t_s)
    distance_mm = 1e3 * np.hypot(*(poses[:, :2] - planned[:, :2]).T)
    assert report.odometry.max_error_mm == pytest.approx(float(distance_mm.max()), abs=1e-3)
    assert report.odometry.final_error_mm == pytest.approx(float(distance_mm[-1]), abs=1e-3)


def test_the_odometry_of_a_perfect_base_ends_where_the_plan_ends(plan, kin):
    # every row measured exactly as commanded, all wheels at once, just after it was sent
    report = analyse(_delayed_store(plan, 0.0, rate_hz=1000.0), plan, kin, fs.ORIGIN_NS, "ideal")
    assert report.odometry is not None
    assert report.odometry.final_error_mm < 1.0
    assert report.odometry.final_heading_error_deg < 0.01


@pytest.mark.parametrize("rate_hz,per_wheel,noise,within_mm", [(1000.0, False, 0.05, 5.0),
                                                                (100.0, True, 0.0, 1.0)],
                         ids=["native-1kHz-noisy", "odrive-100Hz"])
def test_a_wheel_2_percent_large_drifts_as_the_scale_implies(plan, kin, rate_hz, per_wheel, noise,
                                                             within_mm):
    _, lagged = _report(plan, kin, 0.030, rate_hz, per_wheel, scales={0: 1.02}, noise=noise)
    # the drift the scale alone implies: the commanded rows, wheel 0 x 1.02, integrated by scipy
    t_s = np.arange(plan.rows) * plan.period_s
    scaled = plan.wheel_radps * np.array([1.02, 1.0, 1.0])
    implied = fs.oracle_odometry(kin.inverse_matrix, plan.start_pose, t_s, scaled)[-1]
    assert lagged.odometry is not None
    end = np.array(lagged.odometry.final_pose)
    drift_mm = 1e3 * math.hypot(*(implied[:2] - np.array(plan.pose_at([plan.end_s])[0, :2])))
    assert drift_mm > 100.0  # the scale moves the end far off the plan ...
    assert lagged.odometry.final_error_mm == pytest.approx(drift_mm, rel=0.02)
    # ... to where the scale says (the lag itself moves the end by 0.25 mm; noise of 0.05 rad/s
    # per sample, integrated, a few mm)
    assert 1e3 * math.hypot(*(end[:2] - implied[:2])) < within_mm


def test_chunked_odometry_is_the_whole_one(plan, kin):
    store, _ = _report(plan, kin, 0.02, 200.0, True)
    t_ns, radps = store.rows()
    t_s = (t_ns - fs.ORIGIN_NS) * 1e-9
    whole = Odometry(kin, plan.start_pose).advance(t_s, radps, final=True)
    chunked = Odometry(kin, plan.start_pose)
    parts = [chunked.advance(t_s[a:a + 97], radps[a:a + 97]) for a in range(0, t_s.size, 97)]
    parts.append(chunked.advance(t_s[:0], radps[:0], final=True))
    for got, want in zip(map(np.concatenate, zip(*parts)), whole):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert len(parts[0][0]) < 97  # rows wait for a sample of every wheel after them


def test_the_report_lines_say_the_figures(plan, kin):
    _, report = _report(plan, kin, 0.030, 100.0, True, scales={0: 1.02})
    text = "\n".join(report.lines())
    lags = [float(v) for v in re.findall(r"lag (\d+\.\d) ms", text)]
    assert lags == pytest.approx([1e3 * w.lag_s for w in report.wheels], abs=0.05)
    assert f"{report.odometry.final_error_mm:.1f} mm" in text
    assert report.lines()[0].startswith("feedback       ")
    empty = analyse(FeedbackSamples(3, 4), plan, kin, fs.ORIGIN_NS, "odrive Get_Encoder_Estimates")
    assert empty.lines() == [empty.lines()[0]] and "none received" in empty.lines()[0]
