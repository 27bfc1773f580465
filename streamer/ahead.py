"""Sending ahead of the firmware's clock: what the buffered and the segments schedulers share.

Both send a finished, precomputed table ahead of the firmware's play index and let its clock
play it (:mod:`streamer.buffered`: rows into a ring; :mod:`streamer.segplay`: polynomial pieces
into a ring per wheel).  :class:`AheadSender` is their common part: the wake-ups on absolute
deadlines in slices of at most ``SLICE_S`` (a stop request is seen within 5 ms), every send
recorded in a preallocated phase record (the ``--log`` writer follows ``phases``, the progress
line ``live``), and :meth:`AheadSender.run`, which plays with the garbage collector off and
always ends in STOP at once: the firmware discards what it holds ahead and ramps out from its
own output, so the lead never delays a stop.  A stop the session's watch asked for (a
restart, silence or a trip the STATUS reader saw: :mod:`streamer.firmwarewatch`) becomes the
stream's error, naming the row reached and the rows played (``_reached``, ``_played``).  A
subclass gives ``_stream`` (the scheduling, returning why it ended) and ``_report`` (its mode's
figures).
"""

from __future__ import annotations

import gc
import time
from typing import Any, Callable, Generic, Sequence, TypeVar

import numpy as np

from .errors import FirmwareError, TransportError
from .loop import PhaseRecord, StreamResult
from .protocols.base import Tick
from .safestop import StopCause
from .statusreader import StatusReader
from .transport.base import Transport

SLICE_S = 0.005
BASELINE_WAIT_S = 0.25  # before PLAY: how long the firmware's first counters are waited for
Report = TypeVar("Report")


def wrap16(value: int, near: int) -> int:
    """The integer congruent to ``value`` mod 65536 nearest to ``near``."""
    return near + ((value - near + 32768) % 65536) - 32768


class AheadSender(Generic[Report]):
    """Sends ``rows`` ticks' worth of a table ahead on ``transport``, reading STATUS from
    ``reader``; ``periods`` sizes the per-period record (the table's periods and the waits)."""

    def __init__(self, transport: Transport, adapter: Any, reader: StatusReader, *,
                 rate_hz: float, rows: int, periods: int, slots_per_period: int,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 sleep_s: Callable[[float], None] = time.sleep,
                 phases: list[tuple[Sequence[Tick], PhaseRecord]] | None = None) -> None:
        """``phases``: the list each send is recorded in, in time order (ticks, record), as the
        live loop records its phases: what a log writer follows while the stream runs."""
        self._transport, self._reader = transport, reader
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.slot_ns = max(1, self.period_ns // slots_per_period)
        self.n = int(rows)
        self._periods = int(periods)
        self._stops = {c: adapter.stop_ticks(c, self.n - 1, 0) for c in StopCause}
        self._clock_ns, self._sleep_s = clock_ns, sleep_s
        self.stop_request: StopCause | None = None
        self.phases = phases if phases is not None else []
        self.live: StreamResult | None = None  # while run() runs: per period, the row playing
        self._result = StreamResult(rate_hz=self.rate_hz, rows=self.n)

    def request_stop(self, cause: StopCause = StopCause.OPERATOR_ABORT) -> None:
        """Stop at the next slice (safe from a signal handler)."""
        if self.stop_request is None:
            self.stop_request = cause

    # ------------------------------------------------------------------ what a mode gives

    def _begin(self) -> None:
        """Reset the mode's running counts (before each run)."""

    def _stream(self, result: StreamResult) -> StopCause:
        raise NotImplementedError

    def _report(self, result: StreamResult) -> Report:
        raise NotImplementedError

    def _reached(self) -> int:
        """The row the table reached (default: the row playing at the last wake-up, + 1)."""
        rec = self._result.table
        return int(rec.index[rec.count - 1]) + 1 if rec.count else 0

    def _played(self) -> int | None:
        """The rows the firmware last said it played (None: not known)."""
        return None

    def _counts_ready(self, now: int, start: int) -> bool:
        """Whether PLAY may go: the firmware's counters of the session have come (the baseline of
        what it will say it applied), or ``BASELINE_WAIT_S`` passed (the verdict then says the
        counts are not confirmed)."""
        watch = self._reader.watch
        if watch is None:
            return True
        if watch.counters.ready or now - start >= BASELINE_WAIT_S * 1e9:
            watch.mark_start()
            return True
        return False

    def _fault_error(self) -> FirmwareError | None:
        """The fault the session's watch saw (restart, silence, trip), as the stream's error."""
        watch = self._reader.watch
        fault = watch.fault if watch is not None else None
        if fault is None:
            return None
        return fault.error(self._reached(), self.n, self._played())

    # ------------------------------------------------------------------ time

    def _wait_until(self, deadline_ns: int) -> int:
        """Sleep in slices of at most SLICE_S until ``deadline_ns`` or a stop request; returns now."""
        clock, sleep = self._clock_ns, self._sleep_s
        now = clock()
        while now < deadline_ns and self.stop_request is None:
            sleep(min((deadline_ns - now) * 1e-9, SLICE_S))
            now = clock()
        return now

    def _wait_until_plain(self, deadline_ns: int) -> None:
        now = self._clock_ns()
        while now < deadline_ns:
            self._sleep_s(min((deadline_ns - now) * 1e-9, SLICE_S))
            now = self._clock_ns()

    # ------------------------------------------------------------------ run

    def run(self) -> tuple[StreamResult, Report]:
        """Stream the table, then STOP; never raises for a stream failure (see ``result.error``)."""
        result = StreamResult(rate_hz=self.rate_hz, rows=self.n,
                              table=PhaseRecord.for_ticks(self._periods))
        self._result = self.live = result
        self._begin()
        gc.collect()
        gc_was_enabled = gc.isenabled()
        gc.disable()
        cpu0_s, t0_ns = time.process_time(), self._clock_ns()
        try:
            result.cause = self._stream(result)
        except Exception as err:  # the firmware's word, transport errors and anything else
            result.cause, result.error = StopCause.FAULT, err
        finally:
            if result.error is None and result.cause is not StopCause.END_OF_TABLE:
                result.error = self._fault_error()  # a stop the STATUS reader asked for
            self._send_stop(result)
            if gc_was_enabled:
                gc.enable()
            result.elapsed_s = (self._clock_ns() - t0_ns) * 1e-9
            result.cpu_s = time.process_time() - cpu0_s
            result.frames_sent = self._transport.frames_sent
        return result, self._report(result)

    def _phase(self, ticks: Sequence[Tick], entries: int) -> PhaseRecord:
        """A new record of sends from ``ticks`` (preallocated for ``entries``), appended last."""
        rec = PhaseRecord.for_ticks(entries)
        self.phases.append((ticks, rec))
        return rec

    def _send(self, ticks: Sequence[Tick], index: int, rec: PhaseRecord) -> int:
        """Send ``ticks[index]`` and record it (index, send time); returns the send time."""
        self._transport.send_tick(ticks[index])
        now = self._clock_ns()
        c = rec.count
        if c < len(rec.index):
            rec.index[c], rec.sent_ns[c] = index, now
            rec.count = c + 1  # raised after the entry is stored: a reader sees whole entries
        return now

    def _send_one(self, tick: Tick) -> int:
        """Send one control tick in a phase of its own; returns the send time."""
        return self._send((tick,), 0, self._phase((tick,), 1))

    def _record_period(self, rec: PhaseRecord, q: int, last_q: int, late: int, playing: int) -> int:
        """Once per period ``q``: the wake-up's lateness and the row ``playing`` (the progress
        line); returns the period recorded last."""
        if q != last_q and rec.count < len(rec.lateness_ns):
            rec.lateness_ns[rec.count] = late
            rec.index[rec.count] = min(max(playing, 0), self.n - 1)  # past the end: the last
            rec.count += 1
            return q
        return last_q

    def _send_stop(self, result: StreamResult) -> None:
        """STOP now (reason from the cause), repeated; the firmware ramps out by itself."""
        stop = self._stops[result.cause]
        result.stop = rec = self._phase(stop, len(stop))
        try:
            for k in range(len(stop)):
                if k:
                    self._wait_until_plain(self._clock_ns() + self.period_ns)
                self._send(stop, k, rec)
            result.stop_sent = True
        except TransportError as err:
            result.stop_error = err
        result.ramp_len = 0

    def _late_record(self) -> np.ndarray:
        """The host's wake-up lateness (ns), once per period of the stream so far."""
        return self._result.table.sent_lateness_ns()

    def _stalls(self) -> np.ndarray:
        """The wake-ups later than one period (ns): the host's stalls the lead had to cover."""
        late = self._late_record()
        return late[late > self.period_ns]
