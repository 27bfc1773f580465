"""One streaming session: source -> table, link -> transport, adapter, loop, simulated base.

The CLI's ``stream`` and ``demo`` commands only parse arguments and print; the
wiring lives here.  A mission (``.toml``) is planned in memory first, at the
``--rate`` asked for (or its own ``[stream] rate_hz``); a finished table
(``.npz``) is streamed at its own rate and a different ``--rate`` is refused,
since resampling a table would change what was checked against the limits.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import firmware_protocol as fp

from .errors import InputError
from .buffered import DEFAULT_LEAD_MS, BufferedReport, BufferedStreamer
from .handshake import DEFAULT_HANDSHAKE_MS, Handshake, run_handshake
from .stallcost import StallCost, stall_cost
from .statusreader import FirmwareSummary, StatusReader
from .loop import DEFAULT_SPIN_NS, ProgressFn, StreamResult, Streamer
from .loopstats import StreamStats, summarize
from .mission import StreamConfig, load_mission
from .protocols import adapter_class
from .protocols.loadcheck import check_bus_load
from .protocols.tracking import monitor_for
from .safestop import stop_signals
from .sim import SimReport, SimulatedBase
from .tableview import StreamTable
from .transport import CanTransport, SerialTransport, Transport
from .transport.serial_port import DEFAULT_BAUD

if TYPE_CHECKING:
    from .table import SetpointTable

FINAL_STATE_WAIT_S = 0.1  # after the STOP: how long the report waits for the firmware to say it stops
DRY_RUN_BITRATE = 1_000_000  # the load a dry run reports is for a 1 Mbit/s bus
# buses on which a second bus object of the same process receives what the first sends (socketcan:
# the kernel's local loopback), so the simulated base can sit on them; virtual is the default
DRY_RUN_INTERFACES = ("virtual", "socketcan")
_SWITCH_INTERVAL_S = 0.0005  # a dry run shares the GIL with the simulated base's thread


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
    lead_ms: float = DEFAULT_LEAD_MS

    def check(self, protocol: str) -> None:
        """Raises :class:`InputError` for options that contradict each other or the protocol."""
        if self.mode not in (None, "live", "buffered"):
            raise InputError(f"unknown mode {self.mode!r}", option="mode", fix="use live or buffered")
        if not self.handshake_ms > 0:
            raise InputError(f"must be > 0 ms, not {self.handshake_ms:g}", option="handshake_ms",
                             fix="use e.g. {handshake_ms} 500")
        if not 0 < self.lead_ms <= 60_000:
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
    handshake: Handshake | None = None
    buffered: BufferedReport | None = None
    firmware: FirmwareSummary | None = None
    stall: StallCost | None = None  # what a host stall costs when nothing is buffered
    protocol: str = "native"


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
                            log_path=link.log_path, send_timeout_s=link.send_timeout_s), channel
    if link.serial_url:
        return SerialTransport(link.serial_url, baud=link.baud,
                               write_timeout_s=link.send_timeout_s), None
    return CanTransport(interface=link.interface, channel=link.channel, bitrate=link.bitrate,
                        log_path=link.log_path, send_timeout_s=link.send_timeout_s), None


def run_session(table: StreamTable, stream: StreamConfig, link: LinkOptions, *,
                spin_ns: int = DEFAULT_SPIN_NS, max_skipped: int | None = None,
                progress: ProgressFn | None = None,
                before_start: Callable[[Any, Transport], None] | None = None,
                playback: PlaybackOptions = PlaybackOptions(),
                sleep_s: Callable[[float], None] | None = None) -> SessionResult:
    """Open the link, handshake (native), precompute every frame, stream with the safe stop, close,
    report.

    SIGINT/SIGTERM during the stream become a safe stop (their numbers are in
    ``signals``).  Raises :class:`InputError` (exit 2) for a protocol that cannot
    run on the link or a handshake mismatch, :class:`TransportError` (exit 1) if
    the link cannot be opened, :class:`FirmwareError` (exit 1) if the firmware does
    not answer the handshake; failures while streaming are in ``result.result.error``.
    ``sleep_s`` replaces ``time.sleep`` in the scheduler (tests inject host stalls with it).
    """
    adapter_cls = adapter_class(stream.protocol)  # an unknown protocol before any link error
    playback.check(stream.protocol)
    transport, sim_channel = open_transport(link)
    if sim_channel is not None and stream.protocol != "native":
        raise InputError("the simulated base speaks the native protocol only",
                         option="protocol", fix="use {protocol} native with {dry_run}")
    adapter = adapter_cls(table, transport.kind, stream)
    check_bus_load(adapter, DRY_RUN_BITRATE if sim_channel else transport.bitrate)
    sleep = time.sleep if sleep_s is None else sleep_s
    handshake = reader = buffered = None
    with transport:
        sim = (SimulatedBase(table, sim_channel, base_id=stream.base_id,
                             interface=dry_run_interface(link)) if sim_channel else None)
        monitor = None
        previous_interval = sys.getswitchinterval()
        if sim is not None:
            sim.start()
            sys.setswitchinterval(_SWITCH_INTERVAL_S)
        try:
            if stream.protocol == "native" and playback.handshake:
                reader = StatusReader(transport, stream.base_id)
                handshake = run_handshake(transport, reader, table, stream.base_id, playback.mode,
                                          playback.handshake_ms / 1000)
                reader.start()
            runner: Any
            if handshake is not None and handshake.buffered:
                assert reader is not None
                runner = BufferedStreamer(transport, adapter, reader, rate_hz=table.rate_hz,
                                          lead_ms=playback.lead_ms, sleep_s=sleep)
            else:
                runner = Streamer(transport, adapter, rate_hz=table.rate_hz,
                                  max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2,
                                  spin_ns=spin_ns, max_skipped=max_skipped, progress=progress,
                                  sleep_s=sleep)
                monitor = None if sim else monitor_for(adapter, stream, link.interface, link.channel)
            if before_start is not None:
                before_start(runner, transport)
            with stop_signals(runner.request_stop) as caught:
                if isinstance(runner, BufferedStreamer):
                    result, buffered = runner.run()
                else:
                    result = runner.run()
            if reader is not None:  # the firmware's state after the STOP, for the report
                reader.wait_state_after(_now_ns(), FINAL_STATE_WAIT_S,
                                        lambda page: page.state != fp.ReceiverState.ARMED)
        finally:
            if reader is not None:
                reader.stop()
            sys.setswitchinterval(previous_interval)
            sim_report = sim.finish() if sim is not None else None
            tracking = monitor.finish() if monitor is not None else None
    bitrate = DRY_RUN_BITRATE if sim is not None else transport.bitrate
    load = buffered_load(adapter, bitrate) if buffered is not None else adapter.bus_load(bitrate)
    stats = summarize(result, load)
    if buffered is not None:  # the loop's records are per period; the rows are the sender's count
        stats = dataclasses.replace(stats, rows_sent=buffered.rows_sent)
    return SessionResult(result=result, stats=stats,
                         sim=sim_report, signals=tuple(caught), description=transport.description,
                         log_error=transport.log_error, tracking=tracking, handshake=handshake,
                         buffered=buffered,
                         firmware=reader.summary() if reader is not None else None,
                         stall=None if buffered is not None else stall_cost(table),
                         protocol=stream.protocol)


def _now_ns() -> int:
    return time.perf_counter_ns()


def buffered_load(adapter: Any, bitrate: int | None) -> float | None:
    """The worst-case load of buffered mode (refill bursts + STATUS) on the link, or None."""
    from firmware_protocol.busload import buffered_refill_can_load, buffered_refill_serial_load
    from firmware_protocol.definition import REFILL_ROWS_PER_TICK
    if not bitrate:
        return None
    n, rate_hz = adapter.table.n_wheels, adapter.table.rate_hz
    if adapter.transport_kind == "serial":
        return float(buffered_refill_serial_load(n, rate_hz, bitrate, REFILL_ROWS_PER_TICK).load)
    return float(buffered_refill_can_load(n, rate_hz, bitrate, REFILL_ROWS_PER_TICK).load)
