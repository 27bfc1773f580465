"""``omnistream export TABLE.npz --format csv|c-header|bin -o FILE``: dump a table (SPEC 5)."""

from __future__ import annotations

import argparse

from firmware_protocol.dumps import DumpError, c_header, table_bin

from ..csvdump import table_csv
from ..errors import TableError
from ..fileio import write_atomic
from ..table import SetpointTable

FORMATS = ("csv", "c-header", "bin")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="dump a table as CSV, a C header or a binary blob",
                       description="Dump a setpoint table for firmware or analysis (SPEC section 5).")
    p.add_argument("table", metavar="TABLE.npz", help="table written by `omnistream plan`")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write")
    p.set_defaults(func=run)


def header_comments(table: SetpointTable, path: str) -> list[str]:
    """Provenance lines for the C header's top comment."""
    robot = table.robot
    return [f"Table: {path}; mission: {table.source or '?'} (sha256 {table.mission_sha256})",
            f"Robot: {robot.kind}, {table.n_wheels} wheels (columns w0..w{table.n_wheels - 1}), "
            f"gear_ratio {robot.gear_ratio:g}, directions {list(robot.directions)}"]


def render(table: SetpointTable, fmt: str, path: str) -> str | bytes:
    """The dump of ``table`` in format ``fmt``; raises TableError if it cannot be made."""
    if fmt == "csv":
        return table_csv(table)
    rate_hz, scale, crc32 = table.rate_hz, table.scale_radps_per_lsb, table.crc32
    try:
        if fmt == "c-header":
            return c_header(table.payload_lsb(), comments=header_comments(table, path),
                            rate_hz=rate_hz, scale_radps_per_lsb=scale, crc32=crc32)
        return table_bin(table.payload_lsb(), rate_hz=rate_hz, scale_radps_per_lsb=scale, crc32=crc32)
    except DumpError as err:
        raise TableError(f"cannot be dumped as {fmt}: {err}", source=path,
                         fix="re-plan it with other [stream] settings") from err


def run(args: argparse.Namespace) -> int:
    table = SetpointTable.load(args.table)
    write_atomic(args.output, render(table, args.format, args.table))
    print(f"wrote {args.output} ({args.format}, {table.rows} rows x {table.n_wheels} wheels, "
          f"crc32 0x{table.crc32:08x})")
    return 0
