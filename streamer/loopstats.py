"""Stream statistics for people: lateness percentiles, skips, load, CPU.

Computed from the loop's preallocated records (the loop itself only stores a few
integers per tick): once after the stream (:func:`summarize`), and while it
runs by :class:`ProgressWatcher`, a thread of its own, so a percentile or a
terminal that stops draining never delays a tick.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from .loop import StreamResult

ProgressFn = Callable[[int, int, np.ndarray], None]  # (row, rows, recent lateness ns)


class Playing(Protocol):
    """What the watcher reads: the result a streamer fills while it runs (the live loop's rows
    sent, the buffered sender's row played per period), else None."""

    @property
    def live(self) -> StreamResult | None: ...


PROGRESS_EVERY_S = 0.25


class ProgressWatcher:
    """Calls ``show(row, rows, recent lateness ns)`` about every ``every_s`` while a stream
    plays its table, from its own thread; the lateness window is the ticks sent since the
    previous call.  A ``show`` that raises (a terminal gone) ends the watching, not the stream."""

    def __init__(self, streamer: Playing, show: ProgressFn,
                 every_s: float = PROGRESS_EVERY_S) -> None:
        self._streamer, self._show, self._every_s = streamer, show, every_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="progress", daemon=True)
        self.calls = 0

    def start(self) -> "ProgressWatcher":
        self._thread.start()
        return self

    def __enter__(self) -> "ProgressWatcher":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def follow(self, streamer: Playing) -> None:
        """Watch ``streamer`` from now on (buffered playback, once the handshake chose it)."""
        self._streamer = streamer

    def _run(self) -> None:
        seen, watched = 0, self._streamer
        while not self._stop.wait(self._every_s):
            if self._streamer is not watched:
                seen, watched = 0, self._streamer
            live = watched.live
            if live is None:
                continue
            rec = live.table
            count = rec.count
            if count == seen:
                continue
            recent = rec.lateness_ns[seen:count].copy()
            seen = count
            try:
                self._show(int(rec.index[count - 1]), live.rows, recent)
            except Exception:
                return
            self.calls += 1

    def stop(self, timeout_s: float = 0.5) -> None:
        """Stop the thread; a ``show`` blocked on a stalled terminal is left behind (daemon)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)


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
