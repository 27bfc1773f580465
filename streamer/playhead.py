"""Where the firmware's ring plays, in its own ticks: what buffered (and segment) playback schedules by.

After PLAY the firmware plays row r at its tick ``origin + r`` (PROTOCOL.md 5.6: the CLOCK
page's seq is the play index at the end of its tick, so ``origin = tick - seq + 1``).  A
:class:`PlayHead` learns ``origin`` from the first CLOCK page that shows the ring playing
(until then it estimates it from the clock model at the moment PLAY was sent: the earliest
the firmware can have started, so the estimate errs towards sending early, never late), and
turns host times into rows with the session's :class:`~streamer.fwclock.FirmwareClock`:

* :meth:`row_at` the row playing at a host time (the refill target and the lead);
* :meth:`host_ns_of` the host time a row plays (the end's deadline);
* :meth:`reported` the play index of the latest page after PLAY (a lower bound: the ring
  never holds a row beyond it, so a row sent within the ring from it is never rejected);
* :meth:`played_past` whether a page after PLAY shows the firmware past a row (LAST played);
* :meth:`page_waited` whether a BUFFER page's play index is older than its arrival says.

Until the first CLOCK page is fitted it falls back to the host's clock at the nominal rate.
"""

from __future__ import annotations

import math
from typing import Any

from .ahead import wrap16
from .firmwarewatch import SessionWatch


class PlayHead:
    """The ring's play position of one session (module docstring); read from the sender's thread."""

    def __init__(self, watch: SessionWatch, reader: Any, period_ns: int) -> None:
        self._watch, self._reader = watch, reader
        self.period_ns = int(period_ns)
        self.t_play: int | None = None      # host time PLAY was sent
        self.origin: float | None = None    # firmware tick of row 0 (estimated until confirmed)
        self.confirmed = False              # origin taken from a CLOCK page of the ring playing
        self._start: int | None = None      # the CLOCK page position at PLAY (rows before it)

    def started(self, t_play_ns: int) -> None:
        """PLAY was sent at ``t_play_ns``: the origin is estimated (the tick after that moment)."""
        self.t_play = t_play_ns
        fit = self._watch.clock.fit
        if fit is not None:
            self.origin = math.floor(fit.tick(t_play_ns)) + 1

    def _update(self) -> None:
        """Take the origin from the first CLOCK page after PLAY that shows the ring playing."""
        if self.confirmed or self.t_play is None:
            return
        point = self._watch.clock_point
        if point is None or point[3] <= self.t_play:
            return
        tick, seq, _state, t_page = point
        position = wrap16(seq, max(0, (t_page - self.t_play) // self.period_ns))
        if position >= 1:
            self.origin, self.confirmed = tick - position + 1, True
        elif self.origin is None:
            fit = self._watch.clock.fit
            if fit is not None:
                self.origin = math.floor(fit.tick(self.t_play)) + 1

    def row_at(self, host_ns: int) -> int:
        """The row playing at ``host_ns`` (-1 before the first); the firmware's clock once fitted,
        else the host's at the nominal rate."""
        assert self.t_play is not None, "started() first"
        self._update()
        fit = self._watch.clock.fit
        if fit is None or self.origin is None:
            return (host_ns - self.t_play) // self.period_ns - 1
        return math.floor(fit.tick(host_ns)) - int(self.origin)

    def host_ns_of(self, row: int) -> float:
        """The host time row ``row`` plays (by the clock model; the host clock before a fit)."""
        assert self.t_play is not None, "started() first"
        self._update()
        fit = self._watch.clock.fit
        if fit is None or self.origin is None:
            return float(self.t_play + (row + 1) * self.period_ns)
        return fit.host_ns(self.origin + row)

    def reported(self, guess: int) -> int:
        """The play index (the next row to play) of the latest BUFFER or CLOCK page that arrived
        after PLAY (near ``guess``), or 0 before one."""
        best = 0
        for play, t_page in self._positions(guess):
            if self.t_play is not None and t_page > self.t_play:
                best = max(best, play)
        return best

    def played_past(self, row: int, guess: int) -> bool:
        """Whether a page after PLAY shows the play index past ``row`` (``row`` played)."""
        return self.t_play is not None and any(
            t_page > self.t_play and play > row for play, t_page in self._positions(guess))

    def _positions(self, guess: int) -> list[tuple[int, int]]:
        """(play index, arrival) of the latest BUFFER and CLOCK pages."""
        out = []
        buf = self._reader.buffer
        if buf is not None:
            out.append((wrap16(buf[0].play, max(guess, 0)), buf[1]))
        point = self._watch.clock_point
        if point is not None:
            out.append((wrap16(point[1], max(guess, 0)), point[3]))
        return out

    def page_waited(self, page_play: int, t_page: int, slack_rows: int) -> bool:
        """Whether a page that says play index ``page_play`` at arrival ``t_page`` waited more than
        ``slack_rows`` rows on its way (it is then no news about the queue)."""
        return self.row_at(t_page) - (page_play - 1) > slack_rows
