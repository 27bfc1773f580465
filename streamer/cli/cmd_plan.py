"""``omnistream plan MISSION.toml -o TABLE.npz [--rate HZ]``: plan and write the table.

Planner part: the trajectory columns of SPEC section 5, written atomically, and a
per-segment summary.  The summary helpers are separate so that the table
command (wheel columns, limits) can reuse them.
"""

from __future__ import annotations

import argparse
import io
import json
import math

import numpy as np

from ..errors import InputError
from ..fileio import atomic_output
from ..mission import MAX_RATE_HZ, load_mission
from ..planner import Trajectory, TrajectorySamples, plan_trajectory

PLANNER_FORMAT_VERSION = 1
# SPEC section 5 column name -> TrajectorySamples field
TABLE_COLUMNS = {"t": "t_s", "x": "x_m", "y": "y_m", "theta": "theta_rad", "vx": "vx_mps",
                 "vy": "vy_mps", "omega": "omega_radps", "vx_body": "vx_body_mps",
                 "vy_body": "vy_body_mps"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a mission and write the setpoint table",
                       description="Plan a mission (Bezier path, sinusoidal speed law, posture) "
                                   "and write the sampled table as .npz.")
    p.add_argument("mission", help="mission file (TOML)")
    p.add_argument("-o", "--output", required=True, help="table file to write (.npz)")
    p.add_argument("--rate", help="table rate in Hz (default: the mission's [stream] rate_hz)")
    p.set_defaults(func=run)


def parse_rate(text: str | None, default_hz: float) -> float:
    """The --rate option in Hz; raises :class:`InputError` unless 0 < rate <= 20 kHz."""
    if text is None:
        return default_hz
    try:
        rate_hz = float(text)
    except ValueError as err:
        raise InputError(f"must be a number of Hz, not {text!r}", source="--rate",
                         fix="use a rate such as 1000") from err
    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
        raise InputError(f"must be in (0, {MAX_RATE_HZ:g}] Hz, not {text}", source="--rate",
                         fix="use a rate such as 1000") from None
    return rate_hz


def segment_summary_lines(trajectory: Trajectory) -> list[str]:
    """One header line and one line per segment: S, T, A, peak |omega| (SI units)."""
    lines = [f"{'seg':>3} {'S/m':>9} {'T/s':>8} {'v_s/(m/s)':>10} {'v_g/(m/s)':>10} "
             f"{'A/(m/s2)':>9} {'peak|w|/(rad/s)':>15}  posture"]
    for seg in trajectory.segments:
        lines.append(f"{seg.index:>3} {seg.length_m:>9.4f} {seg.duration_s:>8.4f} {seg.v_s_mps:>10.4f} "
                     f"{seg.v_g_mps:>10.4f} {seg.accel_amp_mps2:>9.4f} {seg.peak_omega_radps:>15.4f}  "
                     f"{seg.posture}")
    total_m = sum(seg.length_m for seg in trajectory.segments)
    lines.append(f"total {total_m:.4f} m in {trajectory.duration_s:.4f} s")
    return lines


def planner_arrays(samples: TrajectorySamples) -> dict[str, np.ndarray]:
    """The SPEC section 5 trajectory columns (float64) keyed by their .npz names."""
    return {name: np.ascontiguousarray(getattr(samples, attr), dtype=np.float64)
            for name, attr in TABLE_COLUMNS.items()}


def _write_npz(path: str, arrays: dict[str, np.ndarray], meta: dict) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays, meta=np.array(json.dumps(meta, sort_keys=True)))
    with atomic_output(path) as fh:
        fh.write(buffer.getvalue())


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    rate_hz = parse_rate(args.rate, mission.stream.rate_hz)
    trajectory = plan_trajectory(mission)
    samples = trajectory.sample_at_rate(rate_hz)
    meta = {"format_version": PLANNER_FORMAT_VERSION, "content": "planner", "rate_hz": rate_hz,
            "rows": len(samples), "duration_s": trajectory.duration_s,
            "mission_sha256": mission.sha256, "posture": trajectory.posture}
    _write_npz(args.output, planner_arrays(samples), meta)
    for line in segment_summary_lines(trajectory):
        print(line)
    print(f"wrote {args.output}: {len(samples)} rows at {rate_hz:g} Hz")
    return 0
