"""Safe stop: the wheel-speed ramp to zero and the signals that ask for it.

Every exit path of the loop ends here: the wheel speeds of
the last row sent are ramped linearly to zero so that no wheel changes by more
than ``max_wheel_accel / rate`` per tick (all wheels take the duration of the
slowest one, so the base decelerates along its current twist), then the
protocol's STOP frames go out.  ``stop_signals`` turns SIGINT, SIGTERM, SIGHUP
(a dropped SSH session) and SIGQUIT into a request the loop polls (at least every
5 ms, whatever the rate), instead of an exception thrown into the middle of a
send.  The exit code after such a stop is 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import enum
import math
import signal
import threading
from typing import Callable, Iterator

import numpy as np


class StopCause(enum.IntEnum):
    """Why the stream stopped; the values are the native protocol's STOP reasons (PROTOCOL.md)."""

    END_OF_TABLE = 0
    OPERATOR_ABORT = 1
    FAULT = 2
    EMERGENCY = 3


def ramp_steps(wheel_radps: np.ndarray, max_wheel_accel_radps2: float, rate_hz: float) -> int:
    """Number of ramp ticks needed to bring ``wheel_radps`` (n,) to zero; at least 1.

    The last ramp tick is exactly zero, so even a base at rest sends one
    STOP-flagged tick before the STOP frames.  Raises ``ValueError`` for a
    non-positive acceleration or rate.
    """
    if not (max_wheel_accel_radps2 > 0 and rate_hz > 0):
        raise ValueError("max_wheel_accel_radps2 and rate_hz must be > 0")
    step_radps = max_wheel_accel_radps2 / rate_hz
    peak_radps = float(np.max(np.abs(wheel_radps))) if np.size(wheel_radps) else 0.0
    # the 1e-9 keeps an exact multiple from gaining a tick through rounding noise
    return max(1, math.ceil(peak_radps / step_radps - 1e-9))


def ramp_to_zero(wheel_radps: np.ndarray, max_wheel_accel_radps2: float,
                 rate_hz: float) -> np.ndarray:
    """Linear ramp from ``wheel_radps`` (n,) to zero, excluding the start row.

    Returns (steps, n) float64 rad/s at the wheel; row i is
    ``wheel_radps * (1 - (i + 1) / steps)``, so the last row is zero and each
    wheel's step per tick is at most ``max_wheel_accel_radps2 / rate_hz``.
    """
    start_radps = np.asarray(wheel_radps, dtype=np.float64).reshape(-1)
    steps = ramp_steps(start_radps, max_wheel_accel_radps2, rate_hz)
    fraction = 1.0 - np.arange(1, steps + 1, dtype=np.float64) / steps
    return fraction[:, None] * start_radps[None, :]


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def signal_exit_code(signum: int) -> int:
    """The exit code after a safe stop asked for by signal ``signum``: 128 + its number."""
    return 128 + int(signum)


@contextlib.contextmanager
def stop_signals(request_stop: Callable[[StopCause], None]) -> Iterator[list[int]]:
    """While active, the signals of ``STOP_SIGNALS`` call ``request_stop(OPERATOR_ABORT)``.

    Yields a list that receives the numbers of the signals caught (so the caller
    can pick the exit code).  Outside the main thread it installs nothing.
    The previous handlers are restored on exit.
    """
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def handler(signum: int, _frame: object) -> None:
        caught.append(signum)
        request_stop(StopCause.OPERATOR_ABORT)

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield caught
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
