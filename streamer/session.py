"""One streaming session: check, open, negotiate, play, report.

The CLI's ``stream`` and ``demo`` commands only parse arguments and print; the
sequence lives here, one step per function of :func:`run_session`:

1. everything that can be checked is, before the link opens: the options, the
   protocol against the robot and the link, the native rate against the watchdog,
   the bus load (live, and buffered or segments where the handshake may choose them:
   the segments are fitted and encoded here), the log paths;
2. the transport, the simulated base (dry run), the ``--log`` writer, the STATUS reader,
   the feedback recorder (:mod:`streamer.feedback.recorder`: the controllers' measured
   speeds and ``--feedback-log``) and the progress line are context managers entered in
   one :class:`contextlib.ExitStack` (with the stop-signal guard first): whatever
   raises, every bus, thread and file opened is closed;
3. :func:`streamer.negotiate.negotiate` shakes hands and returns the player of the
   agreed mode, which plays under ``--realtime``;
4. the report: the player's figures, the firmware's STATUS, the simulated base's pose,
   the feedback (what the wheels did against what was sent), and the verdict with the exit
   code (:mod:`streamer.verdict`).

Where the table comes from is :mod:`streamer.source`; where it goes, :mod:`streamer.link`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import firmware_protocol as fp

from .errors import FirmwareRestart, FirmwareSilent, InputError
from .link import DRY_RUN_BITRATE, LinkOptions, dry_run_interface, link_fix, open_transport
from .loopstats import ProgressFn, ProgressWatcher, StreamStats
from .mission import StreamConfig
from .mission_checks import check_stream_rate
from .negotiate import (AUTO, LoopOptions, PlaybackOptions, Wiring, negotiate,
                        resolve_max_skipped, watchdog_rows)
from .players import Phases, Player, PlayResult
from .protocolconf import ProtocolEntry, protocol_entry
from .protocols.base import ProtocolAdapter
from .protocols.loadcheck import ModeChoice, check_bus_load, choose_mode
from .realtime import RealtimeGrant, realtime_scope
from .safestop import StopCause, stop_signals
from .source import load_source
from .tableview import StreamTable
from .transport import Transport
from .verdict import Account, Verdict, account_of, session_outcome, stopped_ns

if TYPE_CHECKING:
    from .buffered import BufferedReport
    from .feedback.recorder import FeedbackOptions, FeedbackRecorder, FeedbackResult
    from .handshake import Handshake
    from .loop import StreamResult
    from .segplan import SegmentPlan
    from .segplay import SegmentReport
    from .sentlog import SentLog
    from .sim import SimReport, SimulatedBase
    from .stallcost import StallCost
    from .statusreader import FirmwareSummary, StatusReader

_SWITCH_INTERVAL_S = 0.0005  # the loop shares the GIL with helper threads (sim, log, progress)
FINAL_STATE_WAIT_S = 0.1  # after the STOP: how long the report waits for the firmware to say it stops
FINAL_COUNTS_WAIT_S = 0.35  # on a real link: for its counts from after the STOP (every 100 ms)

__all__ = ["AUTO", "LinkOptions", "LoopOptions", "PlaybackOptions", "SessionHooks",
           "SessionResult", "load_source", "run_session", "watchdog_rows"]


@dataclass(frozen=True)
class SessionHooks:
    """What the caller sees of a session: ``progress(row, rows, recent lateness ns)`` from the
    progress thread (a terminal); ``on_realtime(grants)`` once ``--realtime`` was asked for;
    ``announce()`` once every check passed, before the first frame; ``before_start(loop,
    transport)`` (instruments, benchmarks) with the player's scheduler right before it runs."""

    progress: ProgressFn | None = None
    on_realtime: Callable[[list[RealtimeGrant]], None] | None = None
    announce: Callable[[], None] | None = None
    before_start: Callable[[Any, Transport], None] | None = None


@dataclass(frozen=True)
class SessionResult:
    result: StreamResult
    stats: StreamStats
    sim: SimReport | None
    signals: tuple[int, ...]
    description: str
    log_error: str | None
    feedback: FeedbackResult | None = None  # what the wheels did (None: nothing read back)
    realtime: tuple[RealtimeGrant, ...] = ()
    max_skipped: int | None = None  # the miss policy the stream ran with
    link_fix: str | None = None     # the faster link that would lower the load, if any
    handshake: Handshake | None = None
    buffered: BufferedReport | None = None
    firmware: FirmwareSummary | None = None
    stall: StallCost | None = None  # what a host stall costs when nothing is buffered
    protocol: str = "native"
    segments: SegmentReport | None = None
    account: Account | None = None  # what confirms the rows applied (the firmware's counts)

    @property
    def exit_code(self) -> int:
        """0, 1 (the stream failed, the log failed) or 128 + N (a stop signal)."""
        return session_outcome(self)[0]

    @property
    def verdict(self) -> Verdict:
        """``ok``, ``degraded`` or ``failed``, with the reasons and what would help; computed with
        the exit code (``ok`` only with 0, ``failed`` whenever it is not)."""
        return session_outcome(self)[1]


class Stage:
    """What the helper threads and the signal handlers follow: every phase sent, in order (the
    handshake's CONFIG, then the player's; the ``--log`` writer reads them) and the player once
    negotiated (the progress line reads its ``live`` record).  A stop asked for before the
    player exists (a signal during the handshake) is handed to it when it comes."""

    def __init__(self) -> None:
        self.phases: Phases = []
        self.player: Player | None = None
        self._pending: StopCause | None = None

    @property
    def live(self) -> StreamResult | None:
        return self.player.live if self.player is not None else None

    def request_stop(self, cause: StopCause = StopCause.OPERATOR_ABORT) -> None:
        if self.player is not None:
            self.player.request_stop(cause)
        elif self._pending is None:
            self._pending = cause

    def play(self, player: Player) -> Player:
        """The player from now on (set once), with any stop asked for before it."""
        self.player = player
        if self._pending is not None:
            player.request_stop(self._pending)
        return player


@dataclass
class _Opened:
    """What a session opened; its ExitStack owns every one of them."""

    transport: Transport
    adapter: ProtocolAdapter
    bitrate: int | None
    choice: ModeChoice = ModeChoice(None)
    sim: SimulatedBase | None = None
    log: SentLog | None = None
    reader: StatusReader | None = None
    feedback: FeedbackRecorder | None = None
    watcher: ProgressWatcher | None = None


def run_session(table: StreamTable, stream: StreamConfig, link: LinkOptions, *,
                playback: PlaybackOptions = PlaybackOptions(), loop: LoopOptions = LoopOptions(),
                hooks: SessionHooks = SessionHooks(), realtime: bool = False,
                source: str | None = None,
                feedback: FeedbackOptions | None = None) -> SessionResult:
    """Check everything that can be checked, open the link, precompute every frame, negotiate,
    stream with the safe stop, close, report (the module docstring has the sequence).

    ``source`` is the file given (with the mission the table came from, never a ``--log``
    path).  ``realtime``: SCHED_FIFO, a CPU pin and a 0 us wake-up latency for the loop's
    thread while it plays; the helper threads start before it is asked for, so they do not
    inherit it (the exceptions are the threads the stream waits on: the STATUS reader and,
    when it may buffer, a dry run's simulated firmware); both are undone when the stream ends.
    SIGINT, SIGTERM, SIGHUP and SIGQUIT become a safe stop (their numbers are in ``signals``).
    ``feedback``: what is read back (default: what the controllers send) and the dry run's
    motor model.
    Raises :class:`InputError` (exit 2) for anything found before the first frame (a
    handshake mismatch too), :class:`TransportError` if the link cannot be opened and
    :class:`FirmwareError` (exit 1) when the firmware does not answer; failures while
    streaming are in ``result.result.error``.
    """
    from .feedback.recorder import FeedbackOptions
    entry = protocol_entry(stream.protocol)  # an unknown protocol before any link error
    playback = _checked_playback(entry, playback, loop)
    feedback = feedback or FeedbackOptions()
    stream = _check_before_link(table, stream, link, source, feedback)
    transport, sim_channel = open_transport(link)
    opened = _adapter_for(entry, table, stream, transport, sim_channel is not None,
                          playback.shakes_hands(entry))
    if playback.shakes_hands(entry):  # the mode and its load before any frame
        opened.choice = choose_mode(opened.adapter, opened.bitrate, playback.mode,
                                    lambda: _plan_segments(opened, stream))
        playback = dataclasses.replace(playback, mode=opened.choice.mode)
    loop = dataclasses.replace(loop, max_skipped=resolve_max_skipped(
        loop.max_skipped, stream.protocol, table.rate_hz, sim_channel is not None))
    may_buffer, stage = playback.may_buffer(entry), Stage()
    with contextlib.ExitStack() as stack:
        caught = stack.enter_context(stop_signals(stage.request_stop))
        _open(stack, opened, entry, stream, link, playback, sim_channel, feedback)
        _open_feedback(stack, opened, entry, feedback, stage)
        if hooks.announce is not None:
            hooks.announce()
        _start_helpers(stack, opened, stage, hooks, may_buffer)
        with realtime_scope(realtime) as grants:
            if hooks.on_realtime is not None and realtime:
                hooks.on_realtime(grants)
            if opened.sim is not None and may_buffer:
                opened.sim.start()  # the firmware the stream waits on: with the loop's priority
            play = _negotiate_and_play(stage, _wiring(opened, playback), playback, loop, hooks)
        return _report(opened, play, stage, grants, tuple(caught), loop, link, stream, table)


def _checked_playback(entry: ProtocolEntry, playback: PlaybackOptions,
                      loop: LoopOptions) -> PlaybackOptions:
    """The playback options, checked; an instrumented live loop selects live mode unless a
    mode is asked for."""
    from .loop import Streamer
    if loop.streamer_class is not Streamer and playback.mode is None:
        playback = dataclasses.replace(playback, mode="live")
    playback.check(entry.name)
    return playback


def _check_before_link(table: StreamTable, stream: StreamConfig, link: LinkOptions,
                       source: str | None, feedback: FeedbackOptions) -> StreamConfig:
    """The link options, the native watchdog's rate rule (at stream time too: a table planned
    for another protocol may be streamed with ``--protocol native``), the log paths and the
    feedback options; returns the stream settings (a dry run's ``feedback_rate_hz`` is its
    motor model's, so the load check counts what the simulated base will send)."""
    link.check()
    origin = getattr(table, "source", "") or None
    check_stream_rate(stream.protocol, table.rate_hz, source=source or origin or "{rate}",
                      field="{rate}" if source and source.lower().endswith(".npz")
                      else "stream.rate_hz")
    inputs = [p for p in (source, origin) if p]
    if link.log_path:
        from .sentlog import check_log_path
        check_log_path(link.log_path, inputs)
    feedback.check(link.dry_run, table, inputs)
    if link.dry_run and feedback.motor is not None:
        stream = dataclasses.replace(stream, feedback_rate_hz=feedback.motor.feedback_hz)
    return stream


def _adapter_for(entry: ProtocolEntry, table: StreamTable, stream: StreamConfig,
                 transport: Transport, dry_run: bool, negotiated: bool) -> _Opened:
    """The protocol's adapter for the link (every frame is encoded by the player, before the
    first tick) and the bit rate its load is computed for; the live load is checked here,
    unless the handshake chooses the mode (then :func:`choose_mode` checks the mode's)."""
    if dry_run and not entry.native_receiver:
        raise InputError("the simulated base speaks the native protocol only",
                         option="protocol", fix="use {protocol} native with {dry_run}")
    adapter = entry.adapter_class()(table, transport.kind, stream)
    bitrate = DRY_RUN_BITRATE if dry_run else transport.bitrate
    if not negotiated:
        check_bus_load(adapter, bitrate)
    return _Opened(transport, adapter, bitrate)


def _plan_segments(opened: _Opened, stream: StreamConfig) -> SegmentPlan:
    """The table as pieces for this link (fitted and encoded here, before the link opens)."""
    from .segplan import plan_segments
    return plan_segments(opened.adapter.table, opened.transport.kind, opened.bitrate, stream.base_id)


def _open(stack: contextlib.ExitStack, opened: _Opened, entry: ProtocolEntry,
          stream: StreamConfig, link: LinkOptions, playback: PlaybackOptions,
          sim_channel: str | None, feedback: FeedbackOptions) -> None:
    """Open the link and what sits on it, each owned by ``stack``: the simulated base (dry
    run, with its motor model), the log, the STATUS reader (when the session shakes hands)."""
    stack.enter_context(opened.transport)
    table = opened.adapter.table
    if sim_channel is not None:
        from .sim import SimulatedBase
        opened.sim = stack.enter_context(SimulatedBase(
            table, sim_channel, base_id=stream.base_id, interface=dry_run_interface(link),
            buffer_rows=_ring_rows(table.rate_hz, playback, dry_run=True),
            motor=feedback.sim_motor(stream.feedback_rate_hz)))
    if link.log_path:
        from .sentlog import SentLog
        opened.log = stack.enter_context(SentLog(link.log_path, channel=link.channel))
    if entry.native_receiver:  # also without the handshake: a restart is still seen
        from .statusreader import StatusReader
        opened.reader = stack.enter_context(StatusReader(opened.transport, stream.base_id))


def _open_feedback(stack: contextlib.ExitStack, opened: _Opened, entry: ProtocolEntry,
                   feedback: FeedbackOptions, stage: Stage) -> None:
    """The feedback recorder, on the STATUS reader's thread or its own (before any frame)."""
    from .feedback.recorder import open_recorder
    motor = None if opened.sim is None else feedback.sim_motor(opened.adapter.stream.feedback_rate_hz)
    opened.feedback = open_recorder(stack, entry, opened.adapter, opened.transport, opened.reader,
                                    feedback, lambda: stage.player, motor)


def _start_helpers(stack: contextlib.ExitStack, opened: _Opened, stage: Stage,
                   hooks: SessionHooks, may_buffer: bool) -> None:
    """Helper threads before ``--realtime`` (a thread inherits its creator's policy and CPU
    pin): the log writer, the progress line, and a live dry run's simulated base.  Each holds
    the interpreter lock for a moment per frame, so the switch interval is lowered while they
    run.  When the handshake may choose buffered playback, the simulated base is the firmware
    the stream waits on: it starts inside the realtime scope, with the loop (measured: stalls
    up to 175 ms in the demo with it outside, 65 ms inside)."""
    if opened.sim is not None and not may_buffer:
        opened.sim.start()
    if opened.log is not None:
        opened.log.start(stage)
    if opened.feedback is not None:
        opened.feedback.start()
    if hooks.progress is not None:
        opened.watcher = stack.enter_context(ProgressWatcher(stage, hooks.progress))
    if any(x is not None for x in (opened.sim, opened.log, opened.watcher, opened.feedback)):
        stack.enter_context(_switch_interval(_SWITCH_INTERVAL_S))


@contextlib.contextmanager
def _switch_interval(seconds: float) -> Any:
    previous = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


def _ring_rows(rate_hz: float, playback: PlaybackOptions, dry_run: bool) -> int:
    """The firmware's ring: the MCU's, or the simulated firmware's (it holds the dry run's lead)."""
    if not dry_run:
        return fp.BUFFER_ROWS
    from .sim import dry_run_ring_rows
    return dry_run_ring_rows(rate_hz, playback.lead_for(True))


def _wiring(opened: _Opened, playback: PlaybackOptions) -> Wiring:
    dry_run = opened.sim is not None
    return Wiring(opened.transport, opened.adapter, opened.reader, opened.bitrate,
                  lead_ms=playback.lead_for(dry_run),
                  ring_rows=_ring_rows(opened.adapter.table.rate_hz, playback, dry_run),
                  choice=opened.choice, dry_run=dry_run)


def _negotiate_and_play(stage: Stage, wiring: Wiring, playback: PlaybackOptions,
                        loop: LoopOptions, hooks: SessionHooks) -> PlayResult:
    """The handshake and the player, the play, then the firmware's state and counts after the
    STOP (for the report and the verdict)."""
    player = stage.play(negotiate(wiring, playback, loop, stage.phases))
    if hooks.before_start is not None:
        hooks.before_start(player.loop, wiring.transport)
    play = player.run()
    reader = wiring.reader
    if isinstance(play.result.error, (FirmwareRestart, FirmwareSilent)):
        return play  # nothing of this session will come: exit at once
    if reader is not None and reader.watch is not None and not wiring.dry_run and player.handshake:
        stop_ns, watch = stopped_ns(play.result), reader.watch
        reader.wait_for(lambda: watch.counters.after(stop_ns) and reader.state is not None
                        and reader.state[0].state != fp.ReceiverState.ARMED, FINAL_COUNTS_WAIT_S)
    elif reader is not None:
        reader.wait_state_after(time.perf_counter_ns(), FINAL_STATE_WAIT_S,
                                lambda page: page.state != fp.ReceiverState.ARMED)
    return play


def _report(opened: _Opened, play: PlayResult, stage: Stage, grants: list[RealtimeGrant],
            caught: tuple[int, ...], loop: LoopOptions, link: LinkOptions,
            stream: StreamConfig, table: StreamTable) -> SessionResult:
    """The feedback's tail read and its report, the threads stopped, the simulated base's pose
    computed, the logs closed: the report (the ExitStack then closes the rest)."""
    feedback = (opened.feedback.finish(play, table.robot.max_wheel_accel_radps2)
                if opened.feedback is not None else None)
    for thread in (opened.watcher, opened.reader):
        if thread is not None:
            thread.stop()
    sim = opened.sim.finish(stop_row=play.stop_row) if opened.sim is not None else None
    if opened.log is not None:
        opened.log.close()
    assert not isinstance(loop.max_skipped, str)
    player = stage.player
    return SessionResult(
        result=play.result, stats=play.stats, sim=sim, signals=caught + play.result.signals,
        description=opened.transport.description,
        log_error=(opened.log.error if opened.log is not None else None)
        or (feedback.log_error if feedback is not None else None), feedback=feedback,
        realtime=tuple(grants), max_skipped=loop.max_skipped,
        link_fix=link_fix(opened.transport, opened.bitrate, sim is not None),
        handshake=player.handshake if player is not None else None, buffered=play.buffered,
        firmware=(opened.reader.summary(stopped_ns(play.result)) if opened.reader is not None
                  else None),
        stall=play.stall, protocol=stream.protocol, segments=play.segments,
        account=account_of(play, opened.reader, player.handshake if player is not None else None,
                           sim, stream.protocol))
