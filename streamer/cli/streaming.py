"""The streaming run shared by ``stream`` and ``demo``: loop options, progress line, report, exit code.

The session (and all it imports: transports, protocols, the simulated base) is imported
when a stream runs, not when the command line is parsed: ``omnistream plan`` never loads it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

import firmware_protocol as fp

from ..defaults import (DEFAULT_HANDSHAKE_MS, DEFAULT_LEAD_MS, DEFAULT_SILENCE_MS, DEFAULT_SPIN_NS,
                        DRY_RUN_LEAD_MS)
from ..defaults import MAX_SKIPPED_AUTO as AUTO
from ..errors import DeadlineError, FirmwareError, InputError, TransportError
from ..mission import StreamConfig
from ..tableview import StreamTable
from .common import error, error_text

if TYPE_CHECKING:
    from ..session import LinkOptions, PlaybackOptions, SessionResult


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
                   help="ask for SCHED_FIFO priority, mlockall, a CPU affinity and a 0 us CPU "
                        "wake-up latency for the loop's thread while it streams (undone after)")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    fw = p.add_argument_group("native firmware (handshake, buffered and segments playback)")
    fw.add_argument("--mode", choices=("buffered", "live", "segments"),
                    help="buffered: rows go ahead into the firmware's ring and its clock plays them "
                         "(host stalls up to the lead change nothing); live: each row applied as it "
                         "arrives; segments: the table as polynomial pieces, a fraction of the rows' "
                         "load, played by the firmware's clock within 1 LSB (default: buffered when "
                         "the handshake says the firmware has a ring, else live; segments when the "
                         "rows do not fit the link and the firmware plays segments)")
    fw.add_argument("--lead-ms", type=float, default=None, metavar="MS",
                    help="buffered, segments: how far ahead of the firmware's play index rows or "
                         "pieces are sent "
                         f"(default {DEFAULT_LEAD_MS:g}, within the firmware's ring of "
                         f"{fp.BUFFER_ROWS} rows; a dry run and the demo: {DRY_RUN_LEAD_MS:g}, "
                         "since the simulated base is not an MCU: its ring holds a second and more, "
                         "so a stall of this host up to a second changes nothing)")
    fw.add_argument("--silence-ms", type=float, default=DEFAULT_SILENCE_MS, metavar="MS",
                    help="no STATUS page from the firmware this long while streaming is a fault: "
                         "safe stop, exit 1 (default %(default)g: three STATUS periods, at least "
                         "50 ms; raise it for an emulated firmware on a loaded machine)")
    fw.add_argument("--handshake-ms", type=float, default=DEFAULT_HANDSHAKE_MS, metavar="MS",
                    help="how long to wait for the firmware's answer to CONFIG (default %(default)g)")
    fw.add_argument("--no-handshake", dest="handshake", action="store_false",
                    help="send no CONFIG (firmware of protocol 1): live mode, nothing checked")



def check_loop_options(args: argparse.Namespace) -> None:
    """Raises :class:`InputError` for out-of-range loop options."""
    ms = args.max_skipped
    if (isinstance(ms, int) and ms < 0) or (isinstance(ms, str) and ms != AUTO):
        raise InputError(f"must be a number of rows >= 0, none or auto, not {ms}",
                         source="--max-skipped",
                         fix="give e.g. --max-skipped 20, or --max-skipped none")
    if not 0 < getattr(args, "send_timeout_ms", 1.0) <= 60_000:  # also NaN
        raise InputError(f"must be in (0, 60000] ms, not {args.send_timeout_ms:g}",
                         source="--send-timeout-ms",
                         fix="use e.g. --send-timeout-ms 50")
    if not 0 <= args.spin_us <= 1e6:  # also NaN
        raise InputError(f"must be in 0..1000000 us, not {args.spin_us:g}", source="--spin-us",
                         fix="use e.g. --spin-us 200")



class ProgressLine:
    """Live one-line display on a terminal: elapsed / total, row, lateness p99 (recent).

    Called from the session's progress thread, never from the loop's."""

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



def stream_table(table: StreamTable, stream: StreamConfig, link: LinkOptions, args: argparse.Namespace,
                 header: str) -> SessionResult:
    """Run one session with the CLI's progress line and report; returns its result."""
    from ..session import LoopOptions, SessionHooks, run_session
    from .feedbackopts import feedback_options
    check_loop_options(args)
    show_progress = not args.quiet and sys.stderr.isatty()
    progress = ProgressLine(table.rate_hz) if show_progress else None
    try:
        return run_session(table, stream, link, playback=playback_options(args),
                           loop=LoopOptions(spin_ns=int(round(args.spin_us * 1000)),
                                            max_skipped=args.max_skipped),
                           hooks=SessionHooks(progress=progress, on_realtime=print_grants,
                                              announce=lambda: print(header, flush=True)),
                           realtime=args.realtime, source=getattr(args, "source", None),
                           feedback=feedback_options(args, stream.feedback_rate_hz))
    finally:
        if progress is not None:
            with contextlib.suppress(OSError):  # the terminal may be gone (SIGHUP)
                progress.end()



def playback_options(args: argparse.Namespace) -> PlaybackOptions:
    """The handshake and mode options of ``stream`` and ``demo``."""
    from ..session import PlaybackOptions
    return PlaybackOptions(handshake=args.handshake, handshake_ms=args.handshake_ms,
                           mode=args.mode, lead_ms=args.lead_ms, silence_ms=args.silence_ms)


def print_report(session: SessionResult) -> None:
    """The end-of-stream report on stdout; nothing if the terminal is gone (a dropped SSH
    session's SIGHUP): the exit code still says how the stream ended."""
    lines = [session.handshake.line()] if session.handshake is not None else []
    lines += session.stats.lines()
    if session.buffered is not None:
        lines += session.buffered.lines()
    elif session.segments is not None:
        lines += session.segments.lines()
    elif session.stall is not None:
        lines.append(session.stall.line(session.protocol, session.protocol == "native"))
    if session.firmware is not None:
        lines += session.firmware.lines()
    if session.sim is not None:
        lines += session.sim.lines()
    if session.feedback is not None:
        lines += session.feedback.lines()
    lines.append(session.verdict.line())
    try:
        for line in lines:
            print(line)
        sys.stdout.flush()
    except OSError:
        _drop_dead_terminal()


def _drop_dead_terminal() -> None:
    """stdout/stderr went away (EIO after a hangup): write nowhere from now on, so neither
    a later message nor the interpreter's final flush turns into another exit code."""
    devnull = open(os.devnull, "w")
    sys.stdout = sys.stderr = devnull



def exit_code(session: SessionResult) -> int:
    """Print the one-line outcome of a failed or interrupted stream; return the exit code."""
    try:
        return _outcome(session)
    except OSError:  # a terminal that is gone does not change the code
        _drop_dead_terminal()
        return _outcome(session, say=lambda _line: None)


def _outcome(session: SessionResult, say: Any = error) -> int:
    res = session.result
    ahead = (f"{session.buffered.queued_at_stop} rows" if session.buffered is not None else
             f"{session.segments.queued_at_stop} ticks of pieces" if session.segments is not None
             else None)
    if ahead is not None:
        stop = (f"safe stop sent: STOP (reason {res.cause.name.lower()}) at once with "
                f"{ahead} queued ahead; the firmware discarded them and ramps out from its own output"
                if res.stop_sent
                else f"STOP could not be sent: {res.stop_error}")
    else:
        stop = (f"safe stop sent ({res.ramp.count} ramp ticks, STOP reason {res.cause.name.lower()})"
                if res.stop_sent else f"STOP could not be sent: {res.stop_error}")
    code = session.exit_code  # computed with the verdict (streamer.verdict): they never disagree
    if res.error is not None:
        kind = ("" if isinstance(res.error, (TransportError, DeadlineError, FirmwareError))
                else "internal error: ")
        say(f"{kind}{error_text(res.error)}; {stop}")
    elif session.log_error:
        say(session.log_error)
    elif session.signals:
        sig = signal.Signals(session.signals[0])
        row = (session.buffered.rows_sent - session.buffered.queued_at_stop
               if session.buffered is not None else session.segments.played + 1
               if session.segments is not None else res.table.last_index + 1)
        say(f"interrupted by {sig.name} at row {row}/{res.rows}; {stop}")
    return code
