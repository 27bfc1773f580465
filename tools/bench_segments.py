#!/usr/bin/env python3
"""Benchmark: polynomial segments -- pieces, bytes against the int16 rows, fit time against the
table's build time, measured in the same run (part of tools/bench_planner.py; also runs alone).

    python3 tools/bench_segments.py [--repeats N] [--rows-100k] [--json FILE]

For each shipped example (the case study table3 and fig2, table2) at its own rate, and the case
study at the rate giving 100,000 rows: build the table (``build_table``: plan + IK + limits +
payload), fit it (``fit_payload``: every piece checked exactly at every tick), interleaved so a slow
spell of the shared machine hits both; then count pieces by degree and bytes.  ``bytes`` = the
bin-segments body (per wheel a u32 count, then per piece 4 x (2 + degree) bytes) = the
``<prefix>_segments`` array in flash; ``rows`` = 2 x rows x wheels, the int16 payload of the
c-header / bin export.  ``x smaller`` = rows / bytes; ``fit/build`` = fit time / build time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_common as bc  # noqa: E402  (puts the repository on sys.path)

import numpy as np  # noqa: E402

from streamer.examples import path as example_path  # noqa: E402
from streamer.mission import load_mission  # noqa: E402
from streamer.planner import plan_trajectory  # noqa: E402
from streamer.segments import fit_payload  # noqa: E402
from streamer.tablebuild import build_table  # noqa: E402

EXAMPLES = ("table3", "fig2", "table2")
TARGET_X_SMALLER, TARGET_FIT_OVER_BUILD = 40.0, 0.5


def run_case(name: str, rate_hz: float | None, repeats: int) -> dict[str, Any]:
    mission = load_mission(example_path(name))
    table, _report = build_table(mission, rate_hz=rate_hz)
    payload = table.payload_lsb()
    timed = bc.interleaved_medians({"build": lambda: build_table(mission, rate_hz=rate_hz),
                                    "fit": lambda: fit_payload(payload)}, repeats)
    fit = timed["fit"][1]
    miss = int(np.abs(fit.values().astype(np.int32) - payload).max())
    if miss > 1:
        raise SystemExit(f"bench_segments: the fit of {name} misses the table by {miss} LSB")
    rows_bytes = int(payload.nbytes)
    return {"case": name, "rate_hz": table.rate_hz, "rows": table.rows, "wheels": table.n_wheels,
            "pieces": fit.pieces, "degrees": list(fit.degree_counts()), "bytes": fit.body_bytes,
            "rows_bytes": rows_bytes, "x_smaller": rows_bytes / fit.body_bytes, "max_error_lsb": miss,
            "build_s": timed["build"][0], "fit_s": timed["fit"][0],
            "fit_over_build": timed["fit"][0] / timed["build"][0]}


def run_segments(repeats: int, big_rows: int | None = 100_000) -> list[dict[str, Any]]:
    results = [run_case(name, None, repeats) for name in EXAMPLES]
    if big_rows:
        duration_s = plan_trajectory(load_mission(example_path("table3"))).duration_s
        results.append(run_case("table3", (big_rows - 1) / duration_s, max(1, repeats // 2)))
    return results


def print_segments(results: list[dict[str, Any]]) -> None:
    headers = ["case", "rate_Hz", "rows", "wheels", "pieces", "deg0/1/2/3", "bytes", "rows_B",
               "x_smaller", "max_err", "build_ms", "fit_ms", "fit/build"]
    lines = [[r["case"], round(r["rate_hz"]), r["rows"], r["wheels"], r["pieces"],
              "/".join(map(str, r["degrees"])), r["bytes"], r["rows_bytes"], r["x_smaller"],
              r["max_error_lsb"], r["build_s"] * 1e3, r["fit_s"] * 1e3, r["fit_over_build"]]
             for r in results]
    print(bc.format_table(headers, lines))
    print("segments: bytes = bin-segments body = the c-segments array (per wheel a u32 count, per piece "
          "4 x (2 + degree)); rows_B = the int16 rows (2 x rows x wheels);\nx_smaller = rows_B / bytes; "
          "max_err = max |segments - table| over every tick (LSB); fit = fit_payload (every piece checked "
          "exactly), build = build_table,\nmedians of repeats, interleaved")


def targets(results: list[dict[str, Any]]) -> dict[str, Any]:
    case = results[0]  # table3 at its own rate
    worst = max(r["fit_over_build"] for r in results)
    return {"segments_x_smaller_table3": {"value": case["x_smaller"], "target": TARGET_X_SMALLER,
                                          "met": case["x_smaller"] >= TARGET_X_SMALLER},
            "segments_fit_over_build": {"value": worst, "target": TARGET_FIT_OVER_BUILD,
                                        "met": worst <= TARGET_FIT_OVER_BUILD}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="timed repeats, median (default 5)")
    p.add_argument("--big-rows", type=int, default=100_000,
                   help="also the case study at the rate giving this many rows (0: not)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = p.parse_args(argv)
    head = bc.header("bench_segments")
    results = run_segments(args.repeats, args.big_rows or None)
    print_segments(results)
    goal = targets(results)
    for name, t in goal.items():
        print(f"target {name}: {bc.cell(float(t['value']))} (target {t['target']:g}) "
              f"{'met' if t['met'] else 'not met'}")
    if args.json:
        bc.write_json(args.json, {**head, "segments": results, "targets": goal})
    return 0


if __name__ == "__main__":
    sys.exit(main())
