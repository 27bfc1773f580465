"""Commanded against measured, per wheel: the error, the lag and the gain.

The error is taken at the samples' own times: each measured value against the command in
force when it was received (the held row, ``CommandedPlan.held_wheel_radps``).  The
command is known at every instant (it is the table), the measurement only at its
samples, so comparing there invents nothing; interpolating sparse feedback (50 Hz from a
VESC) onto the 1 kHz table grid would.  The error includes the controller's lag: it is
what the wheel did against what it was told at that moment.

The lag is the delay ``L`` that best explains the measurement as a scaled, delayed copy
of the command: ``m(t_j) ~ g c(t_j - L)``, least squares, i.e. the peak over ``L`` of
the cross-correlation ``sum_j m_j c(t_j - L)`` normalised by ``|c(. - L)|`` (so the
peak does not move with the gain).  ``c`` is the held command; between rows it is
evaluated as the line through the rows, half a row later (a held staircase lags the
line through its steps by half a period), which makes the correlation smooth in ``L``.
It is computed for every whole table period in ``[min_lag_s, max_lag_s]``; the peak is
refined below one period by the parabola through it and its two neighbours.  The gain
``g`` at that lag is the wheel's scale: 1.02 for a wheel 2 % larger than the model (or
slipping the other way).

A first-order lag of time constant tau (the usual model of a velocity loop) delays a
smooth signal by close to tau: its transfer 1 / (1 + s tau) = exp(-s tau) (1 + O((s tau)^2)),
so a command that changes slowly against 1 / tau comes out delayed by tau, to first
order; streamer/FEEDBACK.md gives the figures measured on the case study's table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plan import CommandedPlan

DEFAULT_MAX_LAG_S = 0.5
DEFAULT_MIN_LAG_S = -0.05  # a negative lag is a clock or a wiring fault: let it show
MIN_LAG_SAMPLES = 16
LAG_BLOCK_VALUES = 1 << 20  # shifted command values held at once (8 MiB)


@dataclass(frozen=True)
class WheelTracking:
    """One wheel: samples compared, RMS and max |measured - commanded| in rad/s at the
    wheel, and the lag (s) and gain of the best fit (None when they cannot be estimated:
    too few samples, a wheel that was never commanded, or a peak at the search limit)."""

    samples: int
    rms_radps: float
    max_radps: float
    lag_s: float | None
    gain: float | None


def in_window(plan: CommandedPlan, t_s: np.ndarray, max_lag_s: float) -> np.ndarray:
    """Samples received from row 0 until the last row plus the longest lag looked for."""
    return (t_s >= 0.0) & (t_s <= plan.end_s + max_lag_s)


def wheel_error(plan: CommandedPlan, wheel: int, t_s: np.ndarray,
                radps: np.ndarray) -> tuple[float, float]:
    """RMS and max |measured - commanded| (rad/s) of one wheel's samples (0, 0 for none)."""
    if t_s.size == 0:
        return 0.0, 0.0
    error = radps - plan.held_wheel_radps(t_s)[:, wheel]
    return float(np.sqrt(np.mean(error * error))), float(np.max(np.abs(error)))


def _shifted(plan: CommandedPlan, wheel: int, t_s: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """c(t_j - lag_k - period / 2) for every lag (whole periods) and sample: (lags, k)."""
    period = plan.period_s
    command = plan.wheel_radps[:, wheel]
    lead = int(max(lags.max(), 0)) + 2  # zeros before row 0 (the start ticks command 0)
    tail = int(max(-lags.min(), 0)) + 2
    padded = np.concatenate([np.zeros(lead), command, np.full(tail, command[-1])])
    u = (t_s - 0.5 * period) / period
    base = np.floor(u)
    frac = u - base
    index = np.clip(base.astype(np.int64)[None, :] - lags[:, None] + lead, 0, padded.size - 2)
    return padded[index] * (1.0 - frac) + padded[index + 1] * frac


def _parabola_peak(score: np.ndarray, k: int) -> float:
    """Offset (-0.5 .. 0.5) of the vertex of the parabola through score[k - 1 .. k + 1]."""
    left, mid, right = score[k - 1], score[k], score[k + 1]
    curvature = left - 2.0 * mid + right
    if not (np.isfinite(curvature) and np.isfinite(left - right)) or curvature >= 0.0:
        return 0.0  # no vertex: a flat or an unbounded score (a wheel that never moved)
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))


def _scores(plan: CommandedPlan, wheel: int, t_s: np.ndarray, radps: np.ndarray,
            lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m . c_L, |c_L|^2) for every lag, a block of lags at a time (bounded memory)."""
    cross, energy = np.empty(lags.size), np.empty(lags.size)
    block = max(1, LAG_BLOCK_VALUES // max(t_s.size, 1))
    for start in range(0, lags.size, block):
        shifted = _shifted(plan, wheel, t_s, lags[start:start + block])
        cross[start:start + block] = (shifted * radps).sum(axis=1)
        energy[start:start + block] = (shifted * shifted).sum(axis=1)
    return cross, energy


def estimate_lag(plan: CommandedPlan, wheel: int, t_s: np.ndarray, radps: np.ndarray, *,
                 max_lag_s: float = DEFAULT_MAX_LAG_S,
                 min_lag_s: float = DEFAULT_MIN_LAG_S) -> tuple[float | None, float | None]:
    """(lag s, gain) of one wheel's samples (times ``t_s`` after row 0), or (None, None)."""
    if t_s.size < MIN_LAG_SAMPLES:
        return None, None
    period = plan.period_s
    lags = np.arange(math.floor(min_lag_s / period), math.ceil(max_lag_s / period) + 1)
    cross, energy = _scores(plan, wheel, t_s, radps, lags)
    if not energy.max() > 0.0:
        return None, None
    score = np.full(lags.size, -np.inf)
    np.divide(cross, np.sqrt(energy), out=score, where=energy > 0.0)
    k = int(np.argmax(score))
    if k == 0 or k == lags.size - 1:
        return None, None  # the best fit is at the edge of the search: no peak found
    lag_s = (float(lags[k]) + _parabola_peak(score, k)) * period
    return lag_s, float(cross[k] / energy[k])


def track_wheel(plan: CommandedPlan, wheel: int, t_s: np.ndarray, radps: np.ndarray, *,
                max_lag_s: float = DEFAULT_MAX_LAG_S,
                min_lag_s: float = DEFAULT_MIN_LAG_S) -> WheelTracking:
    """Error, lag and gain of one wheel's samples (``t_s`` after row 0; all of them are
    given, the ones outside row 0 .. last row + ``max_lag_s`` are left out here)."""
    keep = in_window(plan, t_s, max_lag_s)
    t, m = t_s[keep], radps[keep]
    rms, peak = wheel_error(plan, wheel, t, m)
    lag_s, gain = estimate_lag(plan, wheel, t, m, max_lag_s=max_lag_s, min_lag_s=min_lag_s)
    return WheelTracking(int(t.size), rms, peak, lag_s, gain)
