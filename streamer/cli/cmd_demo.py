"""``omnistream demo``: the paper's case study (Table 3), planned and dry-run streamed.

The first thing a new user runs: it plans ``examples/table3.toml`` at 1 kHz,
streams it through the real loop onto python-can's virtual bus, where a
simulated base decodes the frames with ``firmware_protocol`` only, and reports
the timing, the verdict and where the simulated base ended up against the plan.
It asks for real-time scheduling (as ``stream --realtime`` does, undone when the
stream ends) and says what it got; ``--no-realtime`` skips that.  Like every dry
run it does not abort on a host stall (``--max-skipped`` defaults to none here):
the simulated firmware's watchdog trips and the skipped rows are counted and the
verdict line says ``degraded`` with what would help, so the demo stays a report
on a machine that stalls.
"""

from __future__ import annotations

import argparse
from typing import Any

from .. import examples
from ..mission import load_mission
from .common import limit_lines, parse_rate
from .feedbackopts import add_feedback_options
from .streaming import add_stream_options, exit_code, print_report, stream_table

DEMO_EXAMPLE = "table3"
POSE_TOLERANCE_MM = 1.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the paper's case study, planned and dry-run streamed at 1 kHz",
                       description="Plan the paper's Table 3 case study and stream it at 1 kHz to a "
                                   "simulated base on python-can's virtual bus, with a report.")
    p.add_argument("--rate", help="stream rate in Hz (default 1000)")
    add_stream_options(p)
    add_feedback_options(p)
    p.add_argument("--no-realtime", dest="realtime", action="store_false",
                   help="do not ask for SCHED_FIFO, mlockall and a CPU affinity")
    # the demo shows the best timing this machine allows; it says what it was granted
    p.set_defaults(func=run, realtime=True)


def run(args: argparse.Namespace) -> int:
    from ..session import LinkOptions  # here, not at parse time: plan never loads it
    from ..tablebuild import build_table
    from ..mission_checks import check_stream_rate
    mission = load_mission(examples.path(DEMO_EXAMPLE))
    rate_hz = parse_rate(args.rate, 1000.0)
    check_stream_rate(mission.stream.protocol, rate_hz, source="demo", field="--rate")
    table, report = build_table(mission, rate_hz=rate_hz)
    print(f"plan           {examples.summary(DEMO_EXAMPLE)}")
    print(f"               {len(mission.waypoints) - 1} segments, {table.rows} rows, "
          f"{table.duration_s:.3f} s at {table.rate_hz:g} Hz")
    for line in limit_lines(report.limits):
        print(f"               {line}")
    session = stream_table(table, mission.stream, LinkOptions(dry_run=True), args,
                           "stream         dry run: python-can virtual bus -> simulated base "
                           "(decodes with firmware_protocol only)")
    print_report(session)
    code = exit_code(session)
    if session.sim is not None:
        print(result_line(session, table.rows))
    return code


def result_line(session: Any, rows: int) -> str:
    """The demo's verdict: pose errors, and in buffered mode what the lead absorbed."""
    sim = session.sim
    verdict = "within" if sim.pose_error_mm < POSE_TOLERANCE_MM else "NOT within"
    gap_mm = abs(sim.realtime_pose_error_mm - sim.pose_error_mm)
    where = ("planned final pose" if sim.stop_row == rows - 1
             else f"planned pose at row {sim.stop_row + 1}, where the stream stopped")
    head = (f"result         the simulated base ended {sim.pose_error_mm:.3f} mm from the {where} "
            f"({verdict} {POSE_TOLERANCE_MM:g} mm); in real time "
            f"{sim.realtime_pose_error_mm:.3f} mm")
    buf = session.buffered or session.segments
    if buf is None:
        return (f"{head} with {sim.watchdog_trips} watchdog trips (what this host's timing would "
                "have cost an open-loop base)")
    lost = ("the firmware lost nothing" if not (sim.holes or sim.underruns or sim.watchdog_trips)
            and sim.rows_in_order else
            f"the firmware lost {sim.holes} {'ticks' if sim.segments else 'rows'} to holes, "
            f"{sim.underruns} underruns, {sim.watchdog_trips} watchdog trips")
    how = "as segments" if sim.segments else "buffered"
    return (f"{head} ({gap_mm:.3f} mm off the commanded rows); {how}, the host stalled up to "
            f"{buf.late_max_ms:.0f} ms ({buf.stalled_ms:.0f} ms in all) and {lost}")
