"""The fixed-rate scheduler: indexes a finished frame table and sends, nothing else.

Every frame is precomputed by the protocol adapter before the first tick.  Tick
k is due at the absolute deadline ``start + k * period`` on a monotonic clock
(``time.perf_counter_ns`` = CLOCK_MONOTONIC); the loop sleeps until ``spin_ns``
before it with an absolute sleep (``clock_nanosleep(TIMER_ABSTIME)``, in slices of
at most ``SLEEP_SLICE_NS``, so a stop request is seen within 5 ms whatever the
rate) and spins the rest, a few tens of microseconds.  While it runs, the thread's
timer slack is 1 ns (the kernel's 50 us default would let each wake-up come late
by as much); the previous slack is put back when ``run`` returns.  A late table tick sends the
row for the current time and counts the rows it skipped; it never bursts stale
rows, and no two ticks go out less than half a period apart: the earliest time
for the next tick is half a period after the clock read taken once the previous
send has returned, so a send that was itself delayed (the process preempted
between reading the clock and writing, a slow write) moves the next tick later
too, at the cost of a skipped row when it runs past the next deadline.  Every
exit path (end of table, a stop request from a signal, a transport error, the
miss policy, any exception) ends in the safe stop of :mod:`streamer.safestop`:
the ramp to zero at the same rate, then the STOP ticks.  The ramp never skips: a
late ramp tick moves the rest of the ramp later, so every step stays within
``max_wheel_accel / rate`` however late the host is.  ``run`` installs the
signal guard itself (SIGINT, SIGTERM, SIGHUP, SIGQUIT) and restores the previous
handlers after.  ``clock_ns`` and ``sleep_s`` (a relative sleep) or
``sleep_until_ns`` (an absolute one) are parameters so tests can drive the loop
with a fake clock.

Per tick the loop stores three integers into preallocated arrays (the index of
the tick sent, its send time, its lateness) and nothing else (the clock read
after the send is the first read of the next tick's wait, so the rule above
costs no extra read): the progress line, the ``--log`` writer and the statistics
read those arrays from other threads or after the stream (``Streamer.phases``,
``Streamer.live``).
"""

from __future__ import annotations

import contextlib
import gc
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .defaults import DEFAULT_SPIN_NS
from .errors import DeadlineError, TransportError
from .protocols.base import ProtocolAdapter, Tick
from .realtime import LOOP_TIMER_SLACK_NS, MONOTONIC_CLOCKS, absolute_sleeper, timer_slack
from .safestop import StopCause, ramp_to_zero, stop_signals
from .transport.base import Transport

SLEEP_SLICE_NS = 5_000_000  # the longest the loop sleeps without looking at a stop request


class _MissAbort(Exception):
    """Internal: the miss policy fired (more than ``max_skipped`` rows in a row)."""

    def __init__(self, run: int, row: int) -> None:
        super().__init__(run, row)
        self.run, self.row = run, row


@dataclass
class PhaseRecord:
    """What one phase (start, table, ramp, stop) sent; filled by the loop.

    Entry ``c < count`` of ``index``/``sent_ns``/``lateness_ns`` is the c-th tick
    sent: the index of the tick in the phase, its send time (the loop's clock)
    and how late it went out.  ``count`` is raised after the entry is stored, so
    another thread may read the entries below it while the loop runs.
    """

    lateness_ns: np.ndarray
    index: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    sent_ns: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    count: int = 0          # ticks sent
    skipped: int = 0        # rows never sent
    max_run: int = 0        # longest run of consecutive skipped rows
    last_index: int = -1    # index of the last tick sent in this phase

    @classmethod
    def for_ticks(cls, n: int) -> "PhaseRecord":
        size = max(n, 1)
        return cls(lateness_ns=np.zeros(size, dtype=np.int64),
                   index=np.zeros(size, dtype=np.int64), sent_ns=np.zeros(size, dtype=np.int64))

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
    signals: tuple[int, ...] = ()  # the stop signals caught, in order


class Streamer:
    """Plays a protocol adapter's ticks on a transport at ``rate_hz``, then stops safely.

    All frames are built here, in the constructor (before the first tick).
    """

    def __init__(self, transport: Transport, adapter: ProtocolAdapter, *, rate_hz: float,
                 max_wheel_accel_radps2: float, spin_ns: int = DEFAULT_SPIN_NS,
                 max_skipped: int | None = None,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 sleep_s: Callable[[float], None] = time.sleep,
                 sleep_until_ns: Callable[[int], None] | None = None,
                 signal_guard: bool = True,
                 timer_slack_ns: int | None = LOOP_TIMER_SLACK_NS,
                 start_ticks: Sequence[Tick] | None = None) -> None:
        """``sleep_until_ns`` sleeps until an absolute time of ``clock_ns``; by default the
        absolute ``clock_nanosleep`` when ``clock_ns`` reads CLOCK_MONOTONIC and ``sleep_s``
        is ``time.sleep``, else the relative ``sleep_s`` is used.  ``timer_slack_ns``: the
        thread's timer slack while ``run`` runs (None leaves it alone).  ``start_ticks``: the
        ticks before row 0 (default: the adapter's)."""
        self._transport = transport
        self._adapter = adapter
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.spin_ns = int(spin_ns)
        self.max_skipped = max_skipped
        self.max_wheel_accel_radps2 = float(max_wheel_accel_radps2)
        self._clock_ns, self._sleep_s = clock_ns, sleep_s
        if sleep_until_ns is None and sleep_s is time.sleep and clock_ns in MONOTONIC_CLOCKS:
            sleep_until_ns = absolute_sleeper()
        self._sleep_until_ns = sleep_until_ns  # None: the relative sleep_s
        self._signal_guard = signal_guard
        self._timer_slack_ns = timer_slack_ns
        # (ticks, record) of every phase played so far, in order; read by the log writer
        self.phases: list[tuple[Sequence[Tick], PhaseRecord]] = []
        self.live: StreamResult | None = None  # the result being filled, while run() runs
        self._start_ticks: Sequence[Tick] = (adapter.start_ticks() if start_ticks is None
                                             else list(start_ticks))
        self._table_ticks: Sequence[Tick] = adapter.table_ticks()
        # the ordinary ending is known in advance: no encoding between the last row and the ramp
        self._end_of_table = self._stop_sequence(len(self._table_ticks) - 1, StopCause.END_OF_TABLE)
        # if building the ramp and the STOP ticks at stop time both fail, these still go out
        self._fallback_stop = adapter.stop_ticks(StopCause.FAULT, len(self._table_ticks) - 1, 0)
        self._last_done_ns = -(1 << 62)  # clock read after the last send returned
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
        after the safe stop.  While it runs (in the main thread, unless
        ``signal_guard`` is false) SIGINT, SIGTERM, SIGHUP and SIGQUIT request a
        safe stop; their numbers are in ``result.signals``.  The thread's timer slack is
        ``timer_slack_ns`` until it returns (or raises), then what it was before.
        """
        slack = (timer_slack(self._timer_slack_ns) if self._timer_slack_ns is not None
                 else contextlib.nullcontext())
        with slack:
            if not self._signal_guard:
                return self._run()
            with stop_signals(self.request_stop) as caught:
                result = self._run()
        result.signals = tuple(caught)
        return result

    def _run(self) -> StreamResult:
        result = StreamResult(rate_hz=self.rate_hz, rows=self.rows,
                              table=PhaseRecord.for_ticks(self.rows))
        self.live = result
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
                                         abortable=True, anchor=True)
            if self.stop_request is not None:
                result.cause = self.stop_request
                deadline_ns = self._prompt_deadline()
        except _MissAbort as err:
            result.cause = StopCause.FAULT
            result.error = DeadlineError(self.miss_message(err.run, err.row))
            deadline_ns = self._prompt_deadline()
        except Exception as err:  # transport errors and anything else inside the loop
            result.cause, result.error = StopCause.FAULT, err
            deadline_ns = self._prompt_deadline()
        return deadline_ns

    def miss_message(self, run: int, row: int) -> str:
        """The one line of a miss-policy abort: what happened, and what would help."""
        gap_ms = (run + 1) * self.period_ns / 1e6
        return (f"deadline policy: {run} rows in a row were skipped before row {row} (no tick for "
                f"{gap_ms:.1f} ms; --max-skipped {self.max_skipped}); stopped safely.  Try "
                "--realtime, a lower rate, or buffered playback; --max-skipped none disables "
                "this check")

    def _next_deadline(self, deadline_ns: int) -> int:
        """The first deadline of the grid not yet past."""
        now_ns = self._clock_ns()
        if deadline_ns > now_ns:
            return deadline_ns
        return deadline_ns + ((now_ns - deadline_ns) // self.period_ns + 1) * self.period_ns

    def _prompt_deadline(self) -> int:
        """After a stop request or an abort: the ramp starts now, but never less than half a
        period after the last send returned (the loop's rule against bursts)."""
        return max(self._clock_ns(), self._last_done_ns + self.period_ns // 2)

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
        ramp: Sequence[Tick]
        stop: Sequence[Tick]
        if result.cause is StopCause.END_OF_TABLE and from_row == self.rows - 1:
            ramp, stop = self._end_of_table
        else:
            try:
                ramp, stop = self._stop_sequence(from_row, result.cause)
            except Exception as err:  # a bug must not cost the STOP frames
                result.error = result.error or err
                result.cause, ramp, stop = StopCause.FAULT, [], self._stop_ticks_after(from_row)
        result.ramp_len = len(ramp)
        result.ramp, result.stop = PhaseRecord.for_ticks(len(ramp)), PhaseRecord.for_ticks(len(stop))
        try:
            # never skipping: time spent stopping (building the ramp, a stall mid-ramp) delays
            # the rest of the ramp instead of skipping ticks, which would step the wheels
            deadline_ns = self._play(ramp, deadline_ns, result.ramp, abortable=False,
                                     skip_late=False)
            self._play(stop, deadline_ns, result.stop, abortable=False, skip_late=False)
            result.stop_sent = True
        except TransportError as err:
            result.stop_error = err
            self._stop_once(result, stop)

    def _stop_ticks_after(self, from_row: int) -> Sequence[Tick]:
        """STOP ticks whose seq continues from ``from_row``; the precomputed ones if that fails."""
        try:
            return self._adapter.stop_ticks(StopCause.FAULT, from_row, 0)
        except Exception:
            return self._fallback_stop

    def _stop_once(self, result: StreamResult, stop: Sequence[Tick]) -> None:
        """The transport refused the safe stop: try the first STOP tick once (bounded by its timeout)."""
        if not stop or not self._transport.is_open:
            return
        once = PhaseRecord.for_ticks(1)
        self.phases.append((stop, once))
        try:
            self._transport.send_tick(stop[0])
            once.sent_ns[0] = self._clock_ns()
            once.count = 1
            result.stop.count += 1
            result.stop_sent = True
        except TransportError as err:
            result.stop_error = err

    # ------------------------------------------------------------------ the loop

    def _wait(self, target_ns: int, now_ns: int, abortable: bool) -> int:
        """Sleep until ``spin_ns`` before ``target_ns`` in slices of at most ``SLEEP_SLICE_NS``
        (absolute sleeps when there is ``sleep_until_ns``), then spin to it; returns the clock.
        While ``abortable`` a stop request ends the wait at the next slice."""
        clock, sleep_until, spin = self._clock_ns, self._sleep_until_ns, self.spin_ns
        now = now_ns
        while target_ns - now > spin:
            wake = target_ns - spin
            if wake - now > SLEEP_SLICE_NS:
                wake = now + SLEEP_SLICE_NS
            if sleep_until is None:
                self._sleep_s((wake - now) * 1e-9)
            else:
                sleep_until(wake)
            now = clock()
            if abortable and self.stop_request is not None:
                return now
        while now < target_ns:
            now = clock()
        return now

    def _play(self, ticks: Sequence[Tick], first_deadline_ns: int, rec: PhaseRecord, *,
              abortable: bool, skip_late: bool = True, anchor: bool = False) -> int:
        """Send ``ticks[k]`` at ``first_deadline_ns + k * period``; returns the next deadline.

        A late wake-up sends the row for the current time and counts the rows skipped;
        no tick goes out less than half a period after the previous send returned (a
        clock read after it), so a late or slow send delays the next tick too.  With
        ``skip_late`` false (start ticks, the ramp, STOP repeats) every tick goes out in
        order and a tick late by half a period or more moves the rest of the schedule to
        the moment it goes out (no catch-up burst).  With ``anchor`` a late first tick
        moves the whole schedule the same way, so a stall before row 0 delays the table
        instead of skipping its first rows.  While ``abortable`` a stop request ends the
        phase (seen within a sleep slice); then more than ``max_skipped`` rows in a row
        to skip raises ``_MissAbort``.  Transport errors propagate.
        """
        n = len(ticks)
        self.phases.append((ticks, rec))
        clock, wait, send = self._clock_ns, self._wait, self._transport.send_tick
        period, half = self.period_ns, self.period_ns // 2
        max_skipped = self.max_skipped if abortable else None
        lateness, index, sent_ns = rec.lateness_ns, rec.index, rec.sent_ns
        last_done, last, k = self._last_done_ns, -1, 0
        now = clock()
        while k < n:
            if abortable and self.stop_request is not None:
                break
            deadline = first_deadline_ns + k * period
            now = wait(deadline if deadline - last_done >= half else last_done + half, now, abortable)
            if abortable and self.stop_request is not None:
                break
            if now - deadline >= half and (not skip_late or (anchor and k == 0)):
                first_deadline_ns = now - k * period  # the rest of the schedule moves with it
                deadline = now
            j = k + (now - deadline) // period if skip_late else k  # the row for the current time
            if j >= n:
                j = n - 1  # the final row (LAST) is always sent
            gap = j - last - 1
            if gap:
                rec.skipped += gap  # counted even when it ends the stream: the report shows it
                if gap > rec.max_run:
                    rec.max_run = gap
                if max_skipped is not None and gap > max_skipped:
                    raise _MissAbort(gap, j)
            send(ticks[j])
            c = rec.count
            index[c], sent_ns[c], lateness[c] = j, now, now - deadline
            rec.count = c + 1
            rec.last_index = last = j
            k = j + 1
            # read after the send returned: the next tick waits half a period from here (the
            # frame may have left late), and this read is also where its wait starts
            self._last_done_ns = last_done = now = clock()
        return first_deadline_ns + k * period
