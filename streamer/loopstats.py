"""Stream statistics for people: lateness percentiles, skips, load, CPU.

Computed once, after the stream, from the loop's preallocated records (the loop
itself only stores one integer per tick).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .loop import StreamResult


@dataclass(frozen=True)
class StreamStats:
    """Summary of one stream; times in µs, load as a fraction of the link."""

    rate_hz: float
    rows: int
    rows_sent: int
    skipped_rows: int
    max_skip_run: int
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    frames_sent: int
    ramp_ticks: int
    stop_ticks: int
    elapsed_s: float
    cpu_s: float
    bus_load: float | None

    @property
    def cpu_share(self) -> float:
        """Process CPU time over wall time (1.0 = one core busy)."""
        return self.cpu_s / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def lines(self) -> list[str]:
        """The end-of-stream report, one fact per line."""
        load = "n/a (bit rate unknown)" if self.bus_load is None else f"{self.bus_load * 100:.1f} %"
        return [
            f"rows sent      {self.rows_sent} / {self.rows} at {self.rate_hz:g} Hz "
            f"({self.skipped_rows} skipped, longest run {self.max_skip_run})",
            f"lateness       p50 {self.lateness_p50_us:.2f} us, p99 {self.lateness_p99_us:.2f} us, "
            f"max {self.lateness_max_us:.2f} us (wake-up after the deadline)",
            f"frames sent    {self.frames_sent} (safe stop: {self.ramp_ticks} ramp ticks, "
            f"{self.stop_ticks} STOP ticks)",
            f"bus load       {load}",
            f"cpu            {self.cpu_s:.2f} s over {self.elapsed_s:.2f} s "
            f"({self.cpu_share * 100:.0f} % of one core)",
        ]


def percentiles_us(lateness_ns: np.ndarray) -> tuple[float, float, float]:
    """(p50, p99, max) of a lateness array in ns, as µs; zeros when empty."""
    if lateness_ns.size == 0:
        return 0.0, 0.0, 0.0
    p50, p99 = np.percentile(lateness_ns, [50, 99])
    return float(p50) / 1e3, float(p99) / 1e3, float(lateness_ns.max()) / 1e3


def summarize(result: StreamResult, bus_load: float | None) -> StreamStats:
    """Turn a :class:`StreamResult` into a :class:`StreamStats`."""
    p50, p99, peak = percentiles_us(result.table.sent_lateness_ns())
    return StreamStats(
        rate_hz=result.rate_hz, rows=result.rows, rows_sent=result.table.count,
        skipped_rows=result.table.skipped, max_skip_run=result.table.max_run,
        lateness_p50_us=p50, lateness_p99_us=p99, lateness_max_us=peak,
        frames_sent=result.frames_sent, ramp_ticks=result.ramp.count,
        stop_ticks=result.stop.count, elapsed_s=result.elapsed_s, cpu_s=result.cpu_s,
        bus_load=bus_load)
