"""Buffered playback, host side: send the table ahead, the firmware's clock plays it.

After the handshake agreed on buffered mode, the firmware keeps a ring of
``ring_rows`` rows indexed by seq and plays row k at its own tick k after PLAY
(``firmware_protocol/PROTOCOL.md`` section 5.6).  Everything this scheduler decides
is in the firmware's ticks (:class:`~streamer.playhead.PlayHead`, on the session's
:class:`~streamer.fwclock.FirmwareClock`), never on the host's clock alone:

* sends CLEAR(0), then queues rows (the adapter's precomputed QUEUE ticks, only
  indexed here) at one row per slot, ``REFILL_ROWS_PER_TICK`` slots per period: a
  wake-up sends the rows of the slots since the last one, at most ``BURST_ROWS``,
  so a refill is a small burst, spread over the period, and the average stays
  the bus load ``python -m firmware_protocol busload`` shows for buffered mode;
* sends PLAY once the lead (``lead_ms``) is in the ring and the firmware's counters
  of the session have come (the baseline of what it will say it applied), then keeps
  the lead: rows up to the row the firmware plays now (its clock) + the lead, and
  never a row beyond the ring as seen from the last reported play index (so it is
  never rejected);
* resends rows a BUFFER page shows missing at the head of the queue while they
  are still ahead of the play index (a page that waited on its way is no news);
* stops at once: a stop request (signal, error, a fault the STATUS reader saw:
  restart, silence, trip) sends STOP now, and the firmware discards its queue and
  ramps from its current output; the lead never delays it.  At the end of the
  table it waits for a STATUS page showing the LAST row played (bounded: the
  firmware's ticks past the LAST row's, and silence), then sends STOP reason 0;
* an underrun (STATUS says so) is a :class:`~streamer.errors.FirmwareError`: STOP
  (fault) at once, exit 1 naming the row and the lead that would have covered it.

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

from .ahead import AheadSender, wrap16
from .bufferedreport import BufferedReport, lead_report, underrun_error
from .defaults import DEFAULT_LEAD_MS
from .errors import FirmwareError
from .firmwarewatch import SessionWatch
from .loop import PhaseRecord, StreamResult
from .playhead import PlayHead
from .protocols.base import Tick
from .safestop import StopCause
from .statusreader import StatusReader
from .transport.base import Transport

__all__ = ["BufferedReport", "BufferedStreamer", "DEFAULT_LEAD_MS"]

RESEND_AGE_NS = 20_000_000  # a row sent this long before a BUFFER page must be in it
END_WAIT_S = 0.25           # room in the records for the wait after the LAST row
BURST_ROWS = REFILL_BURST_ROWS  # most rows one wake-up sends (a late one catches up; PROTOCOL.md 5.7)
CONFIRM_MS = 50             # the firmware's ticks past PLAY (or LAST) by which a page must show it,
                            # at least (the silence window, when longer)
LAST_WAIT_S = 1.0           # and pages that arrived this long past the LAST row's time without it
LAST_BACKSTOP_S = 10.0      # the host's own bound past that, whatever was read (a reader that
                            # never catches up; the silence watch ends a firmware that went quiet)


@dataclass
class _Counts:
    """The sender's running counts (one object, updated in place)."""

    refills: int = 0
    resends: int = 0
    underrun_row: int | None = None
    play: int = -1   # the firmware's play index as last estimated
    nxt: int = 0     # the next row to queue (= rows sent)
    confirmed: bool = False  # the LAST row confirmed played


class BufferedStreamer(AheadSender[BufferedReport]):
    """Plays a table in buffered mode on ``transport``, reading STATUS from ``reader`` (whose
    ``watch`` holds the session's clock and counts)."""

    def __init__(self, transport: Transport, adapter: Any, reader: StatusReader, *,
                 rate_hz: float, lead_ms: float = DEFAULT_LEAD_MS, ring_rows: int = fp.BUFFER_ROWS,
                 refill_rows: int = REFILL_ROWS_PER_TICK,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 sleep_s: Callable[[float], None] = time.sleep,
                 phases: list[tuple[Sequence[Tick], PhaseRecord]] | None = None) -> None:
        """``phases``: the list each send is recorded in (:class:`~streamer.ahead.AheadSender`)."""
        assert reader.watch is not None, "buffered playback needs the session's watch"
        self._watch: SessionWatch = reader.watch
        self._rows: Sequence[Tick] = adapter.queued_table_ticks()
        n, rate = len(self._rows), float(rate_hz)
        self.ring_rows = int(ring_rows)
        # never more than the ring holds; a row short of it so a late STATUS cannot make us overrun
        self.lead_rows = max(1, min(int(math.ceil(lead_ms * rate / 1000.0)), self.ring_rows - 1))
        self.lead_target_ms = lead_ms
        self._status_rows = max(1, int(STATUS_PERIOD_MS * rate / 1000))
        # the firmware's ticks by which a page must show PLAY (or LAST) taken: CONFIRM_MS, or the
        # session's silence window where that is longer (an emulator or a dry run's simulated
        # firmware on a loaded host runs the ticks it missed before it reads the frames that came)
        silence_ms = (self._watch.expect.silence_ns or 0) / 1e6
        self._confirm_ticks = max(2, int(max(CONFIRM_MS, silence_ms) * rate / 1000))
        periods = n + 2 * self.lead_rows + int(END_WAIT_S * rate) + 16
        super().__init__(transport, adapter, reader, rate_hz=rate, rows=n, periods=periods,
                         slots_per_period=refill_rows, clock_ns=clock_ns, sleep_s=sleep_s,
                         phases=phases)
        self._clear = adapter.control_tick(fp.ControlClear(0))
        self._play = adapter.control_tick(fp.ControlPlay())
        self._lead = np.full(periods, -1, dtype=np.int64)   # rows queued ahead, per row playing
        self._sent_ns = np.zeros(max(self.n, 1), dtype=np.int64)  # last send time of each row
        self._stats = _Counts()
        self.head = PlayHead(self._watch, reader, self.period_ns)
        self._watch.end_position = self.n
        self.play_sent_ns: int | None = None   # when PLAY went out (the firmware's row 0 follows)

    def _begin(self) -> None:
        self._stats = _Counts()
        self.head = PlayHead(self._watch, self._reader, self.period_ns)

    def _send_rows(self, sent: PhaseRecord, nxt: int, count: int, now: int) -> int:
        """Queue ``count`` rows from ``nxt`` (each recorded with its send time); the next row."""
        for row in range(nxt, nxt + count):
            self._send(self._rows, row, sent)
            self._sent_ns[row] = now
        return nxt + count

    def _stream(self, result: StreamResult) -> StopCause:
        rows, n, rec, stats, head = self._rows, self.n, result.table, self._stats, self.head
        self._send((self._clear,), 0, self._phase((self._clear,), 1))
        sent = self._phase(rows, self.lead_rows)  # the rows before PLAY, then the rest after it
        start = self._clock_ns()
        j, last_q, credit = 0, -1, 0  # next slot, period of the last lateness record, rows allowed
        while True:
            deadline = start + j * self.slot_ns
            now = self._wait_until(deadline)
            if self.stop_request is not None:
                return self.stop_request
            self._check_firmware()
            # a row per slot; a late wake-up may catch up, but never more than a small burst
            due = (now - start) // self.slot_ns + 1
            credit, j = min(credit + due - j, BURST_ROWS), due
            last_q = self._record_period(rec, (now - start) // self.period_ns, last_q, now - deadline,
                                         stats.play)
            floor_play, target = self._targets(now)
            # the rows of this slot's credit, bound by the lead, the ring as last reported, the table
            burst = max(0, min(credit, n - stats.nxt, target - stats.nxt,
                               self.ring_rows - (stats.nxt - floor_play)))
            stats.nxt = self._send_rows(sent, stats.nxt, burst, now)
            credit -= burst
            if burst:
                rec.last_index = stats.nxt - 1
                stats.refills += head.t_play is not None
            if head.t_play is None and self._may_play(now, start):
                self.play_sent_ns = self._send((self._play,), 0, self._phase((self._play,), 1))
                head.started(self.play_sent_ns)
                sent = self._phase(rows, 2 * n + 16)  # resends included
            elif head.t_play is not None and stats.nxt >= n and self._last_played(now):
                return StopCause.END_OF_TABLE

    def _targets(self, now: int) -> tuple[int, int]:
        """(the play index the ring is counted from, the row to fill up to), after the checks of
        a playing ring: the lead record, an underrun, a start or an end that do not come, resends."""
        stats, head = self._stats, self.head
        if head.t_play is None:
            stats.play = -1
            return 0, self.lead_rows
        play = head.row_at(now)
        stats.play = min(play, self.n - 1)  # past the LAST row the ring holds it (progress, report)
        if 0 <= play < len(self._lead) and stats.nxt < self.n:  # the lead ends with the table
            self._lead[play] = stats.nxt - play - 1
        self._check_underrun(stats.nxt)
        self._check_started()
        stats.nxt = self._resend_point(play, stats.nxt)
        return head.reported(max(play, 0)), play + 1 + self.lead_rows

    def _may_play(self, now: int, start: int) -> bool:
        """PLAY once the lead is queued and the firmware's counters of the session have come (or
        ``BASELINE_WAIT_S`` passed: the verdict then says the counts are not confirmed)."""
        return self._stats.nxt >= min(self.lead_rows, self.n) and self._counts_ready(now, start)

    # ------------------------------------------------------------------ what the firmware says

    def _check_firmware(self) -> None:
        """The link failed, or the STATUS reader saw a restart, silence or a trip: raise it."""
        if self._reader.error is not None:
            raise self._reader.error
        error = self._fault_error()
        if error is not None:
            raise error

    def _reached(self) -> int:
        return self._stats.nxt

    def _played(self) -> int | None:
        return self.head.reported(max(self._stats.play, 0)) if self.head.t_play is not None else 0

    def _check_underrun(self, nxt: int) -> None:
        """Raise the underrun's FirmwareError when the firmware said its ring ran dry."""
        reader, t_play = self._reader, self.head.t_play
        assert t_play is not None
        said = ((reader.underrun_ns is not None and reader.underrun_ns > t_play)
                or self._watch.counters.get("underruns") > 0)
        if not said:
            return
        row = min(max(self.head.reported(max(self._stats.play, 0)), 0), self.n - 1)
        self._stats.underrun_row = row
        raise underrun_error(row, self._late_record(), self.rate_hz, self.period_ns,
                             self.lead_target_ms, self.ring_rows)

    def _check_started(self) -> None:
        """A CLOCK page ``CONFIRM_MS`` of firmware ticks after PLAY that shows the ring at row 0:
        PLAY was lost or refused."""
        head, point = self.head, self._watch.clock_point
        if head.confirmed or head.origin is None or point is None or head.t_play is None:
            return
        tick, seq, state, t_page = point
        # the firmware's ticks (as the clock fit places PLAY among them) and the host's own time
        # both past the window: an early fit off by a few ticks is not a lost PLAY
        waited_ns = self._confirm_ticks * self.period_ns
        if (t_page > head.t_play + waited_ns and tick >= head.origin + self._confirm_ticks
                and seq == 0):
            raise FirmwareError(
                f"the firmware did not start playing: {waited_ns / 1e6:.0f} ms of its ticks after "
                f"PLAY its ring still stands at row 0 (state {_state_name(state)}); PLAY was lost "
                "or refused")

    def _last_played(self, now: int) -> bool:
        """Whether a page after PLAY shows the LAST row played; raises when the firmware's ticks
        (or the host's own bound) passed it without one."""
        head, n = self.head, self.n
        if head.played_past(n - 1, max(self._stats.play, 0)):
            self._stats.confirmed = True
            self._watch.end()
            return True
        point = self._watch.clock_point  # one page: its tick and its play index together
        firmware_past = (point is not None and head.origin is not None and point[3] > (head.t_play or 0)
                         and point[0] >= head.origin + n - 1 + self._confirm_ticks
                         and wrap16(point[1], n) < n)
        # pages that arrived past the deadline and still show no LAST row: evidence, however late
        # this host reads them (a starved reader thread is behind, not a firmware that stopped)
        deadline = head.host_ns_of(n - 1) + LAST_WAIT_S * 1e9
        last_page = self._watch.last_page_ns
        read_past = last_page is not None and last_page > deadline
        if firmware_past or read_past or now > deadline + LAST_BACKSTOP_S * 1e9:
            reached = head.reported(max(self._stats.play, 0))
            raise FirmwareError(
                f"the firmware did not confirm the LAST row played: its play index stands at "
                f"row {reached} of {n} after the LAST row's tick passed (it stopped playing)")
        return False

    def _resend_point(self, play: int, nxt: int) -> int:
        """Rows a BUFFER page shows missing at the queue's head, still ahead: send again from there."""
        page = self._reader.buffer
        if page is None or self.head.t_play is None or page[1] <= self.head.t_play:
            return nxt
        buf, t_page = page
        page_play = wrap16(buf.play, max(play, 0))
        if self.head.page_waited(page_play, t_page, self._status_rows):
            return nxt  # a page that waited (a stall on either side): not news about the queue
        head = page_play + buf.level
        if head >= nxt or head <= play + 1 or head < 0:
            return nxt
        if self._sent_ns[head] > t_page - RESEND_AGE_NS:
            return nxt  # sent too recently to be in that page
        self._stats.resends += nxt - head
        return head

    # ------------------------------------------------------------------ the end

    def _report(self, result: StreamResult) -> BufferedReport:
        lead_min, lead_p1, lead_median = lead_report(self._lead, self.rate_hz)
        late = self._late_record()
        stalls = late[late > self.period_ns]
        counts = self._watch.counters
        underrun = self._stats.underrun_row is not None
        played = self.head.reported(max(self._stats.play, 0)) if self.head.t_play is not None else 0
        return BufferedReport(
            lead_target_ms=self.lead_target_ms, ring_rows=self.ring_rows,
            lead_min_ms=lead_min, lead_p1_ms=lead_p1, lead_median_ms=lead_median,
            refills=int(self._stats.refills), resends=int(self._stats.resends),
            holes=counts.get("holes"), underruns=max(counts.get("underruns"), int(underrun)),
            late_max_ms=float(late.max(initial=0)) / 1e6,
            stalls=int(stalls.size), stalled_ms=float(stalls.sum()) / 1e6,
            underrun_row=self._stats.underrun_row, rows_sent=int(self._stats.nxt),
            queued_at_stop=max(0, int(self._stats.nxt) - int(self._stats.play) - 1),
            last_confirmed=self._stats.confirmed, played=played)


def _state_name(code: int) -> str:
    try:
        return fp.ReceiverState(int(code)).name
    except ValueError:
        return f"state {code}"
