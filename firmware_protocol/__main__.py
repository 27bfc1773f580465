"""Command line of firmware_protocol:

    python -m firmware_protocol generate          rewrite the DBC, C header and PROTOCOL.md
    python -m firmware_protocol check             exit 1 if any of them is stale
    python -m firmware_protocol busload --wheels 4 --rate 1000 --bitrate 1000000 [--baud 1000000]
    python -m firmware_protocol busload --segments TABLE.bin [--bitrate B] [--baud N] [--window-ms MS]
                                              the same for a table exported as bin-segments
    python -m firmware_protocol emulate (--can CHANNEL | --serial PATH [--baud N] | --pty PATH) --wheels N
        [--rate HZ] [--accel-step LSB] [--mode live|buffered|segments] [--log FILE.csv] [--duration S]
        [--scale S] [--clock-ppm P]           the C receiver as a firmware on this machine
    python -m firmware_protocol emulate --target lm3s6965evb (--pty PATH | --serial PATH) ...
                                              the same as ARM firmware under QEMU
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence

from . import emulator
from .busload import busload_report
from .definition import DEFAULT_CAN_BITRATE, DEFAULT_SERIAL_BAUD, MAX_WHEELS, REFILL_ROWS_PER_TICK
from .errors import ProtocolError
from .generate import REGENERATE_COMMAND, generate, stale_files


# The ranges a bus-load question makes sense in (beyond them the answer is astronomic digits).
RATE_RANGE_HZ = (1e-3, 1e6)
CAN_BITRATE_RANGE = (10_000.0, 1_000_000.0)  # classic CAN: the native protocol's frames
BAUD_RANGE = (50.0, 100e6)


def _number(text: str, lo: float, hi: float, *, lo_inclusive: bool = True) -> float:
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from err
    if not (math.isfinite(value) and (lo <= value if lo_inclusive else lo < value) and value <= hi):
        if math.isinf(hi):
            raise argparse.ArgumentTypeError(f"{text!r} must be a finite number "
                                             f"{'>=' if lo_inclusive else '>'} {lo:g}")
        raise argparse.ArgumentTypeError(f"{text!r} must be in {lo:g}..{hi:g}")
    return value


def _positive_number(text: str) -> float:
    return _number(text, 0.0, math.inf, lo_inclusive=False)


def _rate(text: str) -> float:
    return _number(text, *RATE_RANGE_HZ)


def _feedback_rate(text: str) -> float:
    return _number(text, 0.0, RATE_RANGE_HZ[1])


def _bitrate(text: str) -> float:
    return _number(text, *CAN_BITRATE_RANGE)


def _baud(text: str) -> float:
    return _number(text, *BAUD_RANGE)


def _wheel_count(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= MAX_WHEELS:
        raise argparse.ArgumentTypeError(f"{text!r}: the protocol carries 1..{MAX_WHEELS} wheels")
    return int(text)


class _OneLineParser(argparse.ArgumentParser):
    """Errors are one line with a fix (exit 2), not the usage block."""

    def error(self, message: str):  # type: ignore[override,unused-ignore]
        self.exit(2, f"{self.prog}: error: {message} (fix: `{self.prog} --help` lists the "
                     "arguments)\n")


def _row_count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: rows per tick must be an integer >= 1")
    return int(text)


def _parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(prog="python -m firmware_protocol",
                                     description="omnistream native wire protocol tools")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("generate", help="rewrite omnistream.dbc, c/omni_protocol.h and PROTOCOL.md")
    sub.add_parser("check", help="exit 1 if a generated file is stale")
    load = sub.add_parser("busload", help="worst-case bus load of the native protocol")
    load.add_argument("--wheels", type=_wheel_count, default=4)
    load.add_argument("--rate", type=_rate, default=1000.0, help="tick rate, Hz")
    load.add_argument("--bitrate", type=_bitrate, default=float(DEFAULT_CAN_BITRATE),
                      help="CAN bit/s (classic CAN: 10000..1000000)")
    load.add_argument("--baud", type=_baud, default=float(DEFAULT_SERIAL_BAUD), help="UART baud")
    load.add_argument("--feedback-rate", type=_feedback_rate, default=0.0,
                      help="Hz of firmware FEEDBACK+STATUS on the same CAN bus (default 0)")
    load.add_argument("--refill-rows", type=_row_count, default=REFILL_ROWS_PER_TICK,
                      help=f"buffered mode: queued rows per tick period at most (default {REFILL_ROWS_PER_TICK})")
    load.add_argument("--segments", metavar="TABLE.bin",
                      help="segments mode: the load of this table's pieces (omnistream export --format "
                           "bin-segments); its rate and wheels come from the file")
    load.add_argument("--window-ms", type=_positive_number, default=100.0,
                      help="segments: the window the busiest stretch of pieces is sent in (default 100)")
    emulate = sub.add_parser("emulate", help="run the C receiver as a firmware against a CAN "
                             "interface or a serial port, logging every tick",
                             description="Build the C reference receiver with the system C "
                             "compiler (cached) and run it on its own clock; one CSV row per "
                             "firmware tick (--log), a summary line on stderr at the end.")
    emulator.add_arguments(emulate, _positive_number, _wheel_count)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 = bad arguments, 1 = stale files)."""
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except BrokenPipeError:  # `... | head`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _run(args: argparse.Namespace) -> int:
    try:
        if args.command == "generate":
            for path in generate():
                print(f"wrote {path}")
        elif args.command == "check":
            stale = stale_files()
            if stale:
                print(f"stale: {', '.join(stale)}; run {REGENERATE_COMMAND}", file=sys.stderr)
                return 1
            print("generated files are up to date")
        elif args.command == "emulate":
            return _emulate(args)
        elif args.segments is not None:
            print(_segments_busload(args))
        else:
            print(busload_report(args.wheels, args.rate, args.bitrate, args.baud, args.feedback_rate,
                                 args.refill_rows))
    except emulator.EmulatorError as err:
        print(str(err), file=sys.stderr)
        return err.code
    except ProtocolError as err:
        print(f"firmware_protocol: {err}", file=sys.stderr)
        return 2
    return 0


def _segments_busload(args: argparse.Namespace) -> str:
    from .segdumps import read_segments_bin
    from .segload import segments_report
    from .segments import SegmentError
    try:
        with open(args.segments, "rb") as handle:
            blob = read_segments_bin(handle.read())
    except (OSError, SegmentError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise ProtocolError(f"busload --segments {args.segments}: {reason} (fix: name a file made by "
                            "omnistream export TABLE.npz --format bin-segments -o FILE.bin)") from err
    rate_hz = blob.rate_mhz / 1000.0
    head = (f"segments mode, {len(blob.wheels)} wheels at {rate_hz:g} Hz, {blob.rows} ticks, "
            f"{sum(len(w) for w in blob.wheels)} pieces")
    return head + "\n" + segments_report(blob.wheels, rate_hz, args.bitrate, args.baud, args.window_ms)


def _emulate(args: argparse.Namespace) -> int:
    cfg = emulator.config_from_args(args)
    if args.target == "lm3s6965evb":
        from . import qemu_target
        return qemu_target.run(cfg)
    return emulator.run(cfg)


if __name__ == "__main__":
    sys.exit(main())
