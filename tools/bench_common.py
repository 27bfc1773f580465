"""Shared helpers of the benchmarks (tools/bench_planner.py, tools/bench_loop.py).

The machines these run on are shared and noisy, so every figure is reported
next to a baseline measured in the same run, timings are medians of repeats,
and each JSON result says which commit and machine produced it.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence, TypeVar

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:  # run as a script from anywhere: import this tree's code
    sys.path.insert(0, str(REPO))

from streamer.fileio import write_atomic  # noqa: E402

T = TypeVar("T")


def median(values: Sequence[float]) -> float:
    """The median of a non-empty sequence (the mean of the middle two for an even count)."""
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def time_median_s(fn: Callable[[], T], repeats: int) -> tuple[float, T]:
    """Run ``fn`` ``repeats`` times; (median wall time in s, the last result)."""
    times_s: list[float] = []
    result: Any = None
    for _ in range(max(1, repeats)):
        t0_ns = time.perf_counter_ns()
        result = fn()
        times_s.append((time.perf_counter_ns() - t0_ns) * 1e-9)
    return median(times_s), result


def interleaved_medians(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, tuple[float, Any]]:
    """Run every ``fn`` once per round, ``repeats`` rounds, so that a slow spell of a shared
    machine hits all of them alike; {name: (median wall time in s, the last result)}."""
    times_s: dict[str, list[float]] = {name: [] for name in fns}
    results: dict[str, Any] = {}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            t0_ns = time.perf_counter_ns()
            results[name] = fn()
            times_s[name].append((time.perf_counter_ns() - t0_ns) * 1e-9)
    return {name: (median(times_s[name]), results[name]) for name in fns}


def git_commit() -> str:
    """The checked-out commit of this tree (with ``-dirty`` for local changes), or ``unknown``."""
    try:
        sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short=12", "HEAD"],
                             capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("-dirty" if dirty else "")


def machine_info() -> dict[str, Any]:
    """What the figures depend on: CPUs, load at the start, Python and numpy versions."""
    import numpy as np
    try:
        load = list(os.getloadavg())
    except OSError:
        load = []
    return {"cpu_model": cpu_model(), "cpus": os.cpu_count(), "loadavg_start": load,
            "kernel": platform.release(), "python": platform.python_version(),
            "numpy": np.__version__, "platform": platform.platform()}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux), else what ``platform`` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def format_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A fixed-width text table: right-aligned columns, a rule under the header."""
    cells = [[str(h) for h in headers]] + [[cell(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def cell(value: Any) -> str:
    if isinstance(value, float):
        if value != value:
            return "-"
        magnitude = abs(value)
        if magnitude >= 100 or value == 0:
            return f"{value:.0f}"
        return f"{value:.3g}" if magnitude < 10 else f"{value:.1f}"
    return "-" if value is None else str(value)


def write_json(path: str | Path, report: dict[str, Any]) -> None:
    """Write ``report`` as indented JSON, atomically."""
    write_atomic(path, json.dumps(report, indent=2, sort_keys=False, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON-able: {type(value).__name__}")


def header(tool: str) -> dict[str, Any]:
    """The common head of every JSON report."""
    return {"tool": tool, "commit": git_commit(),
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "machine": machine_info()}
