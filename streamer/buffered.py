"""Buffered playback, host side: send the table ahead, the firmware's clock plays it.

After the handshake agreed on buffered mode, the firmware keeps a ring of
``ring_rows`` rows indexed by seq and plays row k at its own tick k after PLAY
(``firmware_protocol/PROTOCOL.md`` section 5.6).  This scheduler:

* sends CLEAR(0), then queues rows (the adapter's precomputed QUEUE ticks, only
  indexed here) at one row per slot, ``REFILL_ROWS_PER_TICK`` slots per period: a
  wake-up sends the rows of the slots since the last one, at most ``BURST_ROWS``,
  so a refill is a small burst, spread over the period, and the average stays
  the bus load ``python -m firmware_protocol busload`` shows for buffered mode;
* sends PLAY once the lead (``lead_ms``) is in the ring, then keeps the lead:
  the play index is the later of the host clock's estimate and the latest
  STATUS BUFFER page (extrapolated), and a row is never queued beyond the ring
  as seen from the last reported play index (so it is never rejected);
* resends rows a BUFFER page shows missing at the head of the queue while they
  are still ahead of the play index;
* stops at once: a stop request (signal, error) sends STOP now, and the
  firmware discards its queue and ramps from its current output; the lead
  never delays it.  At the end of the table it waits (bounded) for a STATUS
  showing the LAST row played, then sends STOP reason 0;
* an underrun (STATUS says UNDERRUN, or the play index passed the rows sent) is
  a :class:`~streamer.errors.FirmwareError`: STOP (fault) at once, exit 1 naming
  the row and the lead that would have covered it.

Absolute deadlines on a monotonic clock, sleeps in slices (a stop request is
seen within 5 ms), the STOP and the records are :class:`~streamer.ahead.AheadSender`'s,
and nothing is allocated per slot: the lead and lateness records are preallocated arrays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

import firmware_protocol as fp
from firmware_protocol.definition import REFILL_BURST_ROWS, REFILL_ROWS_PER_TICK, STATUS_PERIOD_MS

from .ahead import AheadSender
from .ahead import wrap16 as _wrap16
from .defaults import DEFAULT_LEAD_MS
from .errors import FirmwareError
from .loop import PhaseRecord, StreamResult
from .protocols.base import Tick
from .safestop import StopCause
from .statusreader import StatusReader
from .transport.base import Transport

RESEND_AGE_NS = 20_000_000  # a row sent this long before a BUFFER page must be in it
UNDERRUN_MARGIN_ROWS = 3    # the host clock's play estimate this far past the rows sent = underrun
END_WAIT_S = 0.25           # room in the records for the wait after the LAST row
BURST_ROWS = REFILL_BURST_ROWS  # most rows one wake-up sends (a late one catches up; PROTOCOL.md 5.7)


@dataclass(frozen=True)
class BufferedReport:
    """Statistics of one buffered stream (ms, rows)."""

    lead_target_ms: float
    ring_rows: int
    lead_min_ms: float
    lead_p1_ms: float
    lead_median_ms: float
    refills: int
    resends: int
    holes: int
    underruns: int
    late_max_ms: float
    stalls: int
    stalled_ms: float
    underrun_row: int | None
    rows_sent: int = 0
    queued_at_stop: int = 0  # rows the firmware held ahead of its play index when the STOP went

    def lines(self) -> list[str]:
        return [
            f"buffered       lead target {self.lead_target_ms:g} ms (ring {self.ring_rows} rows): "
            f"min {self.lead_min_ms:.1f} ms, p1 {self.lead_p1_ms:.1f} ms, median "
            f"{self.lead_median_ms:.1f} ms",
            f"buffer         refills {self.refills}, resends {self.resends}, firmware-reported holes "
            f"{self.holes}, underruns {self.underruns}",
            f"host late      longest {self.late_max_ms:.1f} ms; {self.stalls} stalls over one "
            f"period ({self.stalled_ms:.1f} ms in all), absorbed by the lead"
            if not self.underruns else
            f"host late      longest {self.late_max_ms:.1f} ms; {self.stalls} stalls over one "
            f"period ({self.stalled_ms:.1f} ms in all); the lead did not cover it",
        ]


@dataclass
class _Counts:
    """The sender's running counts (one object, updated in place)."""

    refills: int = 0
    resends: int = 0
    underrun_row: int | None = None
    play: int = -1   # the firmware's play index as last estimated
    nxt: int = 0     # the next row to queue (= rows sent)


class BufferedStreamer(AheadSender[BufferedReport]):
    """Plays a table in buffered mode on ``transport``, reading STATUS from ``reader``."""

    def __init__(self, transport: Transport, adapter: Any, reader: StatusReader, *,
                 rate_hz: float, lead_ms: float = DEFAULT_LEAD_MS, ring_rows: int = fp.BUFFER_ROWS,
                 refill_rows: int = REFILL_ROWS_PER_TICK,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 sleep_s: Callable[[float], None] = time.sleep,
                 phases: list[tuple[Sequence[Tick], PhaseRecord]] | None = None) -> None:
        """``phases``: the list each send is recorded in (:class:`~streamer.ahead.AheadSender`)."""
        self._rows: Sequence[Tick] = adapter.queued_table_ticks()
        n, rate = len(self._rows), float(rate_hz)
        self.ring_rows = int(ring_rows)
        # never more than the ring holds; a row short of it so a late STATUS cannot make us overrun
        self.lead_rows = max(1, min(int(math.ceil(lead_ms * rate / 1000.0)), self.ring_rows - 1))
        self.lead_target_ms = lead_ms
        self._status_rows = max(1, int(STATUS_PERIOD_MS * rate / 1000))
        periods = n + 2 * self.lead_rows + int(END_WAIT_S * rate) + 16
        super().__init__(transport, adapter, reader, rate_hz=rate, rows=n, periods=periods,
                         slots_per_period=refill_rows, clock_ns=clock_ns, sleep_s=sleep_s,
                         phases=phases)
        self._clear = adapter.control_tick(fp.ControlClear(0))
        self._play = adapter.control_tick(fp.ControlPlay())
        self._lead = np.full(periods, -1, dtype=np.int64)   # rows queued ahead, per firmware tick
        self._sent_ns = np.zeros(max(self.n, 1), dtype=np.int64)  # last send time of each row
        self._stats = _Counts()
        self.play_sent_ns: int | None = None   # when PLAY went out (the firmware's row 0 follows)

    def _begin(self) -> None:
        self._stats = _Counts()

    # ------------------------------------------------------------------ time

    def _play_estimate(self, now: int, t_play: int) -> int:
        """The row the firmware plays now: the later of the host clock and the last BUFFER page."""
        by_clock = (now - t_play) // self.period_ns - 1
        page = self._reader.buffer
        if page is None or page[1] < t_play:
            return by_clock
        by_status = _wrap16(page[0].play, by_clock) + (now - page[1]) // self.period_ns
        return max(by_clock, by_status)

    def _reported_play(self, t_play: int | None, guess: int) -> int:
        """The play index of the latest BUFFER page (a lower bound of the firmware's), or 0."""
        page = self._reader.buffer
        if t_play is None or page is None or page[1] < t_play:
            return 0
        return _wrap16(page[0].play, guess)

    # ------------------------------------------------------------------ run


    def _send_rows(self, sent: PhaseRecord, nxt: int, count: int, now: int) -> int:
        """Queue ``count`` rows from ``nxt`` (each recorded with its send time); the next row."""
        for row in range(nxt, nxt + count):
            self._send(self._rows, row, sent)
            self._sent_ns[row] = now
        return nxt + count

    def _stream(self, result: StreamResult) -> StopCause:
        rows, n = self._rows, self.n
        reader, rec, stats = self._reader, result.table, self._stats
        lead_rows, ring, period, slot = self.lead_rows, self.ring_rows, self.period_ns, self.slot_ns
        end_rows = max(1, int(STATUS_PERIOD_MS * self.rate_hz / 1000))  # clock's margin at the end
        self._send((self._clear,), 0, self._phase((self._clear,), 1))
        sent = self._phase(rows, lead_rows)  # the rows before PLAY, then the rest after it
        nxt, t_play = 0, None
        start = self._clock_ns()
        j, last_q = 0, -1  # next slot index, period index of the last lateness record
        credit = 0         # rows this wake-up may send (one per slot passed, at most BURST_ROWS)
        while True:
            deadline = start + j * slot
            now = self._wait_until(deadline)
            if self.stop_request is not None:
                return self.stop_request
            if reader.error is not None:
                raise reader.error
            late = now - deadline
            # a row per slot; a late wake-up may catch up, but never more than a small burst
            due = (now - start) // slot + 1
            credit = min(credit + due - j, BURST_ROWS)
            j = due
            last_q = self._record_period(rec, (now - start) // period, last_q, late, stats.play)
            if t_play is None:
                play = -1
                floor_play, target = 0, lead_rows
            else:
                play = self._play_estimate(now, t_play)
                stats.play = play
                tick = (now - t_play) // period
                if 0 <= tick < len(self._lead) and nxt < n:  # the lead ends with the table
                    self._lead[tick] = nxt - play - 1
                self._check_underrun(t_play, play, nxt)
                nxt = self._resend_point(t_play, play, nxt)
                by_clock = (now - t_play) // period - 1
                floor_play = max(self._reported_play(t_play, max(play, 0)),
                                 by_clock - UNDERRUN_MARGIN_ROWS, 0)
                target = play + 1 + lead_rows
            stats.play, stats.nxt = play, nxt
            # the rows of this slot's credit, bound by the lead, the ring as last reported, the table
            burst = max(0, min(credit, n - nxt, target - nxt, ring - (nxt - floor_play)))
            nxt = self._send_rows(sent, nxt, burst, now)
            credit -= burst
            stats.nxt = nxt
            if burst:
                rec.last_index = nxt - 1
                if t_play is not None:
                    stats.refills += 1
            if t_play is None and nxt >= min(lead_rows, n):
                t_play = self.play_sent_ns = self._send((self._play,), 0,
                                                        self._phase((self._play,), 1))
                sent = self._phase(rows, 2 * n + 16)  # resends included
            elif nxt >= n and t_play is not None:
                # the LAST row played: STATUS says so, or the host clock is well past its tick
                if self._last_played(t_play, play) or (now - t_play) // period - 1 >= n + end_rows:
                    return StopCause.END_OF_TABLE

    def _last_played(self, t_play: int, play: int) -> bool:
        """Whether a STATUS after PLAY shows the LAST row played (the play index past it, in a
        BUFFER or a CLOCK page)."""
        n, reader = self.n, self._reader
        buf, clock = reader.buffer, reader.clock  # CLOCK's seq is the play index in buffered mode
        positions = [(buf[0].play, buf[1])] if buf is not None else []
        positions += [(clock[0].seq, clock[1])] if clock is not None else []
        return any(t_page > t_play and _wrap16(at, max(play, 0)) >= n for at, t_page in positions)

    def _check_underrun(self, t_play: int, play: int, nxt: int) -> None:
        """Raise FirmwareError when the ring ran dry (STATUS, or the clock past the rows sent)."""
        reader = self._reader
        said = reader.underrun_ns is not None and reader.underrun_ns > t_play
        if nxt >= self.n and not said:
            return  # after LAST the ring stops playing by design
        if not said and play - nxt < UNDERRUN_MARGIN_ROWS:
            return
        row = min(nxt, self.n - 1)
        self._stats.underrun_row = row
        late = self._late_record()
        worst_ms = float(late.max(initial=0)) / 1e6
        # the ring drains while the host stalls: the stalls of the last second had to be covered
        recent = late[-int(self.rate_hz):]
        stalled_ms = float(recent[recent > self.period_ns].sum()) / 1e6
        need_ms = max(math.ceil((stalled_ms + STATUS_PERIOD_MS * 2) / 10.0) * 10,
                      self.lead_target_ms + 10)
        ring_ms = (self.ring_rows - 1) * 1000.0 / self.rate_hz
        fits = (f"--lead-ms {need_ms:g}" if need_ms <= ring_ms else
                f"more than the ring's {self.ring_rows} rows ({ring_ms:.0f} ms) hold: a firmware "
                "built with a larger OMNI_BUFFER_ROWS, or a lower rate")
        raise FirmwareError(
            f"underrun at row {row}: the firmware's ring ran dry (the host stalled {stalled_ms:.0f} ms "
            f"in the last second, {worst_ms:.0f} ms at once; lead {self.lead_target_ms:g} ms); a "
            f"lead of about {need_ms:g} ms would have covered it ({fits}); the firmware ramped "
            "to zero")

    def _resend_point(self, t_play: int, play: int, nxt: int) -> int:
        """Rows a BUFFER page shows missing at the queue's head, still ahead: send again from there."""
        page = self._reader.buffer
        if page is None or page[1] <= t_play:
            return nxt
        buf, t_page = page
        page_play = _wrap16(buf.play, max(play, 0))
        if (t_page - t_play) // self.period_ns - page_play > self._status_rows:
            return nxt  # a page that waited (a stall on either side): not news about the queue
        head = page_play + buf.level
        if head >= nxt or head <= play + 1 or head < 0:
            return nxt
        if self._sent_ns[head] > t_page - RESEND_AGE_NS:
            return nxt  # sent too recently to be in that page
        self._stats.resends += nxt - head
        return head

    def _report(self, result: StreamResult) -> BufferedReport:
        lead = self._lead[self._lead >= 0]
        lead_ms = lead.astype(np.float64) * 1000.0 / self.rate_hz
        late = self._late_record()
        stalls = late[late > self.period_ns]
        summary = self._reader.summary()
        underrun = self._stats.underrun_row is not None
        return BufferedReport(
            lead_target_ms=self.lead_target_ms, ring_rows=self.ring_rows,
            lead_min_ms=float(lead_ms.min()) if lead_ms.size else 0.0,
            lead_p1_ms=float(np.percentile(lead_ms, 1)) if lead_ms.size else 0.0,
            lead_median_ms=float(np.median(lead_ms)) if lead_ms.size else 0.0,
            refills=int(self._stats.refills), resends=int(self._stats.resends),
            holes=summary.holes, underruns=max(summary.underruns, int(underrun)),
            late_max_ms=float(late.max(initial=0)) / 1e6,
            stalls=int(stalls.size), stalled_ms=float(stalls.sum()) / 1e6,
            underrun_row=self._stats.underrun_row, rows_sent=int(self._stats.nxt),
            queued_at_stop=max(0, int(self._stats.nxt) - int(self._stats.play) - 1))
