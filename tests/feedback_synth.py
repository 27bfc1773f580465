"""Synthetic feedback for the feedback tests, made here, not by the code under test.

The motor is a first-order lag of time constant tau applied to the held command (each row
holds from its send time for one period), integrated exactly on a sub-grid of the row
period by the recurrence y += (1 - exp(-h / tau)) (u - y); a wheel scale multiplies the
result (a wheel larger than the model); Gaussian noise is added at each sample.  Samples
are taken either for all wheels at once (native FEEDBACK) or one controller at a time at
staggered phases (ODrive, VESC, CANopen), and received a random fraction of a millisecond
later.
"""

from __future__ import annotations

import numpy as np

from streamer.feedback.plan import CommandedPlan
from streamer.feedback.samples import FeedbackSamples
from streamer.mission import load_mission
from streamer.tablebuild import build_table
from tests.helpers import EXAMPLES

ORIGIN_NS = 5_000_000_000_000  # the send time of row 0 on the samples' clock
SUBSTEPS = 10
TAIL_S = 0.6  # the motor keeps moving after the last row; samples go on this long


def table3():
    """The paper's case study table (omni3, 1 kHz)."""
    return build_table(load_mission(str(EXAMPLES / "table3.toml")))[0]


def motor_response(plan: CommandedPlan, tau_s: float,
                   scales: dict[int, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t_s (m,), wheel rad/s (m, n)) on a fine grid: the lagged, scaled motor."""
    period = plan.period_s
    extra = int(round(TAIL_S / period))
    command = np.vstack([plan.wheel_radps, np.repeat(plan.wheel_radps[-1:], extra, axis=0)])
    h = period / SUBSTEPS
    alpha = 1.0 if tau_s == 0 else -np.expm1(-h / tau_s)
    y = np.zeros(plan.n_wheels)
    out = np.empty((command.shape[0] * SUBSTEPS, plan.n_wheels))
    for k in range(command.shape[0]):
        for s in range(SUBSTEPS):
            y = y + alpha * (command[k] - y)
            out[k * SUBSTEPS + s] = y
    for wheel, scale in (scales or {}).items():
        out[:, wheel] *= scale
    return (np.arange(out.shape[0]) + 1) * h, out


def sample(fine_t_s: np.ndarray, fine_radps: np.ndarray, rate_hz: float, *, per_wheel: bool,
           noise_radps: float = 0.0, seed: int = 1) -> FeedbackSamples:
    """Feedback samples of the motor at ``rate_hz`` per wheel, in a store.

    ``per_wheel``: each wheel at its own phase (one frame per controller), else all at once.
    """
    rng = np.random.default_rng(seed)
    n = fine_radps.shape[1]
    end_s = fine_t_s[-1]
    events: list[tuple[float, int]] = []
    for wheel in range(n) if per_wheel else [-1]:
        phase = rng.uniform(0.0, 1.0 / rate_hz)
        events += [(t, wheel) for t in np.arange(phase, end_s, 1.0 / rate_hz)]
    events.sort()
    store = FeedbackSamples(n, len(events) + 1)
    for t_s, wheel in events:
        at = min(int(np.searchsorted(fine_t_s, t_s, side="right")) - 1, fine_t_s.size - 1)
        values = fine_radps[max(at, 0)] + rng.normal(0.0, noise_radps, n)
        receive_ns = ORIGIN_NS + int(round((t_s + rng.uniform(0.0, 3e-4)) * 1e9))
        if wheel < 0:
            store.append(receive_ns, 0, values.tolist())
        else:
            store.append(receive_ns, wheel, (float(values[wheel]),))
    return store


def interpolate_each_wheel(t_s: np.ndarray, radps: np.ndarray) -> np.ndarray:
    """Every wheel at every sample time, by scipy's linear interpolation between that wheel's own
    samples (NaN where a sample does not cover it): 0 before its first sample, its last after."""
    from scipy.interpolate import interp1d
    out = np.empty_like(radps)
    for wheel in range(radps.shape[1]):
        have = ~np.isnan(radps[:, wheel])
        xs, ys = t_s[have], radps[have, wheel]
        if xs.size == 1:
            out[:, wheel] = np.where(t_s < xs[0], 0.0, ys[0])
            continue
        f = interp1d(xs, ys, kind="linear", bounds_error=False, fill_value=(0.0, ys[-1]),
                     assume_sorted=True)
        out[:, wheel] = f(t_s)
    return out


def oracle_odometry(inverse_matrix: np.ndarray, start_pose, t_s: np.ndarray,
                    held: np.ndarray) -> np.ndarray:
    """The pose at every sample: LAPACK's pseudo-inverse for the twist, scipy's cumulative
    trapezoid for the heading and for the world-frame velocity."""
    from scipy.integrate import cumulative_trapezoid
    twist = held.dot(np.linalg.pinv(inverse_matrix).T)
    theta = start_pose[2] + cumulative_trapezoid(twist[:, 2], t_s, initial=0.0)
    c, s = np.cos(theta), np.sin(theta)
    vx = c * twist[:, 0] - s * twist[:, 1]
    vy = s * twist[:, 0] + c * twist[:, 1]
    return np.column_stack([start_pose[0] + cumulative_trapezoid(vx, t_s, initial=0.0),
                            start_pose[1] + cumulative_trapezoid(vy, t_s, initial=0.0), theta])
