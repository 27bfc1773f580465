"""Segments mode, host side: every scheduling decision, in firmware ticks, from the STATUS pages.

The sender (:mod:`streamer.segplay`) wakes up, asks this module, indexes precomputed frames and
sends; what to send and when is decided here and nowhere else:

* :class:`PlayPosition`: where the firmware plays.  The highest play index a BUFFER or CLOCK page
  showed after PLAY (a lower bound: the firmware had reached it when it sent the page),
  extrapolated at the nominal period from the arrival of the page that first showed it, once
  the index has moved (before that the firmware has not started: on a slow link PLAY may still
  be in flight behind the first pieces).  ``estimate(now)`` counts the lead from it;
  ``lower_bound(now)`` (the estimate less a margin for the firmware's clock error) is what the
  ring's room is judged by.
* :meth:`SegmentSchedule.may_send`: the next piece (send order: by start tick, then wheel) goes
  once its start is within the lead of the estimate and the ring takes it: the lower bound has
  reached its ``ring_free`` (PROTOCOL.md 5.8), so a piece is never sent for a slot still in use.
* :meth:`SegmentSchedule.hole`: a BUFFER page whose coverage (``play + level``: the ticks every
  wheel has without a gap) stops short of what every wheel was sent names a hole: the pieces
  starting there (or covering the play index, when a wheel holds now) are sent again if they went well before the page came (the link's queue, its
  round trip as PLAY measured it, and a STATUS period) and some of their ticks are still ahead
  (:meth:`SegmentSchedule.resend_ok`).
* :meth:`SegmentSchedule.dry`: the estimate past every wheel's pieces sent (an underrun by the
  host's own count; the firmware's UNDERRUN page is the other word for it).
* :meth:`SegmentSchedule.end_due`: SEGMENT_END after the last piece, ``END_SENDS`` times
  ``END_REPEAT_NS`` apart (a lost one would end the table in an underrun);
* :meth:`SegmentSchedule.end_confirmed`, :meth:`SegmentSchedule.overdue`: the end is played when
  a page shows the play index at the table's end; the firmware is overdue when its index has not
  moved for ``STALL_NS`` while it should (or it has not started ``START_WAIT_NS`` after PLAY).

A firmware clock model (host time <-> firmware tick, fitted from CLOCK pages) replaces
:class:`PlayPosition`'s two methods; nothing else here reads the host's clock.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Any

import numpy as np

from firmware_protocol.segstream import SegmentStream

from .ahead import wrap16

MARGIN_TICKS = 2          # the lower bound: this many ticks below the estimate,
CLOCK_SLACK = 64          # and one more per this many extrapolated (a 1.5 % slow firmware clock)
RESEND_AGE_NS = 20_000_000  # a piece sent this long (plus the link's queue) before a page is in it
UNDERRUN_MARGIN_TICKS = 3   # the estimate this far past every wheel's pieces sent = an underrun
STALL_NS = 250_000_000      # a play index that has not moved for this long (or twice the lead)
START_WAIT_NS = 2_000_000_000  # from PLAY to the first page showing the firmware playing
PLAY_REPEAT_NS = 100_000_000   # PLAY again this often (plus the link's queue) until it plays
END_REPEAT_NS = 50_000_000     # SEGMENT_END again this often (a lost one would end the table
END_SENDS = 3                  # in an underrun), this many times in all


def page_play(page: Any) -> int:
    """The play index (mod 65536) a BUFFER (``play``) or CLOCK (``seq``) page carries."""
    return int(page.play if hasattr(page, "play") else page.seq)


class PlayPosition:
    """The firmware's play index (ticks from the table's row 0) as the host knows it."""

    def __init__(self, period_ns: int, rows: int) -> None:
        self.period_ns, self.rows = int(period_ns), int(rows)
        self.t_play: int | None = None  # when PLAY was sent (None: not yet)
        self.play = 0                   # the highest index a page after PLAY showed
        self.seen_ns = 0                # the arrival of the page that first showed it
        self.moving = False             # a page showed the index past 0: the firmware plays
        self.round_trip_ns = 0          # PLAY to the first page showing it played (link both ways)

    def started(self, t_play_ns: int) -> None:
        if self.t_play is None:
            self.t_play = self.seen_ns = t_play_ns

    def observe(self, stamped: tuple[Any, int] | None) -> None:
        """Take a (page, arrival) of the STATUS reader, if it came after PLAY."""
        if stamped is None or self.t_play is None or stamped[1] <= self.t_play:
            return
        at = wrap16(page_play(stamped[0]), self.play)
        if at > self.play:
            if not self.moving:
                self.round_trip_ns = stamped[1] - self.t_play
            self.play, self.seen_ns, self.moving = at, stamped[1], True

    def estimate(self, now_ns: int) -> int:
        """The index the firmware plays now (the table's end at most)."""
        if not self.moving:
            return self.play
        return min(self.rows, self.play + (now_ns - self.seen_ns) // self.period_ns)

    def lower_bound(self, now_ns: int) -> int:
        """An index the firmware has surely reached by now."""
        if not self.moving:
            return self.play
        ahead = (now_ns - self.seen_ns) // self.period_ns
        return min(self.rows, self.play + max(0, ahead - MARGIN_TICKS - ahead // CLOCK_SLACK))


class SegmentSchedule:
    """The decisions of one segments stream (see the module docstring); ``lead_ticks`` how far
    ahead of the play index pieces go, ``link_delay_ns`` how long the link may queue a burst."""

    def __init__(self, stream: SegmentStream, period_ns: int, lead_ticks: int,
                 link_delay_ns: int = 0) -> None:
        self.stream, self.rows = stream, stream.rows
        self.lead_ticks = max(1, int(lead_ticks))
        self.position = PlayPosition(period_ns, stream.rows)
        self.resend_age_ns = RESEND_AGE_NS + int(link_delay_ns)
        self.play_repeat_ns = PLAY_REPEAT_NS + int(link_delay_ns)
        # a host that stalls within its lead is no fault of the firmware's (a dry run's lead: 1 s)
        self.stall_ns = max(STALL_NS, 2 * self.lead_ticks * int(period_ns)) + int(link_delay_ns)
        self.sent_ns = np.zeros(max(1, stream.pieces), dtype=np.int64)  # last send of each piece
        self.cover_min, self.cover_max = _covers(stream)
        self._by_wheel = _by_wheel(stream)
        self.fill = self._fill()

    def _fill(self) -> int:
        """The pieces sent before PLAY: those the empty rings take whose start is within the lead."""
        s, k = self.stream, 0
        while k < s.pieces and s.ring_free[k] == 0 and s.start[k] < self.lead_ticks:
            k += 1
        return k

    def may_send(self, i: int, now_ns: int) -> bool:
        """Whether piece ``i`` (the next one) may go now."""
        s, pos = self.stream, self.position
        if pos.t_play is None:
            return i < self.fill
        return s.ring_free[i] <= pos.lower_bound(now_ns) and s.start[i] < pos.estimate(now_ns) + self.lead_ticks

    def hole(self, stamped: tuple[Any, int] | None, after_ns: int, sent: int) -> tuple[int, ...]:
        """The pieces a BUFFER page arrived after ``after_ns`` shows missing, when every wheel was
        sent pieces past where its coverage stops (``sent`` pieces so far): those starting there,
        or, where it stops at the play index (a wheel holds now), those covering that tick."""
        if stamped is None or stamped[1] <= after_ns or not self.position.moving:
            return ()  # before the firmware plays, the link's round trip is not known yet
        page = stamped[0]
        play = wrap16(page.play, self.position.play)
        head = play + int(page.level)
        if not 0 <= head < min(self.rows, int(self.cover_min[sent])):
            return ()
        found = []
        for starts, index in self._by_wheel:
            j = bisect_right(starts, head) - 1
            if j >= 0 and (starts[j] == head or head == play):
                found.append(index[j])
        return tuple(found)

    def resend_ok(self, i: int, t_page_ns: int, now_ns: int) -> bool:
        """Whether piece ``i``, missing from a page that arrived at ``t_page_ns``, goes again:
        sent before that page by more than the link's queue and a STATUS period, some of its
        ticks still ahead, and the ring has room for it."""
        s, pos = self.stream, self.position
        sent = int(self.sent_ns[i])
        return (0 < sent < t_page_ns - self.resend_age_ns - pos.round_trip_ns
                and s.start[i] + s.length[i] > pos.estimate(now_ns)
                and s.ring_free[i] <= pos.lower_bound(now_ns))

    def dry(self, sent: int, now_ns: int) -> bool:
        """Whether the firmware's play index is past every wheel's pieces sent (``sent`` pieces)."""
        if self.position.t_play is None or sent >= self.stream.pieces:
            return False
        return self.position.estimate(now_ns) > int(self.cover_max[sent]) + UNDERRUN_MARGIN_TICKS

    def end_due(self, sent: int, end_sends: int, last_end_ns: int, now_ns: int) -> bool:
        """Whether SEGMENT_END goes now: the last piece sent, the last copy long enough ago."""
        if sent < self.stream.pieces or self.position.t_play is None or end_sends >= END_SENDS:
            return False
        return end_sends == 0 or now_ns - last_end_ns > END_REPEAT_NS

    def end_confirmed(self) -> bool:
        return self.position.play >= self.rows

    def overdue(self, now_ns: int) -> str | None:
        """Why the firmware's play index is late (it should move and does not), or None."""
        pos = self.position
        if pos.t_play is None or pos.play >= self.rows:
            return None
        if not pos.moving:
            if now_ns - pos.t_play > START_WAIT_NS:
                return f"it has not started playing {(now_ns - pos.t_play) / 1e6:.0f} ms after PLAY"
            return None
        if now_ns - pos.seen_ns > self.stall_ns + pos.round_trip_ns:
            return (f"its play index has stayed at tick {pos.play} for "
                    f"{(now_ns - pos.seen_ns) / 1e6:.0f} ms")
        return None

    def level_ticks(self, stamped: tuple[Any, int]) -> int | None:
        """A BUFFER page's level, when it is the lead (not cut by the table's end)."""
        page = stamped[0]
        play = wrap16(page.play, self.position.play)
        if not self.position.moving or play + int(page.level) >= self.rows:
            return None
        return int(page.level)


def _by_wheel(stream: SegmentStream) -> list[tuple[list[int], list[int]]]:
    """Per wheel: its pieces' start ticks, in order, and their indices in send order."""
    wheels: list[tuple[list[int], list[int]]] = [([], []) for _ in range(max(stream.wheel, default=0) + 1)]
    for i, (w, start) in enumerate(zip(stream.wheel, stream.start)):
        wheels[w][0].append(start)
        wheels[w][1].append(i)
    return wheels


def _covers(stream: SegmentStream) -> tuple[np.ndarray, np.ndarray]:
    """After the first k pieces (send order) were sent, k = 0..pieces: the least and the most,
    over the wheels, of the tick each wheel's pieces reach."""
    wheels = max(stream.wheel, default=0) + 1
    reach = np.zeros(wheels, dtype=np.int64)
    low = np.zeros(stream.pieces + 1, dtype=np.int64)
    high = np.zeros(stream.pieces + 1, dtype=np.int64)
    for k in range(stream.pieces):
        w = stream.wheel[k]
        reach[w] = max(int(reach[w]), stream.start[k] + stream.length[k])
        low[k + 1], high[k + 1] = reach.min(), reach.max()
    return low, high
