"""One streaming session: source -> table, link -> transport, adapter, loop, simulated base.

The CLI's ``stream`` and ``demo`` commands only parse arguments and print; the
wiring lives here.  A mission (``.toml``) is planned in memory first, at the
``--rate`` asked for (or its own ``[stream] rate_hz``); a finished table
(``.npz``) is streamed at its own rate and a different ``--rate`` is refused,
since resampling a table would change what was checked against the limits.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import firmware_protocol as fp

from .buffered import DEFAULT_LEAD_MS, BufferedReport, BufferedStreamer
from .errors import InputError
from .fileio import check_input
from .handshake import DEFAULT_HANDSHAKE_MS, Handshake, run_handshake
from .loop import DEFAULT_SPIN_NS, PhaseRecord, StreamResult, Streamer
from .loopstats import ProgressFn, ProgressWatcher, StreamStats, Verdict, summarize, verdict
from .mission import StreamConfig, load_mission
from .mission_checks import check_stream_rate
from .protocols import adapter_class
from .protocols.loadcheck import buffered_load, check_buffered_load, check_bus_load
from .protocols.tracking import monitor_for
from .realtime import RealtimeGrant, realtime_scope
from .safestop import StopCause, stop_signals
from .sentlog import SentLog, check_log_path
from .sim import DRY_RUN_LEAD_MS, SimReport, SimulatedBase, dry_run_ring_rows
from .stallcost import StallCost, stall_cost
from .statusreader import FirmwareSummary, StatusReader
from .tableview import StreamTable
from .transport import CanTransport, SerialTransport, Transport
from .transport.serial_port import DEFAULT_BAUD

if TYPE_CHECKING:
    from .table import SetpointTable

DRY_RUN_BITRATE = fp.DEFAULT_CAN_BITRATE  # the load a dry run reports is for a 1 Mbit/s bus
# buses on which a second bus object of the same process receives what the first sends (socketcan:
# the kernel's local loopback), so the simulated base can sit on them; virtual is the default
DRY_RUN_INTERFACES = ("virtual", "socketcan")
_SWITCH_INTERVAL_S = 0.0005  # the loop shares the GIL with helper threads (sim, log, progress)
MAX_CLASSIC_CAN_BITRATE = 1_000_000
WATCHDOG_S = fp.WATCHDOG_MS / 1000.0
AUTO = "auto"  # max_skipped: the rows of one watchdog period (native on a real link), else none
FINAL_STATE_WAIT_S = 0.1  # after the STOP: how long the report waits for the firmware to say it stops


@dataclass(frozen=True)
class LinkOptions:
    """Where to send: a python-can bus, a pyserial URL, or the dry run's bus (virtual, or
    ``interface``/``channel`` when given, e.g. socketcan on vcan0)."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    serial_url: str | None = None
    baud: int = DEFAULT_BAUD
    log_path: str | None = None
    dry_run: bool = False
    send_timeout_s: float = 0.05

    def check(self) -> None:
        """Raises :class:`InputError` for options that contradict each other."""
        for name, value in (("baud", self.baud), ("bitrate", self.bitrate)):
            if value is not None and value <= 0:
                raise InputError(f"must be > 0, not {value}", option=name,
                                 fix="give the line rate in bit/s, e.g. 1000000")
        if self.bitrate is not None and self.bitrate > MAX_CLASSIC_CAN_BITRATE:
            raise InputError(f"{self.bitrate} bit/s is above the 1 Mbit/s of classic CAN",
                             option="bitrate",
                             fix="use 1000000 or less (125000, 250000, 500000, 1000000)")
        can_given = [f"{{{n}}}" for n in ("interface", "channel", "bitrate") if getattr(self, n)]
        if self.dry_run:
            self._check_dry_run(can_given)
        if self.serial_url and can_given:
            raise InputError("a stream goes to a CAN bus or a serial port, not both",
                             source=" ".join(can_given + ["{serial}"]), fix="keep one of them")
        if self.serial_url and self.log_path:
            raise InputError("{log} records CAN frames", option="log",
                             fix="for a serial trace use a spy:// URL ({serial} spy:///dev/ttyACM0)")

    def _check_dry_run(self, can_given: list[str]) -> None:
        """A dry run's simulated base must receive this process's frames: virtual or socketcan."""
        if self.serial_url or self.bitrate:
            raise InputError("{dry_run} streams to a simulated base on a CAN bus of this machine",
                             source=" ".join(can_given + (["{serial}"] if self.serial_url else [])),
                             fix="drop these options ({interface} socketcan {channel} vcan0 puts "
                                 "the simulated base on vcan0), or drop {dry_run}")
        if bool(self.interface) != bool(self.channel):
            raise InputError("{dry_run} on a bus needs both {interface} and {channel}",
                             source=" ".join(can_given),
                             fix="give both (e.g. {interface} socketcan {channel} vcan0), or neither "
                                 "for python-can's virtual bus")
        if self.interface and self.interface not in DRY_RUN_INTERFACES:
            raise InputError(f"the simulated base cannot share a {self.interface!r} bus with this "
                             "process", option="interface",
                             fix="use {interface} socketcan (e.g. vcan0) or virtual with {dry_run}")


@dataclass(frozen=True)
class PlaybackOptions:
    """Handshake and mode of the native protocol: ``mode`` live, buffered or None (buffered when
    the firmware says it has a ring, else live); ``lead_ms`` how far ahead buffered rows go."""

    handshake: bool = True
    handshake_ms: float = DEFAULT_HANDSHAKE_MS
    mode: str | None = None
    lead_ms: float | None = None  # None: DEFAULT_LEAD_MS, in a dry run DRY_RUN_LEAD_MS

    def lead_for(self, dry_run: bool) -> float:
        """The lead in ms: the one asked for, or the default of a real or a dry run."""
        if self.lead_ms is not None:
            return self.lead_ms
        return DRY_RUN_LEAD_MS if dry_run else DEFAULT_LEAD_MS

    def check(self, protocol: str) -> None:
        """Raises :class:`InputError` for options that contradict each other or the protocol."""
        if self.mode not in (None, "live", "buffered"):
            raise InputError(f"unknown mode {self.mode!r}", option="mode", fix="use live or buffered")
        if not self.handshake_ms > 0:
            raise InputError(f"must be > 0 ms, not {self.handshake_ms:g}", option="handshake_ms",
                             fix="use e.g. {handshake_ms} 500")
        if self.lead_ms is not None and not 0 < self.lead_ms <= 60_000:
            raise InputError(f"must be in (0, 60000] ms, not {self.lead_ms:g}", option="lead_ms",
                             fix="use e.g. {lead_ms} 100")
        if self.mode == "buffered" and protocol != "native":
            raise InputError(f"{protocol} controllers have no ring of rows: the host cannot buffer",
                             option="mode", fix="drop {mode} buffered (live is the only mode)")
        if self.mode == "buffered" and not self.handshake:
            raise InputError("buffered mode is agreed in the handshake", option="no_handshake",
                             fix="drop {no_handshake}, or use {mode} live")


@dataclass(frozen=True)
class SessionResult:
    result: StreamResult
    stats: StreamStats
    sim: SimReport | None
    signals: tuple[int, ...]
    description: str
    log_error: str | None
    tracking: Any = None  # TrackingReport when [stream.<protocol>] listen = true
    realtime: tuple[RealtimeGrant, ...] = ()
    max_skipped: int | None = None  # the miss policy the stream ran with
    link_fix: str | None = None     # the faster link that would lower the load, if any
    handshake: Handshake | None = None
    buffered: BufferedReport | None = None
    firmware: FirmwareSummary | None = None
    stall: StallCost | None = None  # what a host stall costs when nothing is buffered
    protocol: str = "native"

    @property
    def verdict(self) -> Verdict:
        """``ok`` or ``degraded``, with the reasons and what would help."""
        return verdict(self.stats, sim=self.sim, realtime=any(g.ok for g in self.realtime),
                       dry_run=self.sim is not None, link_fix=self.link_fix)


def load_source(path: str, *, rate_hz: float | None, protocol: str | None,
                base_id: int | None, plan_options: dict[str, Any] | None = None,
                on_warning: Callable[[str], None] | None = None
                ) -> tuple[SetpointTable, StreamConfig]:
    """A SetpointTable and the stream settings for ``path`` (.toml mission or .npz table).

    A mission is planned with ``build_table(**plan_options)``; each planning warning
    (an overshooting posture planned on request) goes to ``on_warning``.

    Raises ``MissionError``/``PlanningError``/``TableError``/``InputError`` (exit 2).
    """
    from . import table as table_module, tablebuild
    check_input(path, "mission or table")
    suffix = Path(path).suffix.lower()
    if suffix == ".toml":
        mission = load_mission(path)
        table, report = tablebuild.build_table(mission, rate_hz=rate_hz, **(plan_options or {}))
        for line in report.posture_warnings:
            if on_warning is not None:
                on_warning(line)
        stream = mission.stream
    elif suffix == ".npz":
        table = table_module.SetpointTable.load(path)
        if rate_hz is not None and abs(rate_hz - table.rate_hz) > 1e-9 * table.rate_hz:
            raise InputError(f"the table was built at {table.rate_hz:g} Hz, not {rate_hz:g} Hz",
                             source=path, field="{rate}",
                             fix=f"drop {{rate}}, or re-plan: omnistream plan MISSION.toml --rate {rate_hz:g}")
        stream = table.stream
    else:
        raise InputError("is neither a mission (.toml) nor a setpoint table (.npz)", source=path,
                         fix="give a MISSION.toml or a TABLE.npz from omnistream plan")
    _refuse_limit_violations(table, path)
    overrides: dict[str, Any] = {"rate_hz": table.rate_hz}
    if protocol is not None:
        overrides["protocol"] = protocol
    if base_id is not None:
        overrides["base_id"] = base_id
    return table, dataclasses.replace(stream, **overrides)


def _refuse_limit_violations(table: SetpointTable, path: str) -> None:
    """Motors must never be asked for more than the robot's limits: such a table is bad input."""
    from .limits import check_limits
    check = check_limits(table.t_s, table.wheel_radps, table.segment, table.rate_hz, table.robot)
    if not check.ok:
        first = check.violations[0]
        more = f" (and {len(check.violations) - 1} more)" if len(check.violations) > 1 else ""
        raise InputError(f"{first.describe()}{more}; refusing to stream it", source=path,
                         field="robot.max_wheel_speed" if first.quantity == "speed"
                         else "robot.max_wheel_accel",
                         fix="set [path] scale_time = true and re-plan, or lower the waypoint speeds")


def dry_run_interface(link: LinkOptions) -> str:
    """The python-can interface a dry run streams on and its simulated base listens to."""
    return link.interface or "virtual"


def open_transport(link: LinkOptions) -> tuple[Transport, str | None]:
    """The transport (not yet open) and, for a dry run, the simulated base's channel name."""
    link.check()
    if link.dry_run:
        channel = link.channel or f"omnistream-dry-run-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        return CanTransport(interface=dry_run_interface(link), channel=channel,
                            send_timeout_s=link.send_timeout_s), channel
    if link.serial_url:
        return SerialTransport(link.serial_url, baud=link.baud,
                               write_timeout_s=link.send_timeout_s), None
    return CanTransport(interface=link.interface, channel=link.channel, bitrate=link.bitrate,
                        send_timeout_s=link.send_timeout_s), None


def watchdog_rows(rate_hz: float) -> int:
    """The most rows in a row a stream may skip while the firmware watchdog still sees a tick
    within ``OMNI_WATCHDOG_MS``: k skipped rows leave (k + 1) periods without a tick."""
    return max(0, math.floor(WATCHDOG_S * rate_hz + 1e-9) - 1)


def resolve_max_skipped(max_skipped: int | str | None, stream: StreamConfig, rate_hz: float,
                        dry_run: bool) -> int | None:
    """The miss policy: a number of rows, None (off), or ``AUTO``.

    ``AUTO`` is the rows of one watchdog period for a native stream on a real link,
    so a host stall that would trip the firmware's watchdog ends the stream with
    the safe stop; a dry run only reports (its simulated firmware counts the trips
    and the verdict names them), and the other protocols have no watchdog of ours.
    """
    if max_skipped != AUTO:
        return None if max_skipped is None else int(max_skipped)
    if dry_run or stream.protocol != "native":
        return None
    return watchdog_rows(rate_hz)


def run_session(table: StreamTable, stream: StreamConfig, link: LinkOptions, *,
                spin_ns: int = DEFAULT_SPIN_NS, max_skipped: int | str | None = AUTO,
                progress: ProgressFn | None = None, realtime: bool = False,
                on_realtime: Callable[[list[RealtimeGrant]], None] | None = None,
                announce: Callable[[], None] | None = None, source: str | None = None,
                before_start: Callable[[Streamer, Transport], None] | None = None,
                streamer_class: type[Streamer] = Streamer,
                playback: PlaybackOptions = PlaybackOptions(),
                sleep_s: Callable[[float], None] | None = None) -> SessionResult:
    """Check everything that can be checked, open the link, precompute every frame, stream
    with the safe stop, close, report.

    Before the first frame: the options, the protocol against the robot and the
    link, the native rate against the watchdog, the bus load, and the ``--log``
    path (opened then; never one of the inputs: ``source``, the file given, and the
    mission the table came from); ``announce()`` runs once they all passed, and
    ``before_start(streamer, transport)`` (for instruments) right before the loop.  Helper
    threads (simulated base, log writer, progress) start before ``realtime`` is
    asked for, so they do not inherit SCHED_FIFO or the CPU pin; both are undone
    when the stream ends.  SIGINT, SIGTERM, SIGHUP
    and SIGQUIT during the stream become a safe stop (their numbers are in
    ``signals``).  Raises :class:`InputError` (exit 2) for anything found before
    the first frame, :class:`TransportError` (exit 1) if the link cannot be
    opened; failures while streaming are in ``result.result.error``.  Whatever
    raises, every bus, thread and file opened here is closed.

    The native protocol shakes hands first (``playback``): a mismatch is an
    :class:`InputError`, no answer a :class:`FirmwareError` (exit 1); buffered mode
    then streams with :class:`BufferedStreamer`.  ``sleep_s`` replaces ``time.sleep``
    in the scheduler (tests inject host stalls with it).  A ``streamer_class`` of its own
    (an instrumented live loop) selects live mode unless ``playback`` names one.
    """
    adapter_cls = adapter_class(stream.protocol)  # an unknown protocol before any link error
    if streamer_class is not Streamer and playback.mode is None:
        playback = dataclasses.replace(playback, mode="live")
    playback.check(stream.protocol)
    timed: dict[str, Any] = {} if sleep_s is None else {"sleep_s": sleep_s}
    link.check()
    origin = getattr(table, "source", "") or None
    # the native watchdog's rate rule at stream time too: a table planned for another
    # protocol may be streamed with --protocol native
    check_stream_rate(stream.protocol, table.rate_hz, source=source or origin or "{rate}",
                      field="{rate}" if source and source.lower().endswith(".npz")
                      else "stream.rate_hz")
    if link.log_path:
        check_log_path(link.log_path, [p for p in (source, origin) if p])
    transport, sim_channel = open_transport(link)
    if sim_channel is not None and stream.protocol != "native":
        raise InputError("the simulated base speaks the native protocol only",
                         option="protocol", fix="use {protocol} native with {dry_run}")
    adapter = adapter_cls(table, transport.kind, stream)
    bitrate = DRY_RUN_BITRATE if sim_channel else transport.bitrate
    check_bus_load(adapter, bitrate)
    if stream.protocol == "native" and playback.handshake:  # the refill's load before any frame
        playback = dataclasses.replace(playback, mode=check_buffered_load(adapter, bitrate,
                                                                          playback.mode))
    policy = resolve_max_skipped(max_skipped, stream, table.rate_hz, sim_channel is not None)
    early: list[StopCause] = []  # stop requests before the streamer exists
    streamers: list[Any] = []  # the one that plays: the live Streamer or the BufferedStreamer

    def request_stop(cause: StopCause) -> None:
        if streamers:
            streamers[0].request_stop(cause)
        else:
            early.append(cause)

    # from the moment the link opens, a stop signal means the safe stop (STOP frames even
    # when it comes before the first row); Streamer.run installs its own guard on top
    lead_ms = playback.lead_for(sim_channel is not None)
    ring_rows = fp.BUFFER_ROWS if sim_channel is None else dry_run_ring_rows(table.rate_hz, lead_ms)
    with stop_signals(request_stop) as caught, contextlib.ExitStack() as stack:
        stack.enter_context(transport)
        sim = None
        if sim_channel is not None:
            sim = SimulatedBase(table, sim_channel, base_id=stream.base_id,
                                interface=dry_run_interface(link), buffer_rows=ring_rows)
            stack.callback(sim.close)  # on any exit; a no-op after finish()
        streamer = streamer_class(transport, adapter, rate_hz=table.rate_hz,
                                  max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2,
                                  spin_ns=spin_ns, max_skipped=policy, **timed)
        streamers.append(streamer)
        if early:
            streamer.request_stop(early[0])
        log = None
        if link.log_path:
            log = SentLog(link.log_path, channel=link.channel).open()
            stack.push(_discard_log_on_bad_input(log))
        if announce is not None:
            announce()
        monitor = None if sim else monitor_for(adapter, stream, link.interface, link.channel)
        finish_monitor = _once(monitor.finish) if monitor is not None else None
        if finish_monitor is not None:
            stack.callback(finish_monitor)  # its thread and bus, on any exit
        # helper threads first: a thread inherits the scheduling policy and CPU pin of its
        # creator, and --realtime is for the loop's thread only; the exceptions, started inside
        # the scope below, are the threads the stream waits on: the STATUS reader and a dry run's
        # simulated base (the firmware).  Each holds the interpreter lock for a moment per frame;
        # preempted by other work while it holds it, it would stall the loop (measured: stalls up
        # to 175 ms in the demo with the simulated base outside, 65 ms inside).
        # buffered playback may follow (the handshake decides): the firmware thread shares the
        # loop's priority then; for a live stream it stays a helper like the others
        may_buffer = stream.protocol == "native" and playback.handshake and playback.mode != "live"
        if sim is not None and not may_buffer:
            sim.start()
        if log is not None:
            log.start(streamer)
        watcher = ProgressWatcher(streamer, progress).start() if progress is not None else None
        previous_interval = sys.getswitchinterval()
        if sim is not None or log is not None or watcher is not None or monitor is not None:
            sys.setswitchinterval(_SWITCH_INTERVAL_S)
        handshake = reader = buffered = None
        if before_start is not None:
            before_start(streamer, transport)
        try:
            with realtime_scope(realtime) as grants:
                if on_realtime is not None and realtime:
                    on_realtime(grants)
                if sim is not None and may_buffer:
                    sim.start()
                if stream.protocol == "native" and playback.handshake:
                    reader = StatusReader(transport, stream.base_id)
                    config_sent: list[tuple[Any, int]] = []
                    try:
                        handshake = run_handshake(transport, reader, table, stream.base_id,
                                                  playback.mode, playback.handshake_ms / 1000,
                                                  config_sent)
                    finally:  # the CONFIG frames are frames sent too (the log follows phases)
                        streamer.phases.insert(0, _sent_phase(config_sent))
                    reader.start()
                if handshake is not None and handshake.buffered:
                    assert reader is not None
                    sender = BufferedStreamer(transport, adapter, reader, rate_hz=table.rate_hz,
                                              lead_ms=lead_ms, ring_rows=ring_rows, **timed,
                                              phases=streamer.phases)
                    streamers[0] = sender
                    if watcher is not None:
                        watcher.follow(sender)  # the progress line follows the rows played
                    pending = early[0] if early else streamer.stop_request
                    if pending is not None:  # a signal during the handshake
                        sender.request_stop(pending)
                    result, buffered = sender.run()
                else:
                    result = streamer.run()  # installs the signal guard itself
                if reader is not None:  # the firmware's state after the STOP, for the report
                    reader.wait_state_after(time.perf_counter_ns(), FINAL_STATE_WAIT_S,
                                            lambda page: page.state != fp.ReceiverState.ARMED)
        finally:
            sys.setswitchinterval(previous_interval)
            if watcher is not None:
                watcher.stop()
            if reader is not None:
                reader.stop()
        stop_row = result.table.last_index if buffered is None else None  # buffered: where it played
        sim_report = sim.finish(stop_row=stop_row) if sim is not None else None
        tracking = finish_monitor() if finish_monitor is not None else None
        if log is not None:
            log.close()
    load = buffered_load(adapter, bitrate) if buffered is not None else adapter.bus_load(bitrate)
    stats = summarize(result, load)
    if buffered is not None:  # the sender's records are per period; the rows are its count
        stats = dataclasses.replace(stats, rows_sent=buffered.rows_sent)
    return SessionResult(result=result, stats=stats,
                         sim=sim_report, signals=tuple(caught) + result.signals,
                         description=transport.description,
                         log_error=log.error if log is not None else None, tracking=tracking,
                         realtime=tuple(grants), max_skipped=policy,
                         link_fix=_link_fix(transport, bitrate, sim is not None),
                         handshake=handshake, buffered=buffered,
                         firmware=reader.summary() if reader is not None else None,
                         stall=None if buffered is not None else stall_cost(table),
                         protocol=stream.protocol)


def _sent_phase(sent: list[tuple[Any, int]]) -> tuple[list[Any], PhaseRecord]:
    """Ticks sent outside the loop (the handshake's CONFIG), as a phase the log can follow."""
    rec = PhaseRecord.for_ticks(len(sent))
    for c, (_tick, t_ns) in enumerate(sent):
        rec.index[c], rec.sent_ns[c] = c, t_ns
    rec.count = len(sent)
    return [tick for tick, _ in sent], rec


def _link_fix(transport: Transport, bitrate: int | None, dry_run: bool) -> str | None:
    """The faster link a user could choose, if there is one."""
    if dry_run:
        return None
    if transport.kind == "serial":
        return "a higher baud rate (--baud)"
    if not bitrate or bitrate < MAX_CLASSIC_CAN_BITRATE:
        return f"a higher bit rate (--bitrate {MAX_CLASSIC_CAN_BITRATE})"
    return None


def _once(fn: Callable[[], Any]) -> Callable[[], Any]:
    """``fn`` run on the first call only; later calls return its first result."""
    box: list[Any] = []

    def call() -> Any:
        if not box:
            box.append(fn())
        return box[0]
    return call


def _discard_log_on_bad_input(log: SentLog) -> Callable[..., bool]:
    """ExitStack callback: close the log; remove it when bad input ends the session."""
    def exit_(exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is not None and issubclass(exc_type, InputError):
            log.discard()
        else:
            log.close()
        return False
    return exit_
