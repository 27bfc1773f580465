"""What a host stall costs where nothing buffers: rows lost and the wheel-speed error held.

In live mode (and always with ODrive, VESC and CANopen controllers, which have
no ring of rows) the motors hold the last setpoint while the host stalls, until
the controller's own timeout.  The worst case over a table is the largest change
of a commanded wheel speed within the stall: that is how far the held setpoint
is from the one the plan wanted when the stall ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tableview import StreamTable

DEFAULT_STALL_S = 0.05


@dataclass(frozen=True)
class StallCost:
    """The cost of one host stall of ``stall_s`` at the table's worst moment."""

    stall_s: float
    rows_lost: int
    wheel_error_radps: float
    at_row: int
    peak_wheel_radps: float
    at_peak_radps: float = 0.0  # the same stall starting at the peak-speed row

    def line(self, protocol: str, buffered_alternative: bool) -> str:
        where = (f"{protocol}: the controller has no ring of rows, the host cannot buffer"
                 if not buffered_alternative else "live mode: nothing is buffered")
        return (f"stall cost     {where}; a {self.stall_s * 1000:g} ms host stall loses "
                f"{self.rows_lost} rows and holds a wheel up to {self.wheel_error_radps:.2f} rad/s "
                f"off the plan (worst at row {self.at_row}; {self.at_peak_radps:.2f} rad/s at the "
                f"peak wheel speed {self.peak_wheel_radps:.2f} rad/s)")


def stall_cost(table: StreamTable, stall_s: float = DEFAULT_STALL_S) -> StallCost:
    """The worst wheel-speed error of a ``stall_s`` stall over ``table`` (setpoint held)."""
    wheel = np.asarray(table.wheel_radps, dtype=np.float64)
    rows = max(1, int(round(stall_s * table.rate_hz)))
    peak = float(np.abs(wheel).max()) if wheel.size else 0.0
    if wheel.shape[0] <= rows:
        return StallCost(stall_s, rows, peak, 0, peak)
    change = np.abs(wheel[rows:] - wheel[:-rows]).max(axis=1)
    at = int(np.argmax(change))
    peak_row = min(int(np.argmax(np.abs(wheel).max(axis=1))), len(change) - 1)
    return StallCost(stall_s, rows, float(change[at]), at, peak, float(change[peak_row]))
