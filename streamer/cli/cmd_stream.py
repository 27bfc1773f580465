"""``omnistream stream TABLE.npz|MISSION.toml``: stream a table at a fixed rate (README.md, Safety).

Exit codes: 0 done; 1 bus/port error, the deadline policy, no answer to the
handshake or a buffered underrun (after the safe stop); 2 bad input (a handshake
mismatch too); 128 + the signal number after SIGINT (130), SIGTERM (143),
SIGHUP (129) or SIGQUIT (131), each after the safe stop: ramp to zero, then STOP
frames with reason "operator abort".
"""

from __future__ import annotations

import argparse

import firmware_protocol as fp

from ..errors import InputError
from ..protocolconf import names_help
from .common import parse_rate
from .planopts import add_plan_options, plan_options, warning
from .feedbackopts import add_feedback_options
from .streaming import add_stream_options, check_loop_options, exit_code, print_report, stream_table

EXIT_CODES = ("exit codes: 0 done; 1 bus/port error, --max-skipped abort, no handshake answer "
              "or a buffered underrun; 2 bad input (a handshake mismatch too); "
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
    ser.add_argument("--baud", type=int, help=f"baud rate (default {fp.DEFAULT_SERIAL_BAUD})")
    p.add_argument("--protocol", help=f"{names_help()} (default: the mission's, or native)")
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
    add_feedback_options(p)
    add_plan_options(p)
    p.set_defaults(func=run)


def check_link_args(args: argparse.Namespace) -> None:
    """Options that are given but cannot apply: --baud without --serial, an empty --serial or
    --log (checked before anything is planned or sent; the session checks --log)."""
    if args.baud is not None and args.serial is None:
        raise InputError("sets the line rate of a serial port, and no --serial is given",
                         source="--baud", fix="add --serial DEVICE, or drop --baud (a CAN bus "
                         "takes --bitrate)")
    if args.serial == "":
        raise InputError("is empty", source="--serial",
                         fix="give the serial device, e.g. --serial /dev/ttyACM0")
    if args.log == "":
        raise InputError("is empty, not a file name", source="--log",
                         fix="give a log file, e.g. --log run.log, or drop --log")


def run(args: argparse.Namespace) -> int:
    from ..session import LinkOptions, load_source  # here, not at parse time: plan never loads it
    check_link_args(args)
    link = LinkOptions(interface=args.interface, channel=args.channel, bitrate=args.bitrate,
                       serial_url=args.serial,
                       baud=fp.DEFAULT_SERIAL_BAUD if args.baud is None else args.baud, log_path=args.log,
                       dry_run=args.dry_run, send_timeout_s=args.send_timeout_ms / 1000)
    link.check()
    check_loop_options(args)
    rate_hz = None if args.rate is None else parse_rate(args.rate, 0.0)
    table, stream = load_source(args.source, rate_hz=rate_hz, protocol=args.protocol,
                                base_id=args.base_id, plan_options=plan_options(args),
                                on_warning=warning)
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
