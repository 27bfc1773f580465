#!/usr/bin/env python3
"""Benchmark: plan + IK + encode, time to first frame and frames memory, against
per-sample Python baselines in the same run.

    python3 tools/bench_planner.py [--sizes 1000,10000,100000,1000000] [--json FILE]

Tables of 1k .. 1M rows come from the paper's Table 3 mission scaled up both ways:
more waypoints (copies of its seven waypoints, chained end to start) and a higher
rate.  For each size: the median wall time of ``plan_trajectory``, ``sample_at_rate``,
``Kinematics.inverse``, the whole ``build_table`` (plan + IK + limit check + int16
payload: the "plan + IK" figure), the native adapter's frames (one array of raw
``struct can_frame`` records) against one ``can.Message`` per frame (the previous
layout), the frames' memory against the table's own bytes, and peak memory of build +
encode by tracemalloc.

Two scalar baselines (tools/bench_scalar.py) compute the same eight columns as the
table, one sample at a time in plain Python: ``fit`` evaluates the planner's own
piecewise-polynomial u(s) per sample, ``newton`` solves u(s) by Newton on the
arc-length integral per sample.  ``vec_x`` = scalar fit rows / numpy rows (build_table's
work after planning: columns, IK, limit check, payload): the vectorisation gain, same algorithm; ``algo_x`` = scalar newton / scalar fit:
the algorithm gain, both scalar; ``speedup`` = the newton baseline (plan + rows) over
build.  At every size the baselines plan all segments and tabulate the first
``--baseline-rows`` rows (their per-row cost is extrapolated to the rest, marked ``*``),
interleaved with the numpy runs so a slow spell hits all; both baselines' rows are
checked against the numpy result (1e-9 relative, payload and CAN frames exact)
before any figure is printed.

The case study with ``[path] speed = "fastest"`` (posture ``cycloidal``, the waypoints' ``v`` as
bounds): ``plan_trajectory`` and ``build_table`` against the paper's law on the same waypoints,
interleaved; ``fastest/paper`` is the ratio of the plan times (target: at most 3).

Time to first frame (tools/bench_firstframe.py): the case study's mission file
(streamer/examples/table3.toml) to its first frame handed to python-can's virtual bus,
in this process (parse, plan, IK, limit check, encode, open the bus, the loop's first
deadline), at its own 1 kHz and at the rate that gives it ``--first-frame-rows`` rows.
Polynomial segments (tools/bench_segments.py): for the three examples (and the case study at
100,000 rows when the sizes reach that far), the piece count, the bytes against the int16 rows
(x smaller) and the fit time against the build time of the same table, interleaved.
Timings on a shared machine are noisy: compare the ratios, measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tracemalloc
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_common as bc  # noqa: E402  (puts the repository on sys.path)

import numpy as np  # noqa: E402

import firmware_protocol as fp  # noqa: E402
from streamer.examples import path as example_path  # noqa: E402
from streamer.kinematics import Kinematics  # noqa: E402
from streamer.mission import Mission, load_mission  # noqa: E402
from streamer.planner import plan_trajectory  # noqa: E402
from streamer.table import SetpointTable  # noqa: E402
from streamer.kinematics import controller_radps  # noqa: E402
from streamer.tablebuild import _tabulate, build_table  # noqa: E402

import bench_firstframe as ff  # noqa: E402
import bench_scalar  # noqa: E402
import bench_segments  # noqa: E402

DEFAULT_SIZES = (1_000, 10_000, 100_000, 1_000_000)
TARGET_ROWS_PER_S, TARGET_AT_ROWS = 5e6, 100_000
TARGET_SPEEDUP, TARGET_TABLE3_S, TARGET_MEMORY_RATIO = 100.0, 0.020, 2.0
TARGET_FIRST_FRAME_S, TARGET_FRAMES_OVER_TABLE = 0.030, 1.0
TARGET_FASTEST_OVER_PAPER = 3.0
MESSAGES_UP_TO_ROWS = 100_000  # the can.Message baseline above this would take GBs: not run
AGREEMENT_REL = 1e-9
ROWS_PER_COPY_1KHZ = 10_000  # Table 3 lasts 10.7 s: add a copy of its waypoints per ~10k rows


def table3() -> Mission:
    return load_mission(example_path("table3"))


def scaled_mission(base: Mission, copies: int) -> Mission:
    """``base`` with ``copies`` of its waypoints, each shifted so it starts where the last ended."""
    wps = base.waypoints
    dx_m, dy_m = wps[-1].x_m - wps[0].x_m, wps[-1].y_m - wps[0].y_m
    chained = list(wps)
    for k in range(1, copies):
        chained += [dataclasses.replace(w, x_m=w.x_m + k * dx_m, y_m=w.y_m + k * dy_m) for w in wps[1:]]
    return dataclasses.replace(base, waypoints=tuple(chained))


def case_for(rows: int) -> tuple[Mission, float]:
    """A mission and a rate that give ``rows`` rows: ~1 copy per 10k rows, then the rate."""
    copies = max(1, round((rows / ROWS_PER_COPY_1KHZ) ** 0.5)) if rows > ROWS_PER_COPY_1KHZ else 1
    mission = scaled_mission(table3(), copies)
    duration_s = plan_trajectory(mission).duration_s
    return mission, (rows - 1) / duration_s


def table_bytes(table: SetpointTable) -> int:
    """The table's own arrays: state columns, wheel speeds, segment index and int16 payload."""
    arrays = [table.t_s, table.x_m, table.y_m, table.theta_rad, table.vx_mps, table.vy_mps,
              table.omega_radps, table.vx_body_mps, table.vy_body_mps, table.wheel_radps,
              table.segment, table.payload_lsb()]
    return int(sum(a.nbytes for a in arrays))


def build_and_encode(mission: Mission, rate_hz: float) -> tuple[SetpointTable, Any]:
    table, _report = build_table(mission, rate_hz=rate_hz)
    return table, encode(table)


def encode(table: SetpointTable) -> Any:
    flags = np.full(table.rows, int(fp.Flag.ENABLE), dtype=np.uint8)
    flags[-1] |= int(fp.Flag.LAST)
    return fp.encode_can_ticks(table.payload_lsb(), 0, flags)


def peak_memory_bytes(fn: Callable[[], Any]) -> int:
    """Peak traced allocation (numpy's included) while ``fn`` runs; the result is dropped first."""
    tracemalloc.start()
    try:
        result = fn()
        peak = tracemalloc.get_traced_memory()[1]
        del result
    finally:
        tracemalloc.stop()
    return peak


def time_stages(mission: Mission, rate_hz: float, repeats: int) -> dict[str, Any]:
    """Median times (s) of the stages inside build_table: plan, sample, IK."""
    kin = Kinematics.from_robot(mission.robot)
    plan_s, trajectory = bc.time_median_s(lambda: plan_trajectory(mission), repeats)
    sample_s, samples = bc.time_median_s(lambda: trajectory.sample_at_rate(rate_hz), repeats)
    ik_s, _ = bc.time_median_s(lambda: kin.inverse(samples.vx_body_mps, samples.vy_body_mps,
                                                   samples.omega_radps), repeats)
    return {"plan_s": plan_s, "sample_s": sample_s, "ik_s": ik_s, "_trajectory": trajectory}


def numpy_rows(trajectory: Any, kin: Kinematics, mission: Mission, rate_hz: float) -> np.ndarray:
    """build_table's per-row work on a planned trajectory: the table's columns, IK, the limit
    check and the int16 payload (what the scalar baselines do per row)."""
    columns, _check = _tabulate(trajectory, kin, rate_hz, mission.robot)
    lsb = controller_radps(columns["wheel_radps"], mission.robot)
    lsb /= mission.stream.scale_radps_per_lsb
    return np.rint(lsb).astype(np.int16)


def check_rows(rows: int) -> list[int]:
    """About 200 evenly spread rows, both ends included."""
    return sorted(set(np.linspace(0, rows - 1, min(rows, 200)).round().astype(int).tolist()))


def check_agreement(table: SetpointTable, trajectory: Any, scalar: bench_scalar.ScalarTable) -> float:
    """Baseline vs numpy on rows of the baseline's part: columns and wheels to 1e-9 (relative),
    payload and CAN frames exact, per-segment wheel peaks (full tables only) to 1e-9."""
    probe = len(scalar.wheel_radps)
    rows = check_rows(probe)
    samples = trajectory.sample(table.t_s[:probe])
    worst = bench_scalar.compare(scalar, samples, table.wheel_radps, table.payload_lsb(), rows)
    if probe == table.rows:
        for (s_speed, s_accel), (n_speed, n_accel) in zip(scalar.peaks, _numpy_peaks(table)):
            worst = max(worst, abs(s_speed - n_speed) / max(1.0, n_speed),
                        abs(s_accel - n_accel) / max(1.0, n_accel))
    records = encode(table).records()  # the raw frames the stream sends
    for k in rows:
        flag = int(fp.Flag.ENABLE) | (int(fp.Flag.LAST) if k == table.rows - 1 else 0)
        one = fp.encode_can_tick(scalar.payload_lsb[k], k, flag)
        assert [fp.can_frame_record(i, d) for i, d in one] == [bytes(r) for r in records[k]], k
    if not worst <= AGREEMENT_REL:
        raise SystemExit(f"bench_planner: the baseline and the planner disagree by {worst:.3g} "
                         f"(relative) on the {table.rows}-row table; a benchmark of different work "
                         "is worthless: fix tools/bench_scalar.py or the planner")
    return worst


def _numpy_peaks(table: SetpointTable) -> list[tuple[float, float]]:
    from streamer.limits import segment_limits, wheel_accel_radps2
    accel = wheel_accel_radps2(table.wheel_radps, table.rate_hz)
    return [(s.speed.value, s.accel.value)
            for s in segment_limits(table.t_s, table.wheel_radps, accel, table.segment)]


def encode_rows(payload_rows: list[list[int]]) -> None:
    """The baseline's encode: ``encode_can_tick`` once per row (the scalar codec)."""
    for k, row in enumerate(payload_rows):
        fp.encode_can_tick(row, k % 65536, int(fp.Flag.ENABLE))


def run_size(rows: int, repeats: int, baseline_rows: int) -> dict[str, Any]:
    """One size: the stages, then build_table and both baselines interleaved (same noise),
    then encode, the frames and their baselines interleaved; the baselines cover the first
    ``baseline_rows`` rows and their per-row cost is extrapolated to the rest."""
    mission, rate = case_for(rows)
    repeats = repeats if rows < 1_000_000 else min(repeats, 3)
    res: dict[str, Any] = {"waypoints": len(mission.waypoints), "rate_hz": rate,
                           **time_stages(mission, rate, repeats)}
    table, _report = build_table(mission, rate_hz=rate)
    n = table.rows
    probe = min(n, baseline_rows)
    segments = bench_scalar.plan_segments(mission)
    bench_scalar.attach_fits(segments, res["_trajectory"])
    kin, trajectory = Kinematics.from_robot(mission.robot), res["_trajectory"]
    timed = bc.interleaved_medians({
        "build": lambda: build_table(mission, rate_hz=rate),
        "rows": lambda: numpy_rows(trajectory, kin, mission, rate),
        "base_plan": lambda: bench_scalar.plan_segments(mission),
        "base_fit": lambda: bench_scalar.build_scalar(mission, rate, probe, segments, method="fit"),
        "base_newton": lambda: bench_scalar.build_scalar(mission, rate, probe, segments, method="newton")},
        repeats)
    res["agreement_rel"] = max(check_agreement(table, res["_trajectory"], timed[name][1])
                               for name in ("base_fit", "base_newton"))
    with_messages = n <= MESSAGES_UP_TO_ROWS
    scalar = timed["base_fit"][1]
    jobs = {"encode": lambda: encode(table), "base_encode": lambda: encode_rows(scalar.payload_lsb),
            "frames": lambda: ff.record_ticks(table)}
    if with_messages:
        jobs["messages"] = lambda: ff.message_ticks(table)
    enc = bc.interleaved_medians(jobs, repeats)
    per_row = n / probe
    numpy_rows_s = timed["rows"][0]
    res.update(rows=n, build_s=timed["build"][0], encode_s=enc["encode"][0],
               baseline_rows=probe, baseline_extrapolated=probe < n,
               baseline_ns_per_row=(timed["base_plan"][0] + timed["base_newton"][0] * per_row) / n * 1e9,
               base_fit_ns_per_row=timed["base_fit"][0] / probe * 1e9,
               base_newton_ns_per_row=timed["base_newton"][0] / probe * 1e9,
               numpy_rows_ns_per_row=numpy_rows_s / n * 1e9,
               baseline_encode_ns_per_row=enc["base_encode"][0] / probe * 1e9,
               frames_s=enc["frames"][0],
               messages_s=enc["messages"][0] if with_messages else None)
    res["plan_ik_rows_per_s"] = n / res["build_s"]
    res["ns_per_row"] = (res["build_s"] + res["encode_s"]) / n * 1e9
    res["speedup_plan_ik"] = res["baseline_ns_per_row"] * n * 1e-9 / res["build_s"]
    res["vectorisation_gain"] = res["base_fit_ns_per_row"] / res["numpy_rows_ns_per_row"]
    res["algorithm_gain"] = res["base_newton_ns_per_row"] / res["base_fit_ns_per_row"]
    res["speedup_encode"] = enc["base_encode"][0] * per_row / res["encode_s"]
    res["table_bytes"] = table_bytes(table)
    res.update(ff.frames_memory(table, with_messages))
    res["frames_over_table"] = res["frames_bytes"] / res["table_bytes"]
    res["messages_over_table"] = (res["messages_bytes"] / res["table_bytes"]
                                  if res["messages_bytes"] is not None else None)
    res["peak_bytes"] = peak_memory_bytes(lambda: build_and_encode(mission, rate))
    res["peak_over_table"] = res["peak_bytes"] / res["table_bytes"]
    return res


def run_first_frame(repeats: int, rows: int) -> list[dict[str, Any]]:
    """Time to first frame from the case study's file, at 1 kHz and at ``rows`` rows (medians)."""
    path = example_path("table3")
    duration_s = plan_trajectory(table3()).duration_s
    out = []
    for rate in (None, (rows - 1) / duration_s):
        ff.first_frame(path, rate)  # once untimed: python-can's interface modules imported
        runs = [ff.first_frame(path, rate) for _ in range(max(1, repeats))]
        median = {key: bc.median([r[key] for r in runs]) for key in ("first_frame_s", *ff.STAGES)}
        out.append({"rows": runs[0]["rows"], "rate_hz": rate or table3().stream.rate_hz, **median})
    return out


def run_table3(repeats: int) -> dict[str, Any]:
    mission = table3()
    build_s, (table, _r) = bc.time_median_s(lambda: build_table(mission), repeats)
    encode_s, _ = bc.time_median_s(lambda: encode(table), repeats)
    return {"rows": table.rows, "rate_hz": table.rate_hz, "build_s": build_s, "encode_s": encode_s,
            "total_s": build_s + encode_s}


def fastest_of(mission: Mission) -> Mission:
    """The mission with the fastest speed law (its waypoints' v as bounds, posture in s)."""
    path = dataclasses.replace(mission.path, speed="fastest", posture="cycloidal")
    return dataclasses.replace(mission, path=path)


def run_fastest(repeats: int) -> dict[str, Any]:
    """Plan and build time of the case study with speed = "fastest" against the paper's law,
    interleaved (medians), and both traverse times."""
    paper, fast = table3(), fastest_of(table3())
    timed = bc.interleaved_medians({
        "paper_plan": lambda: plan_trajectory(paper), "fastest_plan": lambda: plan_trajectory(fast),
        "paper_build": lambda: build_table(paper), "fastest_build": lambda: build_table(fast)},
        max(repeats, 5))
    return {"paper_plan_s": timed["paper_plan"][0], "fastest_plan_s": timed["fastest_plan"][0],
            "paper_build_s": timed["paper_build"][0], "fastest_build_s": timed["fastest_build"][0],
            "plan_ratio": timed["fastest_plan"][0] / timed["paper_plan"][0],
            "build_ratio": timed["fastest_build"][0] / timed["paper_build"][0],
            "paper_duration_s": timed["paper_plan"][1].duration_s,
            "fastest_duration_s": timed["fastest_plan"][1].duration_s}


def print_report(sizes: list[dict[str, Any]], t3: dict[str, Any], first: list[dict[str, Any]],
                 fastest: dict[str, Any]) -> None:
    headers = ["rows", "wpts", "rate_Hz", "plan_ms", "sample_ms", "ik_ms", "build_ms", "enc_ms",
               "Mrows/s", "ns/row", "base_ns/row", "speedup", "vec_x", "algo_x", "enc_x", "peak_MB",
               "table_MB", "peak/tab"]
    lines = []
    for r in sizes:
        mark = "*" if r["baseline_extrapolated"] else ""
        lines.append([r["rows"], r["waypoints"], round(r["rate_hz"]), r["plan_s"] * 1e3, r["sample_s"] * 1e3,
                      r["ik_s"] * 1e3, r["build_s"] * 1e3, r["encode_s"] * 1e3,
                      r["plan_ik_rows_per_s"] / 1e6, r["ns_per_row"],
                      _fmt(r["baseline_ns_per_row"], mark), _fmt(r["speedup_plan_ik"], mark),
                      _fmt(r["vectorisation_gain"], mark), _fmt(r["algorithm_gain"], mark),
                      _fmt(r["speedup_encode"], mark), r["peak_bytes"] / 2**20, r["table_bytes"] / 2**20,
                      r["peak_over_table"]])
    print(bc.format_table(headers, lines))
    print("build = build_table (plan + IK + limit check + int16 payload) = the 'plan + IK' figure; "
          "Mrows/s = rows / build; ns/row = (build + encode) / rows;\nbase_ns/row, speedup = the Newton "
          "baseline (plan + rows) per row and over build; vec_x = scalar fitted-u(s) rows / numpy rows "
          "(same algorithm);\nalgo_x = scalar Newton rows / scalar fitted-u(s) rows (both scalar); "
          "enc_x = per-row encode_can_tick / encode_can_ticks; * = the baselines ran the first rows only,\n"
          "their per-row cost extrapolated; medians of repeats, baselines interleaved with the numpy runs; "
          "rows agree to 1e-9 (payload, frames exact)")
    print()
    headers = ["rows", "frames_ms", "messages_ms", "msg/frames", "frames_MB", "messages_MB", "table_MB",
               "frames/tab", "messages/tab"]
    lines = [[r["rows"], r["frames_s"] * 1e3, _ms(r["messages_s"]),
              None if r["messages_s"] is None else r["messages_s"] / r["frames_s"],
              r["frames_bytes"] / 2**20, _mb(r["messages_bytes"]), r["table_bytes"] / 2**20,
              r["frames_over_table"], r["messages_over_table"]] for r in sizes]
    print(bc.format_table(headers, lines))
    print("frames = the native adapter's CAN ticks, one array of 16-byte struct can_frame records; "
          "messages = one can.Message per frame (the previous layout, built here as the baseline);\n"
          "MB = bytes held once built (tracemalloc); - = not run above "
          f"{MESSAGES_UP_TO_ROWS} rows")
    print()
    for f in first:
        print(f"time to first frame, table3.toml at {f['rate_hz']:.0f} Hz ({f['rows']} rows): "
              f"{f['first_frame_s'] * 1e3:.1f} ms = parse + plan + IK + limits {f['load_s'] * 1e3:.1f} "
              f"+ open the bus {f['open_s'] * 1e3:.1f} + encode {f['encode_s'] * 1e3:.1f} "
              f"+ loop to the first send {f['loop_s'] * 1e3:.1f} (medians)")
    print(f"Table 3 at {t3['rate_hz']:g} Hz: {t3['rows']} rows, build {t3['build_s'] * 1e3:.1f} ms "
          f"+ encode {t3['encode_s'] * 1e3:.1f} ms = {t3['total_s'] * 1e3:.1f} ms")
    f = fastest
    print(f"Table 3, speed = \"fastest\" vs the paper's law: plan {f['fastest_plan_s'] * 1e3:.1f} ms vs "
          f"{f['paper_plan_s'] * 1e3:.1f} ms (fastest/paper x{f['plan_ratio']:.2f}), build_table "
          f"{f['fastest_build_s'] * 1e3:.1f} ms vs {f['paper_build_s'] * 1e3:.1f} ms (x{f['build_ratio']:.2f}); "
          f"traverse {f['fastest_duration_s']:.2f} s vs {f['paper_duration_s']:.2f} s (interleaved medians)")


def _ms(value: float | None) -> float | None:
    return None if value is None else value * 1e3


def _mb(value: int | None) -> float | None:
    return None if value is None else value / 2**20


def _fmt(value: float | None, mark: str) -> str:
    return "-" if value is None else bc.cell(float(value)) + mark


def targets(sizes: list[dict[str, Any]], t3: dict[str, Any], first: list[dict[str, Any]],
            fastest: dict[str, Any]) -> dict[str, Any]:
    at = min(sizes, key=lambda r: abs(r["rows"] - TARGET_AT_ROWS))
    ratios = [r["peak_over_table"] for r in sizes]
    frames = max(r["frames_over_table"] for r in sizes)
    case = first[0]
    return {
        "plan_ik_rows_per_s": {"value": at["plan_ik_rows_per_s"], "rows": at["rows"],
                               "target": TARGET_ROWS_PER_S, "met": at["plan_ik_rows_per_s"] >= TARGET_ROWS_PER_S},
        "speedup_vs_baseline": {"value": at["speedup_plan_ik"], "rows": at["rows"], "target": TARGET_SPEEDUP,
                                "met": at["speedup_plan_ik"] >= TARGET_SPEEDUP},
        "table3_s": {"value": t3["total_s"], "target": TARGET_TABLE3_S, "met": t3["total_s"] <= TARGET_TABLE3_S},
        "memory_over_table": {"value": max(ratios), "target": TARGET_MEMORY_RATIO,
                              "met": max(ratios) <= TARGET_MEMORY_RATIO},
        "first_frame_s": {"value": case["first_frame_s"], "rows": case["rows"],
                          "target": TARGET_FIRST_FRAME_S, "met": case["first_frame_s"] <= TARGET_FIRST_FRAME_S},
        "frames_over_table": {"value": frames, "target": TARGET_FRAMES_OVER_TABLE,
                              "met": frames <= TARGET_FRAMES_OVER_TABLE},
        "fastest_over_paper": {"value": fastest["plan_ratio"], "target": TARGET_FASTEST_OVER_PAPER,
                               "met": fastest["plan_ratio"] <= TARGET_FASTEST_OVER_PAPER},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)),
                   help="table sizes in rows, comma separated (default %(default)s)")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats per figure, median (default 5; 3 at 1M)")
    p.add_argument("--baseline-rows", type=int, default=10_000,
                   help="run the per-sample baseline up to this size, extrapolate above (default %(default)d)")
    p.add_argument("--first-frame-rows", type=int, default=100_000,
                   help="also time the first frame of the case study at the rate giving this many rows "
                        "(default %(default)d)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = p.parse_args(argv)
    head = bc.header("bench_planner")  # commit, time and load at the start
    sizes = sorted(int(s) for s in args.sizes.split(","))
    results = [run_size(n, args.repeats, args.baseline_rows) for n in sizes]
    t3 = run_table3(args.repeats)
    first = run_first_frame(args.repeats, args.first_frame_rows)
    fastest = run_fastest(args.repeats)
    segments = bench_segments.run_segments(args.repeats, 100_000 if max(sizes) >= 100_000 else None)
    print_report(results, t3, first, fastest)
    print()
    bench_segments.print_segments(segments)
    goal = {**targets(results, t3, first, fastest), **bench_segments.targets(segments)}
    for name, t in goal.items():
        print(f"target {name}: {_fmt(t['value'], '')} (target {t['target']:g}) {'met' if t['met'] else 'not met'}")
    if args.json:
        clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]
        bc.write_json(args.json, {**head, "argv": sys.argv[1:] if argv is None else argv,
                                  "sizes": clean, "table3": t3, "first_frame": first,
                                  "fastest": fastest, "segments": segments, "targets": goal})
    return 0


if __name__ == "__main__":
    sys.exit(main())
