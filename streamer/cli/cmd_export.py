"""``omnistream export TABLE.npz --format csv|c-header|bin|c-segments|bin-segments -o FILE``: dump a
table.

``--prefix NAME`` names the C headers' symbols (two tables in one firmware), ``--units si|lsb``
the CSV's wheel columns.  The segment formats carry the table as per-wheel polynomial pieces
(:mod:`streamer.segments`), within 1 LSB of its int16 payload at every tick.  A table whose last row is not zero is exported with a warning on stderr
(firmware must ramp it to zero; the C header's player does).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from firmware_protocol.dumps import (DEFAULT_PREFIX, DumpError, accel_step_lsb, c_header,
                                     checked_prefix, last_row_nonzero, table_bin)
from firmware_protocol.segdumps import SegmentsDump, body_crc32, segments_bin, segments_c_header

from ..csvdump import CSV_UNITS, table_csv
from ..errors import TableError
from ..fileio import check_output, write_atomic
from ..segments import SegmentFit, fit_payload
from ..table import SetpointTable
from .common import check_suffix

SEGMENT_FORMATS = ("c-segments", "bin-segments")
FORMATS = ("csv", "c-header", "bin", *SEGMENT_FORMATS)
SUFFIXES = {"csv": (".csv",), "c-header": (".h", ".hpp", ".hh"), "bin": (".bin",),
            "c-segments": (".h", ".hpp", ".hh"), "bin-segments": (".bin",)}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="dump a table as CSV, a C header or a binary blob, as rows or "
                                      "as polynomial segments",
                       description="Dump a setpoint table for firmware or analysis.")
    p.add_argument("table", metavar="TABLE.npz", help="table written by `omnistream plan`")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write")
    p.add_argument("--prefix", type=_prefix, default=DEFAULT_PREFIX, metavar="NAME",
                   help="c-header: names <NAME>_table, <NAME>_TABLE_*; c-segments: <NAME>_segments, "
                        "<NAME>_SEGMENTS_* (default %(default)s)")
    p.add_argument("--units", choices=CSV_UNITS, default="si",
                   help="csv wheel columns: si = rad/s at the wheel (default), lsb = motor-side "
                        "int16 controller units as sent")
    p.set_defaults(func=run)


def _prefix(text: str) -> str:
    try:
        return checked_prefix(text)
    except DumpError as err:
        raise argparse.ArgumentTypeError(f"{err} (e.g. --prefix left)") from err


def header_comments(table: SetpointTable, path: str) -> list[str]:
    """Provenance lines for the C header's top comment."""
    robot = table.robot
    return [f"Table: {path}; mission: {table.source or '?'} (sha256 {table.mission_sha256})",
            f"Robot: {robot.kind}, {table.n_wheels} wheels (columns w0..w{table.n_wheels - 1}), "
            f"gear_ratio {robot.gear_ratio:g}, directions {list(robot.directions)}"]


def table_accel_step_lsb(table: SetpointTable) -> int:
    """The table's accel step per tick in LSB (max_wheel_accel at the motor over one tick)."""
    robot = table.robot
    return accel_step_lsb(robot.max_wheel_accel_radps2, robot.gear_ratio, table.rate_hz,
                          table.scale_radps_per_lsb)


def table_max_speed_lsb(table: SetpointTable) -> int:
    """The robot's max_wheel_speed at the motor in LSB, rounded down."""
    robot = table.robot
    return math.floor(robot.max_wheel_speed_radps * robot.gear_ratio / table.scale_radps_per_lsb)


def render_segments(table: SetpointTable, fmt: str, path: str, *,
                    prefix: str = DEFAULT_PREFIX) -> tuple[str | bytes, SegmentFit]:
    """The c-segments / bin-segments dump of ``table`` and the fit it holds; TableError if it
    cannot be made."""
    fit = fit_payload(table.payload_lsb())
    dump = SegmentsDump(fit.words(), rows=table.rows, wheels=table.n_wheels, rate_hz=table.rate_hz,
                        scale_radps_per_lsb=table.scale_radps_per_lsb,
                        accel_step_lsb=table_accel_step_lsb(table), table_crc32=table.crc32)
    try:
        if fmt == "c-segments":
            return segments_c_header(dump, max_speed_lsb=table_max_speed_lsb(table),
                                     mission_sha256=table.mission_sha256, prefix=prefix,
                                     comments=header_comments(table, path)), fit
        return segments_bin(dump), fit
    except DumpError as err:
        raise TableError(f"cannot be dumped as {fmt}: {err}", source=path,
                         fix="re-plan it with other [stream] settings") from err


def render(table: SetpointTable, fmt: str, path: str, *, prefix: str = DEFAULT_PREFIX,
           units: str = "si") -> str | bytes:
    """The dump of ``table`` in format ``fmt``; raises TableError if it cannot be made."""
    if fmt == "csv":
        return table_csv(table, units)
    if fmt in SEGMENT_FORMATS:
        return render_segments(table, fmt, path, prefix=prefix)[0]
    rate_hz, scale, crc32 = table.rate_hz, table.scale_radps_per_lsb, table.crc32
    try:
        if fmt == "c-header":
            max_speed = table_max_speed_lsb(table)
            return c_header(table.payload_lsb(), comments=header_comments(table, path),
                            prefix=prefix, accel_step_lsb=table_accel_step_lsb(table),
                            max_speed_lsb=max_speed, mission_sha256=table.mission_sha256,
                            rate_hz=rate_hz, scale_radps_per_lsb=scale, crc32=crc32)
        return table_bin(table.payload_lsb(), rate_hz=rate_hz, scale_radps_per_lsb=scale,
                         crc32=crc32)
    except DumpError as err:
        raise TableError(f"cannot be dumped as {fmt}: {err}", source=path,
                         fix="re-plan it with other [stream] settings") from err


def run(args: argparse.Namespace) -> int:
    check_output(args.output, inputs=[args.table])
    named = [f for f, suffixes in SUFFIXES.items() if Path(args.output).suffix.lower() in suffixes]
    what = {"csv": "CSV text", "c-header": "a C header", "bin": "a binary blob",
            "c-segments": "a C header of segments", "bin-segments": "a binary blob of segments"
            }[args.format]
    check_suffix(args.output, SUFFIXES[args.format], f"--format {args.format} writes {what}",
                 f", or give --format {named[0]}" if named else "")
    table = SetpointTable.load(args.table)
    fit: SegmentFit | None = None
    if args.format in SEGMENT_FORMATS:
        content, fit = render_segments(table, args.format, args.table, prefix=args.prefix)
    else:
        content = render(table, args.format, args.table, prefix=args.prefix, units=args.units)
    write_atomic(args.output, content, inputs=[args.table])
    moving = last_row_nonzero(table.payload_lsb())
    if moving and args.format != "csv":
        values = ", ".join(f"w{i} = {v}" for i, v in moving)
        print(f"warning: {args.table}: the last row is not zero ({values} LSB): firmware that "
              f"plays this table must ramp to zero after it (the c-header and c-segments players do)",
              file=sys.stderr)
    if fit is not None:
        print(f"wrote {args.output} ({args.format}, {table.rows} rows x {table.n_wheels} wheels as "
              f"{fit.pieces} pieces within 1 LSB, {fit.body_bytes} bytes: "
              f"{2 * table.rows * table.n_wheels / fit.body_bytes:.1f}x smaller than the int16 rows; "
              f"body crc32 0x{body_crc32(fit.words()):08x}, table crc32 0x{table.crc32:08x})")
        return 0
    print(f"wrote {args.output} ({args.format}, {table.rows} rows x {table.n_wheels} wheels, "
          f"crc32 0x{table.crc32:08x})")
    return 0
