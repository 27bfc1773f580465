"""The measured wheel speeds of one stream, as they arrive: a preallocated store.

One thread writes (the reader of the link, never the real-time loop): each sample is
the host receive time in ns, the first wheel it covers and the measured rad/s at the
wheel of that wheel and the next ones (one wheel for ODrive, VESC and CANopen, whose
controllers report an axis each; all wheels, or a bank of four on CAN, for the native
FEEDBACK).  The wheels a sample does not cover stay NaN in its row.

Other threads read while it fills (the ``--feedback-log`` writer) and after it (the
report): the writer stores a row, then publishes it by advancing ``count``; a reader
reads ``count`` once and then only rows below it, which are final.  Under the GIL that
order is seen by every thread, so no lock is taken per sample.  The arrays are
allocated (and touched) before the stream; a store that fills up counts what it had to
drop instead of growing.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

MIN_CAPACITY = 1024
CAPACITY_MARGIN = 1.5  # room for start ticks, the ramp, a faster feedback rate than stated


def capacity_for(duration_s: float, samples_per_s: float) -> int:
    """Rows to preallocate for ``duration_s`` of samples at ``samples_per_s`` (all wheels
    together), with a margin; never fewer than ``MIN_CAPACITY``."""
    wanted = CAPACITY_MARGIN * max(duration_s, 0.0) * max(samples_per_s, 0.0)
    return max(MIN_CAPACITY, int(math.ceil(wanted)))


class FeedbackSamples:
    """(receive time ns, first wheel, measured rad/s at the wheel) rows, single writer.

    ``capacity`` rows of ``n_wheels`` columns are allocated at construction.
    Raises ValueError for a wheel count or capacity < 1.
    """

    def __init__(self, n_wheels: int, capacity: int) -> None:
        if n_wheels < 1 or capacity < 1:
            raise ValueError(f"need n_wheels >= 1 and capacity >= 1, not {n_wheels}, {capacity}")
        self.n_wheels = n_wheels
        self.capacity = capacity
        self._t_ns = np.zeros(capacity, dtype=np.int64)
        self._radps = np.full((capacity, n_wheels), np.nan)
        self._count = 0
        self.dropped = 0      # samples that found the store full
        self.out_of_range = 0  # samples naming a wheel the robot does not have

    @property
    def count(self) -> int:
        """Rows written so far (rows below it are final)."""
        return self._count

    def append(self, t_ns: int, first_wheel: int, radps: Sequence[float]) -> bool:
        """Store one sample (writer thread only); False if it was dropped.

        Values past the last wheel are ignored (a native CAN bank has four slots
        whatever the robot); a ``first_wheel`` outside the robot drops the sample.
        """
        k = self._count
        if k >= self.capacity:
            self.dropped += 1
            return False
        if not 0 <= first_wheel < self.n_wheels:
            self.out_of_range += 1
            return False
        stop = min(self.n_wheels, first_wheel + len(radps))
        row = self._radps[k]
        for wheel in range(first_wheel, stop):
            row[wheel] = radps[wheel - first_wheel]
        self._t_ns[k] = t_ns
        self._count = k + 1  # publish: the row is complete
        return True

    def rows(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Copies of rows ``start .. stop`` (default: all written): (t_ns (k,), rad/s (k, n))."""
        end = self._count if stop is None else min(stop, self._count)
        start = min(max(start, 0), end)
        return self._t_ns[start:end].copy(), self._radps[start:end].copy()

    def wheel_series(self, wheel: int) -> tuple[np.ndarray, np.ndarray]:
        """The samples of one wheel: (t_ns (k,), rad/s (k,)), in arrival order."""
        t_ns, radps = self.rows()
        have = ~np.isnan(radps[:, wheel])
        return t_ns[have], radps[have, wheel]
