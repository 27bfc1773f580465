"""``omnistream stream TABLE.npz|MISSION.toml``: stream a table at a fixed rate (SPEC 6).

Exit codes: 0 done; 1 bus/port error or the deadline policy (after the safe
stop); 2 bad input; 130 after SIGINT and 143 after SIGTERM (both after the safe
stop: ramp to zero, then STOP frames with reason "operator abort").
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any, TextIO

import numpy as np

import firmware_protocol as fp

from ..errors import DeadlineError, InputError, TransportError
from ..loop import DEFAULT_SPIN_NS
from ..safestop import signal_exit_code
from ..session import AUTO, LinkOptions, SessionResult, load_source, run_session
from . import error
from .cmd_plan import parse_rate

EXIT_CODES = ("exit codes: 0 done; 1 bus/port error or --max-skipped abort; 2 bad input; "
              "130 SIGINT, 143 SIGTERM, 129 SIGHUP, 131 SIGQUIT (after the safe stop)")


def base_id(text: str) -> int:
    """--base-id: decimal or 0x hex, 0..0x7F8 (the native block is base..base+7)."""
    try:
        value = int(text, 0)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r} (write e.g. 0x100)") from err
    if not 0 <= value <= fp.MAX_BASE_ID:
        raise argparse.ArgumentTypeError(
            f"{text} is outside 0..0x{fp.MAX_BASE_ID:X} (11-bit ids base..base+7)")
    return value


def max_skipped_option(text: str) -> int | str | None:
    """--max-skipped: a number of rows, ``none`` or ``auto`` (checked by check_loop_options)."""
    word = text.strip().lower()
    if word == "none":
        return None
    try:
        return int(word)
    except ValueError:
        return word  # "auto", or bad input reported in one line by check_loop_options


def add_stream_options(p: argparse.ArgumentParser) -> None:
    """Loop options shared by ``stream`` and ``demo``."""
    p.add_argument("--max-skipped", type=max_skipped_option, default=AUTO, metavar="N|none|auto",
                   help="stop (safely, exit 1) when more than N rows in a row are skipped; "
                        "auto (the default) for a native stream: the rows of one firmware watchdog "
                        f"period ({fp.WATCHDOG_MS} ms), so a host stall that would trip it ends "
                        "the stream; a dry run only reports; none: never")
    p.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_NS / 1000, metavar="US",
                   help="sleep until this long before each deadline, then spin (default %(default)g)")
    p.add_argument("--realtime", action="store_true",
                   help="ask for SCHED_FIFO priority, mlockall and a CPU affinity")
    p.add_argument("--quiet", action="store_true", help="no live progress line")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stream", help="stream a setpoint table at a fixed rate",
                       description="Stream a table (or a mission, planned in memory) to motor "
                                   "controllers over CAN or serial, or dry-run it against a "
                                   "simulated base; every exit ends in a safe stop.",
                       epilog=EXIT_CODES)
    p.add_argument("source", metavar="TABLE.npz|MISSION.toml")
    can = p.add_argument_group("CAN (python-can; unset options come from its configuration)")
    can.add_argument("--interface", help="python-can interface: socketcan, virtual, slcan, pcan, ...")
    can.add_argument("--channel", help="channel, e.g. can0, vcan0, /dev/ttyACM0@115200")
    can.add_argument("--bitrate", type=int, help="bit rate in bit/s")
    can.add_argument("--log", metavar="FILE", help="record every frame sent (.log candump, .asc, .blf)")
    ser = p.add_argument_group("serial (pyserial)")
    ser.add_argument("--serial", metavar="URL", help="device or URL: /dev/ttyACM0, socket://h:p, spy://...")
    ser.add_argument("--baud", type=int, default=1_000_000, help="baud rate (default %(default)d)")
    p.add_argument("--protocol", help="native | odrive | vesc | canopen (default: the mission's, or native)")
    p.add_argument("--base-id", type=base_id, help="native protocol base CAN id, 0..0x7F8 (default: "
                   "the mission's [stream] base_id, or 0x100)")
    p.add_argument("--rate", metavar="HZ",
                   help="plan a mission at this rate; a table must be streamed at its own rate")
    p.add_argument("--dry-run", action="store_true",
                   help="stream to a simulated base on python-can's virtual bus, or on the bus of "
                        "--interface socketcan --channel vcan0 (watch it with candump)")
    p.add_argument("--send-timeout-ms", type=float, default=50.0,
                   help="a frame the bus or port does not take within this time is an error")
    add_stream_options(p)
    p.set_defaults(func=run)


def check_loop_options(args: argparse.Namespace) -> None:
    """Raises :class:`InputError` for out-of-range loop options."""
    ms = args.max_skipped
    if (isinstance(ms, int) and ms < 0) or (isinstance(ms, str) and ms != AUTO):
        raise InputError(f"must be a number of rows >= 0, none or auto, not {ms}",
                         source="--max-skipped",
                         fix="give e.g. --max-skipped 20, or --max-skipped none")
    if getattr(args, "send_timeout_ms", 1.0) <= 0:
        raise InputError(f"must be > 0 ms, not {args.send_timeout_ms:g}", source="--send-timeout-ms",
                         fix="use e.g. --send-timeout-ms 50")
    if not 0 <= args.spin_us <= 1e6:
        raise InputError(f"must be in 0..1000000 us, not {args.spin_us:g}", source="--spin-us",
                         fix="use e.g. --spin-us 200")


class ProgressLine:
    """Live one-line display on a terminal: elapsed / total, row, lateness p99 (recent).

    Called from the progress thread of the session, never from the loop's."""

    def __init__(self, rate_hz: float, stream: TextIO = sys.stderr) -> None:
        self.rate_hz, self.stream = rate_hz, stream

    def __call__(self, row: int, rows: int, recent_lateness_ns: np.ndarray) -> None:
        p99_us = float(np.percentile(recent_lateness_ns, 99)) / 1e3 if recent_lateness_ns.size else 0.0
        self.stream.write(f"\r  {row / self.rate_hz:7.2f} / {(rows - 1) / self.rate_hz:.2f} s  "
                          f"row {row + 1}/{rows}  lateness p99 {p99_us:6.1f} us ")
        self.stream.flush()

    def end(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def print_grants(grants: list[Any]) -> None:
    for grant in grants:
        print(f"realtime: {grant.line()}", file=sys.stderr)


def stream_table(table: Any, stream: Any, link: LinkOptions, args: argparse.Namespace,
                 header: str) -> SessionResult:
    """Run one session with the CLI's progress line and report; returns its result."""
    check_loop_options(args)
    show_progress = not args.quiet and sys.stderr.isatty()
    progress = ProgressLine(table.rate_hz) if show_progress else None
    try:
        return run_session(table, stream, link, spin_ns=int(round(args.spin_us * 1000)),
                           max_skipped=args.max_skipped, progress=progress,
                           realtime=args.realtime, on_realtime=print_grants,
                           announce=lambda: print(header, flush=True),
                           source=getattr(args, "source", None))
    finally:
        if progress is not None:
            progress.end()


def print_report(session: SessionResult) -> None:
    for line in session.stats.lines():
        print(line)
    if session.sim is not None:
        for line in session.sim.lines():
            print(line)
    if session.tracking is not None:
        for line in session.tracking.lines():
            print(line)
    print(session.verdict.line())


def exit_code(session: SessionResult) -> int:
    """Print the one-line outcome of a failed or interrupted stream; return the exit code."""
    res = session.result
    stop = (f"safe stop sent ({res.ramp.count} ramp ticks, STOP reason {res.cause.name.lower()})"
            if res.stop_sent else f"STOP could not be sent: {res.stop_error}")
    if res.error is not None:
        kind = "" if isinstance(res.error, (TransportError, DeadlineError)) else "internal error: "
        error(f"{kind}{res.error}; {stop}")
        return 1
    if session.log_error:
        error(session.log_error)
        return 1
    if session.signals:
        sig = signal.Signals(session.signals[0])
        error(f"interrupted by {sig.name} at row {res.table.last_index + 1}/{res.rows}; {stop}")
        return signal_exit_code(sig)
    return 0


def run(args: argparse.Namespace) -> int:
    link = LinkOptions(interface=args.interface, channel=args.channel, bitrate=args.bitrate,
                       serial_url=args.serial, baud=args.baud, log_path=args.log,
                       dry_run=args.dry_run, send_timeout_s=args.send_timeout_ms / 1000)
    link.check()
    check_loop_options(args)
    rate_hz = None if args.rate is None else parse_rate(args.rate, 0.0)
    table, stream = load_source(args.source, rate_hz=rate_hz, protocol=args.protocol,
                                base_id=args.base_id)
    bus = "/".join(x for x in (args.interface, args.channel) if x)
    if args.dry_run:
        target = f"dry run (simulated base on {bus or 'the virtual bus'})"
    else:
        target = args.serial or bus or "python-can default bus"
    session = stream_table(table, stream, link, args,
                           f"streaming {args.source}: {table.rows} rows, {table.duration_s:.3f} s "
                           f"at {table.rate_hz:g} Hz, protocol {stream.protocol}, to {target}")
    print_report(session)
    return exit_code(session)
