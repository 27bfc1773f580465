"""The fixed-rate scheduler: indexes a finished frame table and sends, nothing else.

Every frame is precomputed by the protocol adapter before the first tick.  Tick
k is due at the absolute deadline ``start + k * period`` on a monotonic clock
(``time.perf_counter_ns`` = CLOCK_MONOTONIC); the loop sleeps until
``spin_ns`` before it and spins the rest.  A late tick sends the row for the
current time and counts the rows it skipped; it never bursts stale rows, and no
two ticks go out less than half a period apart.  Every exit path (end of table,
a stop request from a signal, a transport error, the miss policy, any exception)
ends in the safe stop of :mod:`streamer.safestop`: the ramp to zero at the same
rate, then the STOP ticks.  ``clock_ns`` and ``sleep_s`` are parameters so tests
can drive the loop with a fake clock.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .errors import DeadlineError, TransportError
from .protocols.base import ProtocolAdapter, Tick
from .safestop import StopCause, ramp_to_zero
from .transport.base import Transport

DEFAULT_SPIN_NS = 200_000
ProgressFn = Callable[[int, int, np.ndarray], None]  # (row sent, rows, recent lateness ns)
PROGRESS_EVERY_S = 0.25


class _MissAbort(Exception):
    """Internal: the miss policy fired (more than ``max_skipped`` rows in a row)."""

    def __init__(self, run: int, row: int) -> None:
        super().__init__(run, row)
        self.run, self.row = run, row


@dataclass
class PhaseRecord:
    """What one phase (start, table, ramp, stop) sent; filled by the loop."""

    lateness_ns: np.ndarray
    count: int = 0          # ticks sent
    skipped: int = 0        # rows never sent
    max_run: int = 0        # longest run of consecutive skipped rows
    last_index: int = -1    # index of the last tick sent in this phase

    @classmethod
    def for_ticks(cls, n: int) -> "PhaseRecord":
        return cls(lateness_ns=np.zeros(max(n, 1), dtype=np.int64))

    def sent_lateness_ns(self) -> np.ndarray:
        return self.lateness_ns[:self.count]


@dataclass
class StreamResult:
    """Outcome of one stream: the records of each phase and why it stopped."""

    rate_hz: float
    rows: int
    cause: StopCause = StopCause.END_OF_TABLE
    error: BaseException | None = None
    table: PhaseRecord = field(default_factory=lambda: PhaseRecord.for_ticks(0))
    ramp: PhaseRecord = field(default_factory=lambda: PhaseRecord.for_ticks(0))
    stop: PhaseRecord = field(default_factory=lambda: PhaseRecord.for_ticks(0))
    ramp_len: int = 0
    stop_sent: bool = False
    stop_error: TransportError | None = None
    elapsed_s: float = 0.0
    cpu_s: float = 0.0
    frames_sent: int = 0


class Streamer:
    """Plays a protocol adapter's ticks on a transport at ``rate_hz``, then stops safely.

    All frames are built here, in the constructor (before the first tick).
    """

    def __init__(self, transport: Transport, adapter: ProtocolAdapter, *, rate_hz: float,
                 max_wheel_accel_radps2: float, spin_ns: int = DEFAULT_SPIN_NS,
                 max_skipped: int | None = None,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 sleep_s: Callable[[float], None] = time.sleep,
                 progress: ProgressFn | None = None) -> None:
        self._transport = transport
        self._adapter = adapter
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.spin_ns = int(spin_ns)
        self.max_skipped = max_skipped
        self.max_wheel_accel_radps2 = float(max_wheel_accel_radps2)
        self._clock_ns, self._sleep_s = clock_ns, sleep_s
        self._progress = progress
        self._start_ticks: Sequence[Tick] = adapter.start_ticks()
        self._table_ticks: Sequence[Tick] = adapter.table_ticks()
        # the ordinary ending is known in advance: no encoding between the last row and the ramp
        self._end_of_table = self._stop_sequence(len(self._table_ticks) - 1, StopCause.END_OF_TABLE)
        # if building a ramp at stop time ever fails, these STOP ticks still go out
        self._fallback_stop = adapter.stop_ticks(StopCause.FAULT, len(self._table_ticks) - 1, 0)
        self._last_now_ns = -(1 << 62)
        self.stop_request: StopCause | None = None

    @property
    def rows(self) -> int:
        return len(self._table_ticks)

    def request_stop(self, cause: StopCause = StopCause.OPERATOR_ABORT) -> None:
        """Ask the loop to stop safely at the next tick (safe to call from a signal handler)."""
        if self.stop_request is None:
            self.stop_request = cause

    # ------------------------------------------------------------------ run

    def run(self) -> StreamResult:
        """Stream the whole table, then the safe stop; never raises for a stream failure.

        The failure (``TransportError``, ``DeadlineError`` or any exception from
        inside the loop) is in ``result.error``; KeyboardInterrupt is re-raised
        after the safe stop.
        """
        result = StreamResult(rate_hz=self.rate_hz, rows=self.rows,
                              table=PhaseRecord.for_ticks(self.rows))
        interrupted: BaseException | None = None
        # no full collection here: it costs ~20 ms of time to first frame with the planner's
        # objects alive, and the collector is off while streaming anyway
        gc.freeze()
        gc_was_enabled = gc.isenabled()
        gc.disable()
        cpu0_s, t0_ns = time.process_time(), self._clock_ns()
        try:
            deadline_ns = self._playing_phases(result, t0_ns)
        except KeyboardInterrupt as err:  # no signal guard installed: still stop safely
            result.cause, interrupted = StopCause.OPERATOR_ABORT, err
            deadline_ns = self._clock_ns()
        try:
            self._safe_stop(result, deadline_ns)
        finally:
            if gc_was_enabled:
                gc.enable()
            gc.unfreeze()
            result.elapsed_s = (self._clock_ns() - t0_ns) * 1e-9
            result.cpu_s = time.process_time() - cpu0_s
            result.frames_sent = self._transport.frames_sent
        if interrupted is not None:
            raise interrupted
        return result

    def _playing_phases(self, result: StreamResult, t0_ns: int) -> int:
        """Start ticks then the table; returns the next free deadline.  Records the cause."""
        deadline_ns = t0_ns + self.period_ns
        try:
            start = PhaseRecord.for_ticks(len(self._start_ticks))
            # start ticks are state changes (NMT start, closed loop): each one goes out, late or not
            deadline_ns = self._play(self._start_ticks, deadline_ns, start, abortable=True,
                                     skip_late=False)
            if self.stop_request is None:
                # row 0 is due at the first deadline still ahead: a slow start does not skip rows
                deadline_ns = self._next_deadline(deadline_ns)
                deadline_ns = self._play(self._table_ticks, deadline_ns, result.table,
                                         abortable=True, progress=self._progress, anchor=True)
            if self.stop_request is not None:
                result.cause = self.stop_request
        except _MissAbort as err:
            result.cause = StopCause.FAULT
            result.error = DeadlineError(
                f"deadline policy: {err.run} rows in a row were skipped before row {err.row} "
                f"(--max-skipped {self.max_skipped}); stopped safely")
            deadline_ns = self._next_deadline(deadline_ns)
        except Exception as err:  # transport errors and anything else inside the loop
            result.cause, result.error = StopCause.FAULT, err
            deadline_ns = self._next_deadline(deadline_ns)
        return deadline_ns

    def _next_deadline(self, deadline_ns: int) -> int:
        """After an abort in the middle of a phase: the first deadline not yet past."""
        now_ns = self._clock_ns()
        if deadline_ns > now_ns:
            return deadline_ns
        return deadline_ns + ((now_ns - deadline_ns) // self.period_ns + 1) * self.period_ns

    # ------------------------------------------------------------------ safe stop

    def _stop_sequence(self, from_row: int, cause: StopCause) -> tuple[list[Tick], list[Tick]]:
        """Ramp ticks from row ``from_row``'s wheel speeds to zero, and the STOP ticks after them."""
        adapter = self._adapter
        ramp_radps = ramp_to_zero(adapter.wheel_radps_at(from_row), self.max_wheel_accel_radps2,
                                  self.rate_hz)
        ramp = adapter.ramp_ticks(from_row, ramp_radps)
        return ramp, adapter.stop_ticks(cause, from_row, len(ramp))

    def _safe_stop(self, result: StreamResult, deadline_ns: int) -> None:
        """The ramp from the last row sent, then the STOP ticks; one bounded STOP if sending fails."""
        from_row = result.table.last_index
        if result.cause is StopCause.END_OF_TABLE and from_row == self.rows - 1:
            ramp, stop = self._end_of_table
        else:
            try:
                ramp, stop = self._stop_sequence(from_row, result.cause)
            except Exception as err:  # a bug must not cost the STOP frames
                result.error = result.error or err
                result.cause, ramp, stop = StopCause.FAULT, [], self._fallback_stop
        result.ramp_len = len(ramp)
        result.ramp, result.stop = PhaseRecord.for_ticks(len(ramp)), PhaseRecord.for_ticks(len(stop))
        try:
            # anchored like row 0: time spent stopping (building the ramp, a stall) delays the
            # ramp instead of skipping its first ticks, which would step the wheels to zero
            deadline_ns = self._play(ramp, deadline_ns, result.ramp, abortable=False, anchor=True)
            self._play(stop, deadline_ns, result.stop, abortable=False, skip_late=False)
            result.stop_sent = True
        except TransportError as err:
            result.stop_error = err
            self._stop_once(result, stop)

    def _stop_once(self, result: StreamResult, stop: Sequence[Tick]) -> None:
        """The transport refused the safe stop: try the first STOP tick once (bounded by its timeout)."""
        if not stop or not self._transport.is_open:
            return
        try:
            self._transport.send_tick(stop[0])
            result.stop.count += 1
            result.stop_sent = True
        except TransportError as err:
            result.stop_error = err

    # ------------------------------------------------------------------ the loop

    def _play(self, ticks: Sequence[Tick], first_deadline_ns: int, rec: PhaseRecord, *,
              abortable: bool, skip_late: bool = True, progress: ProgressFn | None = None,
              anchor: bool = False) -> int:
        """Send ``ticks[k]`` at ``first_deadline_ns + k * period``; returns the next deadline.

        A late wake-up sends the row for the current time and counts the rows
        skipped (unless ``skip_late`` is false: STOP repeats all go out); the
        tick after a late one waits at least half a period.  With ``anchor`` a late
        first tick moves the whole schedule to the moment it goes out, so a stall
        before row 0 delays the table instead of skipping its first rows.
        Raises ``_MissAbort`` (only while ``abortable``) when more than
        ``max_skipped`` rows in a row would be skipped; transport errors propagate.
        """
        n = len(ticks)
        clock, sleep_s, send = self._clock_ns, self._sleep_s, self._transport.send_tick
        period, spin, half = self.period_ns, self.spin_ns, self.period_ns // 2
        max_skipped = self.max_skipped if abortable else None
        lateness = rec.lateness_ns
        every = max(1, int(PROGRESS_EVERY_S * self.rate_hz))
        next_progress = every if progress is not None else n + 1
        last_now, last, k = self._last_now_ns, -1, 0
        while k < n:
            if abortable and self.stop_request is not None:
                break
            deadline = first_deadline_ns + k * period
            target = deadline if deadline - last_now >= half else last_now + half
            now = clock()
            if target - now > spin:
                sleep_s((target - now - spin) * 1e-9)
                now = clock()
            while now < target:
                now = clock()
            if anchor and k == 0 and now - deadline >= period:
                first_deadline_ns = deadline = now  # the table's time starts when row 0 goes out
            j = k + (now - deadline) // period if skip_late else k  # the row for the current time
            if j >= n:
                j = n - 1  # the final row (LAST) is always sent
            gap = j - last - 1
            if gap:
                if max_skipped is not None and gap > max_skipped:
                    raise _MissAbort(gap, j)
                rec.skipped += gap
                if gap > rec.max_run:
                    rec.max_run = gap
            send(ticks[j])
            lateness[rec.count] = now - deadline
            rec.count += 1
            rec.last_index = last = j
            self._last_now_ns = last_now = now
            k = j + 1
            if j >= next_progress:
                progress(j, n, lateness[max(0, rec.count - every):rec.count])  # type: ignore[misc]
                next_progress = j + every
        return first_deadline_ns + k * period
