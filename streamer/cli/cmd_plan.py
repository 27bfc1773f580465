"""``omnistream plan MISSION.toml -o TABLE.npz [--rate HZ]``: plan and write the table.

Plans the mission, tabulates the wheel speeds (inverse kinematics), checks the
wheel limits per segment and writes the full :class:`SetpointTable` atomically.
A table that exceeds the limits is not written (exit 2) unless ``--scale-time``
stretches time to fit or ``--allow-violations`` says to write it anyway.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

import firmware_protocol as fp

from ..errors import PlanningError
from ..fileio import check_output
from ..limits import PlanReport
from ..mission import Mission, load_mission
from ..mission_checks import check_stream_rate
from ..planner import Trajectory
from ..table import SetpointTable
from ..tablebuild import build_table
from .common import check_suffix, limit_lines, parse_rate
from .planopts import (add_plan_options, add_segments_option, omitted_line, pick_segments,
                       plan_options, print_warnings)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a mission and write the setpoint table",
                       description="Plan a mission (Bezier path, speed law: the paper's sinusoidal "
                                   "one or the fastest the wheel limits allow, posture) and write "
                                   "the sampled table as .npz.")
    p.add_argument("mission", help="mission file (TOML)")
    p.add_argument("-o", "--output", required=True, help="table file to write (.npz)")
    p.add_argument("--rate", help="table rate in Hz, 1..20000, at least 100 for the native protocol "
                                  "(default: the mission's [stream] rate_hz)")
    p.add_argument("--scale-time", action="store_true",
                   help="stretch time per segment (same path) until the wheel limits hold "
                        "(also [path] scale_time = true)")
    p.add_argument("--allow-violations", action="store_true",
                   help="write the table even if it exceeds max_wheel_speed / max_wheel_accel")
    add_plan_options(p)
    add_segments_option(p)
    p.set_defaults(func=run)


def segment_badness(report: PlanReport) -> list[float]:
    """Per segment, the larger of peak wheel speed and acceleration over their limits."""
    check = report.limits
    return [max(seg.speed.value / check.max_wheel_speed_radps,
                seg.accel.value / check.max_wheel_accel_radps2) for seg in check.segments]


def segment_summary_lines(trajectory: Trajectory, shown: list[int] | None = None) -> list[str]:
    """A header and one line per segment (those in ``shown``, default all): S, T, speeds, the
    peak body angular velocity |omega|, the posture and the speed law's own one-line
    description (SI units); then the totals."""
    lines = [f"{'seg':>3} {'S/m':>9} {'T/s':>8} {'v_s/(m/s)':>10} {'v_g/(m/s)':>10} "
             f"{'body|omega|/(rad/s)':>19}  {'posture':<9}  speed law"]
    for seg in trajectory.segments:
        if shown is not None and seg.index not in shown:
            continue
        lines.append(f"{seg.index:>3} {seg.length_m:>9.4f} {seg.duration_s:>8.4f} {seg.v_s_mps:>10.4f} "
                     f"{seg.v_g_mps:>10.4f} {seg.peak_omega_radps:>19.4f}  {seg.posture:<9}  "
                     f"{seg.speed.describe()}")
    lines += omitted_line(len(trajectory.segments), shown, "closest to the wheel limits")
    total_m = sum(seg.length_m for seg in trajectory.segments)
    lines.append(f"total {len(trajectory.segments)} segments, {total_m:.4f} m in "
                 f"{trajectory.duration_s:.4f} s")
    return lines


def law_comparison_line(mission: Mission, report: PlanReport, rate_hz: float) -> list[str]:
    """For a ``fastest`` plan: its traverse time, and the paper's law's for the same waypoints
    (same path and posture law, in time), when that law can plan them within the wheel limits."""
    if mission.path.speed != "fastest":
        return []
    head = f"fastest: {report.duration_s:.2f} s; the paper's law: "
    if any(not math.isfinite(wp.speed_mps) for wp in mission.waypoints):
        return [head + "needs a v at every waypoint"]
    wps = mission.waypoints
    stops = [i for i, (a, b) in enumerate(zip(wps, wps[1:])) if a.speed_mps + b.speed_mps <= 0.0]
    if stops:
        return [head + f"undefined (v = 0 at both ends of segment {stops[0]})"]
    paper = dataclasses.replace(mission, path=dataclasses.replace(mission.path, speed="paper"))
    try:
        _table, paper_report = build_table(paper, rate_hz=rate_hz, scale_time=False)
    except PlanningError as err:
        return [head + f"cannot plan these waypoints ({err.message})"]
    if not paper_report.ok:
        worst = max(segment_badness(paper_report))
        return [head + f"{paper_report.duration_s:.2f} s, over the wheel limits (x{worst:.3f})"]
    return [head + f"{paper_report.duration_s:.2f} s"]


def limit_table_lines(report: PlanReport, shown: list[int] | None = None) -> list[str]:
    """Per-segment peak wheel speed and acceleration (rad/s, rad/s^2 at the wheel) and verdict."""
    check = report.limits
    lines = ["wheel limits per segment (at the wheel; accel by finite differences of the table):",
             f"{'seg':>3} {'wheel|w|/(rad/s)':>16} {'t/s':>8} {'wheel':>5} "
             f"{'wheel|dw/dt|/(rad/s2)':>21} {'t/s':>8} {'wheel':>5}  check"]
    bad = {(v.segment, v.quantity) for v in check.violations}
    for seg in check.segments:
        if shown is not None and seg.index not in shown:
            continue
        verdict = ", ".join(q + " EXCEEDED" for q in ("speed", "accel") if (seg.index, q) in bad)
        lines.append(f"{'#' + str(seg.index):>3} {seg.speed.value:>16.3f} {seg.speed.t_s:>8.3f} "
                     f"{'w' + str(seg.speed.wheel):>5} {seg.accel.value:>21.3f} "
                     f"{seg.accel.t_s:>8.3f} {'w' + str(seg.accel.wheel):>5}  {verdict or 'ok'}")
    lines += omitted_line(len(check.segments), shown, "closest to the wheel limits")
    return lines + limit_lines(check)


def stretch_lines(report: PlanReport) -> list[str]:
    """How much --scale-time stretched the mission, and what it fixed."""
    if not report.stretched:
        return []
    total = report.duration_s / report.unscaled_duration_s
    per_segment = ", ".join(f"{k:.4f}" for k in report.segment_stretch)
    lines = [f"time stretched to hold the wheel limits (same path): {report.unscaled_duration_s:.4f} s "
             f"-> {report.duration_s:.4f} s (x{total:.4f}); per segment x {per_segment}"]
    if report.unscaled_limits is not None:
        lines += [f"  fixed: {v.describe()}" for v in report.unscaled_limits.violations]
    return lines


def payload_line(table: SetpointTable) -> str:
    payload = table.payload_lsb()
    peak_lsb = int(np.max(np.abs(payload.astype(np.int32))))
    return (f"payload int16 at {table.scale_radps_per_lsb:g} rad/s per LSB (motor side): "
            f"peak {peak_lsb} LSB of {fp.INT16_MAX}, crc32 0x{table.crc32:08x}")


def violation_error(mission: Mission, report: PlanReport) -> PlanningError:
    first = report.violations[0]
    segments = sorted({v.segment for v in report.violations})
    return PlanningError(
        f"{len(report.violations)} wheel-limit violation(s) in segment(s) "
        f"{', '.join(map(str, segments))}, first {first.describe()}; no table written",
        source=mission.source, field="robot.max_wheel_speed" if first.quantity == "speed"
        else "robot.max_wheel_accel",
        fix="pass --scale-time (or set [path] scale_time = true) to stretch time on the same path, "
            "raise the limit, or pass --allow-violations to write the table anyway")


def run(args: argparse.Namespace) -> int:
    check_output(args.output, inputs=[args.mission])
    check_suffix(args.output, (".npz",), "plan writes the table as an .npz archive",
                 "; for CSV, a C header or a blob, export the table: omnistream export "
                 "TABLE.npz --format csv|c-header|bin -o FILE")
    mission = load_mission(args.mission)
    rate_hz = parse_rate(args.rate, mission.stream.rate_hz)
    check_stream_rate(mission.stream.protocol, rate_hz, source=mission.source, field="--rate")
    options = plan_options(args)
    table, report = build_table(mission, rate_hz=rate_hz,
                                scale_time=True if args.scale_time else None, **options)
    print_warnings(report)
    shown = pick_segments(len(report.trajectory.segments), segment_badness(report), args.segments)
    for line in [*segment_summary_lines(report.trajectory, shown),
                 *law_comparison_line(mission, report, rate_hz), *limit_table_lines(report, shown),
                 *stretch_lines(report), payload_line(table)]:
        print(line)
    if not report.ok and not args.allow_violations:
        raise violation_error(mission, report)
    table.save(args.output)
    verdict = "within limits" if report.ok else "LIMITS EXCEEDED (--allow-violations)"
    print(f"wrote {args.output}: {table.rows} rows x {table.n_wheels} wheels at {rate_hz:g} Hz, "
          f"{verdict}")
    return 0
