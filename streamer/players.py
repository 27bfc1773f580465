"""Players: what plays a table once the handshake has chosen how (live, buffered, segments).

The session runs every mode behind one small protocol, :class:`Player`: ``run()`` plays
the table and ends in the safe stop (a stream failure is in the result, never raised),
``request_stop(cause)`` asks for that stop (safe from a signal handler or another thread),
``live`` is the record being filled while it runs (the progress line's counters),
``phases`` every tick sent so far, in order (the ``--log`` writer's), and ``row0_ns()``
when row 0 started on the loop's clock (the feedback's time origin).  A player is built
by :func:`streamer.negotiate.negotiate`, after the handshake, for the mode agreed:

* :class:`LivePlayer`: the fixed-rate loop (:class:`streamer.loop.Streamer`), each row
  applied as it arrives;
* :class:`BufferedPlayer`: the rows queued ahead into the firmware's ring, its clock
  plays them (:class:`streamer.buffered.BufferedStreamer`, imported only for it);
* :class:`SegmentsPlayer`: the table as polynomial pieces queued ahead into a ring per wheel,
  the firmware's clock evaluates them (:class:`streamer.segplay.SegmentStreamer`).

The three share :class:`_Driving` (the scheduler's records and its stop request).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, Sequence

from .loop import PhaseRecord, StreamResult, Streamer
from .loopstats import StreamStats, summarize
from .protocols.base import ProtocolAdapter, Tick
from .protocols.loadcheck import buffered_load
from .safestop import StopCause
from .stallcost import StallCost, stall_cost

if TYPE_CHECKING:
    from .buffered import BufferedReport, BufferedStreamer
    from .firmwarewatch import SessionWatch
    from .handshake import Handshake
    from .segplay import SegmentReport, SegmentStreamer
    from .statusreader import StatusReader

Phases = list[tuple[Sequence[Tick], PhaseRecord]]


@dataclass(frozen=True)
class PlayResult:
    """What a player did: the loop's records and why it stopped, the report's figures, and
    what its mode adds (``buffered``: the lead and the ring; ``segments``: the pieces, the lead
    and the rings; ``stall``: what a host stall costs where nothing buffers)."""

    mode: str
    result: StreamResult
    stats: StreamStats
    stop_row: int | None  # the last table row the host knows played (None: only the firmware knows)
    buffered: BufferedReport | None = None
    stall: StallCost | None = None
    segments: SegmentReport | None = None


class Player(Protocol):
    """One mode of playing a table (see the module docstring)."""

    mode: str
    handshake: Handshake | None  # what the firmware agreed to; None without a handshake
    loop: Any  # the scheduler it drives (instruments and benchmarks reach in through it)

    @property
    def live(self) -> StreamResult | None: ...

    @property
    def phases(self) -> Phases: ...

    def request_stop(self, cause: StopCause = StopCause.OPERATOR_ABORT) -> None: ...

    def row0_ns(self) -> int | None: ...

    def run(self) -> PlayResult: ...


class _Driving:
    """What every player hands on from the scheduler it drives (``loop``): the record being
    filled, the phases sent, the stop request."""

    loop: Any

    @property
    def live(self) -> StreamResult | None:
        return self.loop.live

    @property
    def phases(self) -> Phases:
        return self.loop.phases

    def request_stop(self, cause: StopCause = StopCause.OPERATOR_ABORT) -> None:
        self.loop.request_stop(cause)


BASELINE_WAIT_S = 0.25  # before the first live row: how long the firmware's first counters are waited for


class _Ahead(_Driving):
    """A player whose scheduler sends ahead for the firmware's clock (buffered, segments)."""

    def row0_ns(self) -> int | None:
        """When PLAY went out (the firmware plays row 0, or evaluates tick 0, at its next tick,
        as a live row is applied at the tick after it arrives), or None."""
        return self.loop.play_sent_ns


class LivePlayer(_Driving):
    """Live mode: the fixed-rate loop sends row k at its deadline, the firmware applies it.

    With a STATUS reader whose watch follows the session, the firmware's first counts are
    waited for before row 0 (their baseline, on a real link), and a fault the watch saw
    before the safe stop began (a restart, silence, a trip) is the stream's error."""

    mode = "live"

    def __init__(self, loop: Streamer, adapter: ProtocolAdapter, bitrate: int | None,
                 handshake: Handshake | None = None, *, reader: StatusReader | None = None,
                 wait_baseline: bool = False) -> None:
        self.loop, self.handshake = loop, handshake
        self._adapter, self._bitrate = adapter, bitrate
        self._reader, self._wait_baseline = reader, wait_baseline

    def row0_ns(self) -> int | None:
        """The send time of row 0 (from the first row sent, if row 0 was skipped), or None."""
        live = self.loop.live
        if live is None or live.table.count == 0:
            return None
        return int(live.table.sent_ns[0] - live.table.index[0] * self.loop.period_ns)

    def run(self) -> PlayResult:
        watch = self._reader.watch if self._reader is not None else None
        if watch is not None:
            if self._wait_baseline and self._reader is not None:
                self._reader.wait_for(lambda: watch.counters.ready or watch.fault is not None,
                                      BASELINE_WAIT_S)
            watch.mark_start()
            if watch.fault is not None:
                self.loop.request_stop(StopCause.FAULT)
        result = self.loop.run()  # installs the signal guard itself
        if watch is not None:
            self._fault_into(result, watch)
        stats = summarize(result, self._adapter.bus_load(self._bitrate))
        return PlayResult(self.mode, result, stats, stop_row=result.table.last_index,
                          stall=stall_cost(self._adapter.table))

    def _fault_into(self, result: StreamResult, watch: SessionWatch) -> None:
        """A fault the watch saw before the safe stop began becomes the stream's error."""
        began = next((int(rec.sent_ns[0]) for rec in (result.ramp, result.stop) if rec.count), None)
        fault = watch.fault_before(began)
        watch.end()
        if fault is None or result.error is not None:
            return
        played = (watch.counters.get("applied") if watch.counters.ready
                  else None if watch.position is None else watch.position + 1)
        result.error = fault.error(result.table.last_index + 1, result.rows, played)
        result.cause = StopCause.FAULT


class BufferedPlayer(_Ahead):
    """Buffered mode: rows go ahead into the firmware's ring, its own clock plays them."""

    mode = "buffered"

    def __init__(self, loop: BufferedStreamer, adapter: ProtocolAdapter, bitrate: int | None,
                 handshake: Handshake | None = None) -> None:
        self.loop, self.handshake = loop, handshake
        self._adapter, self._bitrate = adapter, bitrate

    def run(self) -> PlayResult:
        result, report = self.loop.run()
        # the sustained load (a row per tick on average): the refill bursts were checked before
        stats = summarize(result, buffered_load(self._adapter, self._bitrate, rows_per_tick=1))
        # the sender's records are per period; the rows are its count
        stats = dataclasses.replace(stats, rows_sent=report.rows_sent)
        return PlayResult(self.mode, result, stats, stop_row=None, buffered=report)


class SegmentsPlayer(_Ahead):
    """Segments mode: each wheel's pieces go ahead into its ring, the firmware's clock
    evaluates them tick by tick; the load is the pieces' busiest window on the link."""

    mode = "segments"

    def __init__(self, loop: SegmentStreamer, handshake: Handshake | None = None) -> None:
        self.loop, self.handshake = loop, handshake

    def run(self) -> PlayResult:
        result, report = self.loop.run()
        load = self.loop.plan.load
        stats = summarize(result, None if load is None else float(load.load))
        # the sender's records are per period; the table's ticks it covered are its count
        stats = dataclasses.replace(stats, rows_sent=max(0, report.played + 1))
        return PlayResult(self.mode, result, stats, stop_row=None, segments=report)
