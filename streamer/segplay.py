"""Segments playback, host side: a table's pieces queued ahead, the firmware's clock plays them.

After the handshake agreed on mode SEGMENTS (``firmware_protocol/PROTOCOL.md`` section 5.8),
the firmware keeps a ring of pieces per wheel and plays tick k of the table at its own tick k
after PLAY, each wheel evaluating the piece that covers it.  This sender:

* has every frame before the first one goes: the pieces (:mod:`streamer.segplan`: fitted and
  encoded for the link before the link opened), CLEAR, PLAY, SEGMENT_END and the STOPs; a
  wake-up only asks :mod:`streamer.segschedule` (every scheduling decision is there), indexes
  and sends;
* sends CLEAR(0), the pieces the empty rings take within the lead, then PLAY, and keeps the
  lead: a wake-up per period sends what is due, at most ``BURST_PIECES`` pieces (a piece
  covers hundreds of ticks: the pieces' load is a fraction of the rows'), never one the ring
  has no room for;
* sends again the pieces a BUFFER page shows missing while some of their ticks are ahead, and
  PLAY again while the firmware has not started;
* sends SEGMENT_END after the last piece (and two copies), waits for a page showing the end
  played, then STOP reason 0;
* stops at once on a stop request (signal, error): STOP, and the firmware discards every ring
  and ramps out from its own output (:class:`~streamer.ahead.AheadSender`);
* an underrun (the firmware's UNDERRUN, or the play index past every wheel's pieces sent) or a
  firmware that stops playing is a :class:`~streamer.errors.FirmwareError`: exit 1 naming it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

import firmware_protocol as fp
from firmware_protocol.definition import STATUS_PERIOD_MS

from .ahead import AheadSender
from .errors import FirmwareError
from .loop import PhaseRecord, StreamResult
from .protocols.base import Tick
from .safestop import StopCause
from .segplan import SegmentPlan
from .segschedule import SegmentSchedule
from .statusreader import StatusReader
from .transport.base import Transport

BURST_PIECES = 2     # most pieces one wake-up sends (a late one catches up by this many)
WAIT_S = 3.0         # room in the per-period record for the start and the end waits


@dataclass(frozen=True)
class SegmentReport:
    """Statistics of one segments stream (ms, ticks, pieces)."""

    plan_line: str
    lead_target_ms: float
    ring_pieces: int
    ring_lead_ms: float
    level_min_ms: float
    level_p1_ms: float
    level_median_ms: float
    level_samples: int
    pieces: int
    sent: int
    resends: int
    play_sends: int
    end_sends: int
    holes: int
    underruns: int
    refused: int
    skipped: int
    late_max_ms: float
    stalls: int
    stalled_ms: float
    underrun_tick: int | None
    played: int          # the table tick the firmware played last (as the host knows it)
    queued_at_stop: int  # ticks every wheel held ahead of the play index when the STOP went
    last_confirmed: bool = False  # a page after SEGMENT_END showed the table's end played
    end_what = "the table's end (SEGMENT_END)"  # what the verdict names when it was not confirmed

    def lines(self) -> list[str]:
        absorbed = ("the lead did not cover it" if self.underruns else "absorbed by the lead")
        covered = (f"the firmware covered min {self.level_min_ms:.1f} ms, p1 {self.level_p1_ms:.1f} "
                   f"ms, median {self.level_median_ms:.1f} ms ahead" if self.level_samples else
                   "the firmware had every tick to the table's end at each of its pages")
        return [
            self.plan_line,
            f"segment lead   target {self.lead_target_ms:g} ms, rings of {self.ring_pieces} pieces a "
            f"wheel (at least {self.ring_lead_ms:.0f} ms ahead at the tightest stretch); {covered}",
            f"pieces         sent {self.sent} / {self.pieces}, resends {self.resends}, PLAY x"
            f"{self.play_sends}, SEGMENT_END x{self.end_sends}; firmware-reported holes {self.holes}, "
            f"underruns {self.underruns}, pieces refused or broken {self.refused}, skipped {self.skipped}; "
            f"the end {'confirmed' if self.last_confirmed else 'not confirmed'} played",
            f"host late      longest {self.late_max_ms:.1f} ms; {self.stalls} stalls over one "
            f"period ({self.stalled_ms:.1f} ms in all), {absorbed}",
        ]


@dataclass
class _Counts:
    """The sender's running counts (one object, updated in place)."""

    nxt: int = 0            # the next piece to send (= pieces sent)
    resends: int = 0
    play_sends: int = 0
    end_sends: int = 0
    t_clear: int = 0
    t_play: int | None = None
    t_control: int = 0      # the last PLAY sent
    t_end: int = 0          # the last SEGMENT_END sent
    underrun_tick: int | None = None
    levels: int = 0         # entries of the level record
    page: Any = None        # the BUFFER page looked at last
    confirmed: bool = False  # a page after SEGMENT_END showed the table's end played


class SegmentStreamer(AheadSender[SegmentReport]):
    """Plays a table as segments on ``transport``, reading STATUS from ``reader``."""

    def __init__(self, transport: Transport, adapter: Any, reader: StatusReader, plan: SegmentPlan, *,
                 rate_hz: float, lead_ms: float, refill_slots: int = 1,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 sleep_s: Callable[[float], None] = time.sleep,
                 phases: list[tuple[Sequence[Tick], PhaseRecord]] | None = None) -> None:
        stream, rate = plan.stream, float(rate_hz)
        self.plan, self.lead_target_ms = plan, float(lead_ms)
        lead_ticks = max(1, int(math.ceil(lead_ms * rate / 1000.0)))
        periods = stream.rows + 2 * lead_ticks + int(WAIT_S * rate) + 16
        super().__init__(transport, adapter, reader, rate_hz=rate, rows=stream.rows, periods=periods,
                         slots_per_period=refill_slots, clock_ns=clock_ns, sleep_s=sleep_s,
                         phases=phases)
        self._schedule = SegmentSchedule(stream, self.period_ns, lead_ticks, _link_delay_ns(plan))
        # one sequence of ticks: the pieces, then CLEAR, PLAY and SEGMENT_END (the log follows it)
        self._ticks: list[Tick] = [*stream.frames, adapter.control_tick(fp.ControlClear(0)),
                                   adapter.control_tick(fp.ControlPlay()), stream.end]
        self._clear, self._play, self._end = stream.pieces, stream.pieces + 1, stream.pieces + 2
        self._levels = np.zeros(periods // max(1, int(STATUS_PERIOD_MS * rate / 1000)) + 64, np.int64)
        self._stats = _Counts()

    @property
    def play_sent_ns(self) -> int | None:
        """When the first PLAY went out (the firmware's tick 0 follows), or None."""
        return self._stats.t_play

    def _begin(self) -> None:
        self._stats = _Counts()
        self._schedule = SegmentSchedule(self.plan.stream, self.period_ns, self._schedule.lead_ticks,
                                         _link_delay_ns(self.plan))

    # ------------------------------------------------------------------ the wake-ups

    def _stream(self, result: StreamResult) -> StopCause:
        reader, stats, pos = self._reader, self._stats, self._schedule.position
        sent = self._phase(self._ticks, 2 * self.plan.stream.pieces + 4 * self._periods // 100 + 64)
        stats.t_clear = self._send(self._ticks, self._clear, sent)
        start = self._clock_ns()
        j, last_q, credit = 0, -1, 0  # next slot, period of the last lateness record, pieces due
        while True:
            deadline = start + j * self.slot_ns
            now = self._wait_until(deadline)
            if self.stop_request is not None:
                return self.stop_request
            if reader.error is not None:
                raise reader.error
            due = (now - start) // self.slot_ns + 1
            credit, j = min(credit + due - j, BURST_PIECES), due
            self._observe()
            last_q = self._record_period(result.table, (now - start) // self.period_ns, last_q,
                                         now - deadline, pos.estimate(now) - 1)
            self._check(now)
            credit = self._resend(sent, credit, now)
            self._refill(sent, credit, now)
            if self._finish(sent, now):
                return StopCause.END_OF_TABLE

    def _observe(self) -> None:
        """The latest pages into the play position; a new BUFFER page's level into the record."""
        reader, sched, stats = self._reader, self._schedule, self._stats
        sched.position.observe(reader.buffer)
        sched.position.observe(reader.clock)
        page = reader.buffer
        if page is not None and page is not stats.page and stats.t_play is not None and page[1] > stats.t_play:
            level = sched.level_ticks(page)
            if level is not None and stats.levels < len(self._levels):
                self._levels[stats.levels] = level
                stats.levels += 1

    def _check(self, now: int) -> None:
        """Raise FirmwareError for an underrun or a firmware that does not play on."""
        reader, sched, stats = self._reader, self._schedule, self._stats
        if stats.t_play is None:
            return
        said = reader.underrun_ns is not None and reader.underrun_ns > stats.t_play
        if said or sched.dry(stats.nxt, now):
            stats.underrun_tick = (sched.position.play if said
                                   else int(sched.cover_max[stats.nxt]))
            raise FirmwareError(self._underrun_text(stats.underrun_tick))
        late = sched.overdue(now)
        if late is not None:
            raise FirmwareError(f"the firmware does not play the segments on: {late} (the table "
                                f"ends at tick {self.n}); STOP sent")

    def _played(self) -> int | None:
        """The play index a page after PLAY showed last (for a fault's line)."""
        return self._schedule.position.play

    def _underrun_text(self, tick: int) -> str:
        late = self._late_record()
        recent = late[-int(self.rate_hz):]
        stalled_ms = float(recent[recent > self.period_ns].sum()) / 1e6
        worst_ms = float(late.max(initial=0)) / 1e6
        need_ms = max(math.ceil((stalled_ms + 2 * STATUS_PERIOD_MS) / 10.0) * 10, self.lead_target_ms + 10)
        return (f"underrun at tick {tick} ({tick / self.rate_hz:.3f} s into the table): every wheel's ring "
                f"of pieces ran dry (the host stalled {stalled_ms:.0f} ms in the last second, "
                f"{worst_ms:.0f} ms at once; lead {self.lead_target_ms:g} ms); a lead of about "
                f"{need_ms:g} ms would have covered it (--lead-ms {need_ms:g}); the firmware ramped to zero")

    def _send_piece(self, sent: PhaseRecord, i: int) -> None:
        self._schedule.sent_ns[i] = self._send(self._ticks, i, sent)

    def _resend(self, sent: PhaseRecord, credit: int, now: int) -> int:
        """The pieces a new BUFFER page shows missing, again; returns the credit left."""
        stats, sched = self._stats, self._schedule
        page = self._reader.buffer
        if credit <= 0 or page is None or page is stats.page:
            return credit
        stats.page = page
        for i in sched.hole(page, stats.t_clear, stats.nxt):
            if credit > 0 and sched.resend_ok(i, page[1], now):
                self._send_piece(sent, i)
                stats.resends += 1
                credit -= 1
        return credit

    def _refill(self, sent: PhaseRecord, credit: int, now: int) -> None:
        """The next pieces the schedule allows (``credit`` at most); PLAY after the first fill,
        and again while the firmware has not started."""
        stats, sched = self._stats, self._schedule
        pieces = self.plan.stream.pieces
        while credit > 0 and stats.nxt < pieces and sched.may_send(stats.nxt, now):
            self._send_piece(sent, stats.nxt)
            stats.nxt += 1
            credit -= 1
        if stats.t_play is None and stats.nxt >= sched.fill and self._counts_ready(now, stats.t_clear):
            stats.t_play = stats.t_control = self._send(self._ticks, self._play, sent)
            sched.position.started(stats.t_play)
            stats.play_sends += 1
        elif (stats.t_play is not None and not sched.position.moving
              and now - stats.t_control > sched.play_repeat_ns):
            stats.t_control = self._send(self._ticks, self._play, sent)
            stats.play_sends += 1

    def _finish(self, sent: PhaseRecord, now: int) -> bool:
        """After the last piece: SEGMENT_END (and its copies); True once a page shows the end
        played."""
        stats, sched = self._stats, self._schedule
        if sched.end_due(stats.nxt, stats.end_sends, stats.t_end, now):
            stats.t_end = self._send(self._ticks, self._end, sent)
            stats.end_sends += 1
        stats.confirmed = stats.end_sends > 0 and sched.end_confirmed()
        return stats.confirmed

    # ------------------------------------------------------------------ report

    def _report(self, result: StreamResult) -> SegmentReport:
        stats, sched, reader = self._stats, self._schedule, self._reader
        levels = self._levels[:stats.levels].astype(np.float64) * 1000.0 / self.rate_hz
        late, stalls = self._late_record(), self._stalls()
        summary = reader.summary()
        pieces, first = (reader.pieces[0] if reader.pieces else None), reader.first_pieces
        stop_ns = int(result.stop.sent_ns[0]) if result.stop.count else self._clock_ns()
        played = min(sched.position.estimate(stop_ns), self.n) - 1

        def since(field: str) -> int:
            return 0 if pieces is None else (getattr(pieces, field) - getattr(first, field)) % 65536

        return SegmentReport(
            plan_line=self.plan.line(), lead_target_ms=self.lead_target_ms,
            ring_pieces=self.plan.stream.ring_pieces,
            ring_lead_ms=self.plan.ring_lead_ticks * 1000.0 / self.rate_hz,
            level_min_ms=float(levels.min()) if levels.size else 0.0,
            level_p1_ms=float(np.percentile(levels, 1)) if levels.size else 0.0,
            level_median_ms=float(np.median(levels)) if levels.size else 0.0,
            level_samples=int(levels.size),
            pieces=self.plan.stream.pieces, sent=stats.nxt, resends=stats.resends,
            play_sends=stats.play_sends, end_sends=stats.end_sends, holes=summary.holes,
            underruns=max(summary.underruns, int(stats.underrun_tick is not None)),
            refused=since("refused"), skipped=since("skipped"),
            late_max_ms=float(late.max(initial=0)) / 1e6, stalls=int(stalls.size),
            stalled_ms=float(stalls.sum()) / 1e6, underrun_tick=stats.underrun_tick, played=played,
            queued_at_stop=max(0, int(sched.cover_min[stats.nxt]) - played - 1),
            last_confirmed=stats.confirmed)


def _link_delay_ns(plan: SegmentPlan) -> int:
    """How long the link may take to carry the busiest window's pieces (0: its rate unknown)."""
    if plan.load is None:
        return 0
    window_s = plan.load.window_ticks / plan.rate_hz
    return int(plan.load.peak.load * window_s * 1e9)
