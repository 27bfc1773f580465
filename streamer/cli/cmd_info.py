"""``omnistream info TABLE.npz``: metadata, checksum and wheel limits of a table."""

from __future__ import annotations

import argparse

from firmware_protocol import INT16_MAX

from ..limits import check_limits
from ..robots import ROBOTS
from ..table import SetpointTable
from ..tablefile import TABLE_FORMAT_VERSION
from .common import limit_lines


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print a table's metadata, checksum and limits",
                       description="Print a setpoint table's metadata, CRC-32 and limit check.")
    p.add_argument("table", metavar="TABLE.npz", help="table written by `omnistream plan`")
    from .planopts import add_segments_option
    add_segments_option(p)
    p.set_defaults(func=run)


def robot_line(table: SetpointTable) -> str:
    """The robot geometry in one line (m, deg)."""
    r = table.robot
    geometry = ROBOTS[r.kind].describe(r)
    return (f"{r.kind}, {table.n_wheels} wheels, wheel_radius {r.wheel_radius_m:g} m, {geometry}, "
            f"gear_ratio {r.gear_ratio:g}, directions {list(r.directions)}")


def info_lines(table: SetpointTable, path: str, segments: str = "summary") -> list[str]:
    """What ``info`` prints, one string per line (``segments``: "summary" or "all")."""
    from .planopts import omitted_line, pick_segments
    payload = table.payload_lsb()
    low, high = int(payload.min()), int(payload.max())
    headroom = INT16_MAX / max(abs(low), abs(high), 1)
    check = check_limits(table.t_s, table.wheel_radps, table.segment, table.rate_hz, table.robot)
    lines = [f"table      {path} (format version {TABLE_FORMAT_VERSION})",
             f"mission    {table.source or '?'} sha256 {table.mission_sha256}",
             f"robot      {robot_line(table)}",
             f"rate       {table.rate_hz:g} Hz, {table.rows} rows, planned T = "
             f"{table.planned_duration_s:.4f} s, last row at t = {table.duration_s:.4f} s",
             f"payload    int16 at {table.scale_radps_per_lsb:g} rad/s per LSB (motor side), "
             f"range {low}..{high} LSB, int16 headroom {headroom:.2f}x",
             f"crc32      0x{table.crc32:08x} (verified against the payload)",
             f"stream     protocol {table.stream.protocol}, base_id 0x{table.stream.base_id:03x}",
             *limit_lines(check)]
    badness = {seg.index: max(seg.speed.value / check.max_wheel_speed_radps,
                              seg.accel.value / check.max_wheel_accel_radps2)
               for seg in check.segments}
    shown = pick_segments(len(table.segments), [badness.get(s.index, 0.0) for s in table.segments],
                          segments)
    for s in table.segments:
        if shown is None or s.index in shown:
            lines.append(f"segment {s.index}  t0 {s.t0_s:.3f} s, duration {s.duration_s:.3f} s, "
                         f"length {s.length_m:.4f} m, time scale {s.time_scale:.4f}, peak wheel "
                         f"{100 * badness.get(s.index, 0.0):.0f} % of its limit")
    lines += omitted_line(len(table.segments), shown, "closest to the wheel limits")
    if table.segments:
        lines.append(f"total      {len(table.segments)} segments, "
                     f"{sum(s.length_m for s in table.segments):.4f} m in "
                     f"{table.planned_duration_s:.4f} s")
    return lines


def run(args: argparse.Namespace) -> int:
    table = SetpointTable.load(args.table)
    print("\n".join(info_lines(table, args.table, args.segments)))
    return 0
