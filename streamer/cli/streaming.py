"""The streaming run shared by ``stream`` and ``demo``: loop options, progress line, report, exit code."""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any, TextIO

import numpy as np

from ..errors import DeadlineError, FirmwareError, InputError, TransportError
from ..loop import DEFAULT_SPIN_NS
from ..mission import StreamConfig
from ..buffered import DEFAULT_LEAD_MS
from ..handshake import DEFAULT_HANDSHAKE_MS
from ..session import LinkOptions, PlaybackOptions, SessionResult, run_session
from ..tableview import StreamTable
from .common import error, error_text

EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


def add_stream_options(p: argparse.ArgumentParser) -> None:
    """Loop options shared by ``stream`` and ``demo``."""
    p.add_argument("--max-skipped", type=int, metavar="N",
                   help="abort (with the safe stop) when more than N rows in a row are skipped")
    p.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_NS / 1000, metavar="US",
                   help="sleep until this long before each deadline, then spin (default %(default)g)")
    p.add_argument("--realtime", action="store_true",
                   help="ask for SCHED_FIFO priority, mlockall and a CPU affinity")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    fw = p.add_argument_group("native firmware (handshake, buffered playback)")
    fw.add_argument("--mode", choices=("buffered", "live"),
                    help="buffered: rows go ahead into the firmware's ring and its clock plays them "
                         "(host stalls up to the lead change nothing); live: each row applied as it "
                         "arrives (default: buffered when the handshake says the firmware has a "
                         "ring, else live)")
    fw.add_argument("--lead-ms", type=float, default=DEFAULT_LEAD_MS, metavar="MS",
                    help="buffered: how far ahead of the firmware's play index rows are sent "
                         "(default %(default)g)")
    fw.add_argument("--handshake-ms", type=float, default=DEFAULT_HANDSHAKE_MS, metavar="MS",
                    help="how long to wait for the firmware's answer to CONFIG (default %(default)g)")
    fw.add_argument("--no-handshake", dest="handshake", action="store_false",
                    help="send no CONFIG (firmware of protocol 1): live mode, nothing checked")



def check_loop_options(args: argparse.Namespace) -> None:
    """Raises :class:`InputError` for out-of-range loop options."""
    if args.max_skipped is not None and args.max_skipped < 0:
        raise InputError(f"must be >= 0, not {args.max_skipped}", source="--max-skipped",
                         fix="give a number of rows, e.g. --max-skipped 5")
    if getattr(args, "send_timeout_ms", 1.0) <= 0:
        raise InputError(f"must be > 0 ms, not {args.send_timeout_ms:g}", source="--send-timeout-ms",
                         fix="use e.g. --send-timeout-ms 50")
    if not 0 <= args.spin_us <= 1e6:
        raise InputError(f"must be in 0..1000000 us, not {args.spin_us:g}", source="--spin-us",
                         fix="use e.g. --spin-us 200")



class ProgressLine:
    """Live one-line display on a terminal: elapsed / total, row, lateness p99 (recent)."""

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



def realtime_setup(streamer: Any, transport: Any) -> None:
    from ..realtime import request_realtime
    for grant in request_realtime():
        print(f"realtime: {grant.line()}", file=sys.stderr)



def stream_table(table: StreamTable, stream: StreamConfig, link: LinkOptions, args: argparse.Namespace,
                 header: str) -> SessionResult:
    """Run one session with the CLI's progress line and report; returns its result."""
    check_loop_options(args)
    show_progress = not args.quiet and sys.stderr.isatty()
    progress = ProgressLine(table.rate_hz) if show_progress else None
    print(header, flush=True)
    if args.realtime:
        # before any thread starts: the status reader and a dry run's simulated base inherit the
        # priority, so none of them can hold the interpreter lock while preempted by other work
        realtime_setup(None, None)
    try:
        return run_session(table, stream, link, spin_ns=int(round(args.spin_us * 1000)),
                           max_skipped=args.max_skipped, progress=progress,
                           playback=playback_options(args))
    finally:
        if progress is not None:
            progress.end()



def playback_options(args: argparse.Namespace) -> PlaybackOptions:
    """The handshake and mode options of ``stream`` and ``demo``."""
    return PlaybackOptions(handshake=args.handshake, handshake_ms=args.handshake_ms,
                           mode=args.mode, lead_ms=args.lead_ms)


def print_report(session: SessionResult) -> None:
    if session.handshake is not None:
        print(session.handshake.line())
    for line in session.stats.lines():
        print(line)
    if session.buffered is not None:
        for line in session.buffered.lines():
            print(line)
    elif session.stall is not None:
        print(session.stall.line(session.protocol, session.protocol == "native"))
    if session.firmware is not None:
        for line in session.firmware.lines():
            print(line)
    if session.sim is not None:
        for line in session.sim.lines():
            print(line)
    if session.tracking is not None:
        for line in session.tracking.lines():
            print(line)



def exit_code(session: SessionResult) -> int:
    """Print the one-line outcome of a failed or interrupted stream; return the exit code."""
    res = session.result
    if session.buffered is not None:
        buf = session.buffered
        stop = (f"STOP (reason {res.cause.name.lower()}) sent at once with {buf.queued_at_stop} "
                "rows queued ahead: the firmware discarded them and ramps out from its output"
                if res.stop_sent
                else f"STOP could not be sent: {res.stop_error}")
    else:
        stop = (f"safe stop sent ({res.ramp.count} ramp ticks, STOP reason {res.cause.name.lower()})"
                if res.stop_sent else f"STOP could not be sent: {res.stop_error}")
    if res.error is not None:
        kind = ("" if isinstance(res.error, (TransportError, DeadlineError, FirmwareError))
                else "internal error: ")
        error(f"{kind}{error_text(res.error)}; {stop}")
        return 1
    if session.log_error:
        error(session.log_error)
        return 1
    if session.signals:
        sig = signal.Signals(session.signals[0])
        row = (res.table.last_index + 1 if session.buffered is None
               else session.buffered.rows_sent - session.buffered.queued_at_stop)
        error(f"interrupted by {sig.name} at row {row}/{res.rows}; {stop}")
        return EXIT_SIGNAL.get(sig, 130)
    return 0
