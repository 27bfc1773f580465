"""``omnistream plot MISSION.toml|TABLE.npz -o FIG.png [--split]``: the paper's figures;
``omnistream plot --feedback FILE.csv -o FIG.png``: a feedback log (commanded vs measured per
wheel, the error, the planned path and the odometry)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ..fileio import check_input, check_output
from ..mission import load_mission
from ..table import SetpointTable
from .common import check_suffix, parse_rate
from .planopts import add_plan_options, plan_options, print_warnings

ZIP_MAGIC = b"PK\x03\x04"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="the paper's figures from a mission or a table (PNG)",
                       description="Plot path, heading, curvature 1/R, speed, acceleration, "
                                   "posture, angular velocity and wheel speeds (needs the extra "
                                   "'plot': pip install 'omnistream[plot]').")
    p.add_argument("source", metavar="MISSION.toml|TABLE.npz", nargs="?",
                   help="mission file or table (not with --feedback)")
    p.add_argument("--feedback", metavar="FILE.csv",
                   help="plot a feedback log (`stream --feedback-log FILE.csv`) instead: per "
                        "wheel commanded vs measured and the error, the planned path with the "
                        "odometry over it (the log carries the plan; no mission or table)")
    p.add_argument("-o", "--output", required=True, metavar="FIG.png", help="PNG to write")
    p.add_argument("--split", action="store_true",
                   help="one PNG per figure: FIG_path.png, FIG_heading.png, FIG_speed.png, "
                        "FIG_posture.png, FIG_wheels.png")
    p.add_argument("--rate", help="table rate in Hz for a mission (default: its [stream] rate_hz)")
    p.add_argument("--scale-time", action="store_true",
                   help="plot a mission as `plan --scale-time` would table it: time stretched "
                        "per segment until the wheel limits hold (also [path] scale_time = true)")
    add_plan_options(p)
    p.set_defaults(func=run)


def is_table(path: str) -> bool:
    """A .npz is a zip; anything else is read as a mission file."""
    try:
        with open(path, "rb") as fh:
            return fh.read(4) == ZIP_MAGIC
    except OSError:
        return Path(path).suffix == ".npz"


def check_table_options(args: argparse.Namespace, table: SetpointTable) -> None:
    """A table is plotted as planned: a --rate other than its own, or --scale-time, is refused."""
    if args.rate is not None:
        rate_hz = parse_rate(args.rate, table.rate_hz)
        if abs(rate_hz - table.rate_hz) > 1e-9 * table.rate_hz:
            raise InputError(f"the table was built at {table.rate_hz:g} Hz, not {rate_hz:g} Hz",
                             source=args.source, field="--rate",
                             fix="drop --rate, or plot the mission (or re-plan it at that rate)")
    if args.scale_time:
        raise InputError("a table is plotted as it was planned", source=args.source,
                         field="--scale-time",
                         fix="drop --scale-time, or plot the mission, or re-plan with "
                             "`omnistream plan --scale-time`")


def check_png_name(output: str) -> None:
    """The figures are PNG: an -o that names another format (f.pdf, f.svg) or none would get PNG
    bytes under a name that says otherwise."""
    check_suffix(output, (".png",), "plot writes PNG images")


def check_feedback_options(args: argparse.Namespace) -> None:
    """--feedback draws the log alone: a mission or table, or the options of one, is refused."""
    given = [name for name, on in (("MISSION.toml|TABLE.npz", args.source is not None),
                                   ("--split", args.split), ("--rate", args.rate is not None),
                                   ("--scale-time", args.scale_time),
                                   ("--max-rows", args.max_rows is not None),
                                   ("--allow-posture-overshoot", args.allow_posture_overshoot))
             if on]
    if given:
        raise InputError(f"draws the log alone (it carries the plan's pose), not with "
                         f"{', '.join(given)}", source="--feedback",
                         fix=f"drop {', '.join(given)}, or plot the mission or table separately")


def run_feedback(args: argparse.Namespace) -> int:
    check_feedback_options(args)
    check_output(args.output, inputs=[args.feedback])
    check_png_name(args.output)
    check_input(args.feedback, "feedback log")
    from ..feedback.figure import render_feedback  # matplotlib: only when a figure is drawn
    from ..feedback.logdata import load_feedback_log
    data = load_feedback_log(args.feedback)
    print(f"wrote {render_feedback(data, args.output)}")
    return 0


def run(args: argparse.Namespace) -> int:
    # here, not at parse time: no other command loads the plotting module
    from ..plot import data_from_mission, data_from_table, pyplot, render, split_paths
    pyplot()  # fail on a missing extra before planning anything
    if args.feedback is not None:
        return run_feedback(args)
    if args.source is None:
        raise InputError("names no mission or table to plot", source="omnistream plot",
                         fix="give MISSION.toml or TABLE.npz, or --feedback FILE.csv")
    outputs = split_paths(args.output).values() if args.split else [args.output]
    for out in outputs:
        check_output(out, inputs=[args.source])
    check_png_name(args.output)
    check_input(args.source, "mission or table")  # before is_table opens it (a FIFO would block)
    if is_table(args.source):
        table = SetpointTable.load(args.source)
        check_table_options(args, table)
        data = data_from_table(table, args.source)
    else:
        mission = load_mission(args.source)
        data = data_from_mission(mission, parse_rate(args.rate, mission.stream.rate_hz),
                                 scale_time=True if args.scale_time else None,
                                 **plan_options(args))
        print_warnings(data.report)
    for path in render(data, args.output, split=args.split):
        print(f"wrote {path}")
    return 0
