"""The benchmarks run end to end at a tiny size: they print their table and write JSON.

No timing is asserted (the machines are shared and noisy).  What is asserted is what
makes the figures meaningful: the per-sample baseline of bench_planner agrees with
the planner (the script refuses to time otherwise), and bench_loop's receiver process
decodes what each loop sent.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPO, cli_env


def run_tool(name: str, *args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools" / name), *args], env=cli_env(),
                          capture_output=True, text=True, timeout=timeout_s)


def test_bench_planner_small(tmp_path: Path) -> None:
    out = tmp_path / "planner.json"
    proc = run_tool("bench_planner.py", "--sizes", "1000,2000", "--baseline-rows", "1000",
                    "--repeats", "1", "--first-frame-rows", "2000", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "base_ns/row" in proc.stdout and "Table 3 at 1000 Hz" in proc.stdout
    assert "target plan_ik_rows_per_s" in proc.stdout and "time to first frame" in proc.stdout
    report = json.loads(out.read_text())
    assert report["tool"] == "bench_planner" and report["commit"]
    measured, extrapolated = report["sizes"]
    assert measured["rows"] == 1000 and extrapolated["rows"] == 2000
    assert not measured["baseline_extrapolated"] and extrapolated["baseline_extrapolated"]
    assert extrapolated["baseline_rows"] == 1000
    for size in report["sizes"]:
        assert size["agreement_rel"] <= 1e-9
        assert size["peak_bytes"] > size["table_bytes"] > 0
        assert size["speedup_plan_ik"] > 0 and size["plan_ik_rows_per_s"] > 0
        assert size["vectorisation_gain"] > 0 and size["algorithm_gain"] > 0
        # the frames as one array: 16 bytes per frame (SETPOINT_0_3 + SYNC per row), held as such
        assert size["frames_bytes"] >= 2 * 16 * size["rows"]
        assert size["messages_bytes"] > size["frames_bytes"]
    assert report["table3"]["rows"] == 10705
    assert set(report["targets"]) == {"plan_ik_rows_per_s", "speedup_vs_baseline", "table3_s",
                                      "memory_over_table", "first_frame_s", "frames_over_table",
                                      "fastest_over_paper", "segments_x_smaller_table3",
                                      "segments_fit_over_build"}
    fastest = report["fastest"]
    assert fastest["paper_duration_s"] == pytest.approx(10.7031, abs=1e-4)
    assert 0 < fastest["fastest_duration_s"] < fastest["paper_duration_s"]
    assert fastest["plan_ratio"] > 0 and "speed = \"fastest\" vs the paper's law" in proc.stdout
    segments = {s["case"]: s for s in report["segments"]}
    assert set(segments) == {"table3", "fig2", "table2"} and "x_smaller" in proc.stdout
    for s in report["segments"]:  # the fit is checked against its table before it is timed
        assert s["max_error_lsb"] <= 1 and s["bytes"] * s["x_smaller"] == pytest.approx(s["rows_bytes"])
        assert s["pieces"] == sum(s["degrees"]) and s["fit_s"] > 0 and s["build_s"] > 0
    assert [f["rows"] for f in report["first_frame"]] == [10705, 2000]
    assert all(f["first_frame_s"] > 0 for f in report["first_frame"])


@pytest.mark.slow
@pytest.mark.parametrize("periodic_bus", ["serial", "virtual"])
def test_bench_loop_short(tmp_path: Path, periodic_bus: str) -> None:
    out = tmp_path / "loop.json"
    proc = run_tool("bench_loop.py", "--rates", "1000", "--seconds", "0.4", "--rounds", "2", "--periodic-bus",
                    periodic_bus, "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "ours/floor_tx" in proc.stdout and "stall floor 1000 Hz" in proc.stdout
    report = json.loads(out.read_text())
    assert report["tool"] == "bench_loop" and report["periodic_bus"] == periodic_bus
    runs = {r["loop"]: r for r in report["runs"]}
    assert set(runs) == {"floor", "cfloor", "ours", "ours_relative", "ours_before", "ours_objects",
                         "sleep", "periodic"}
    for name, run in runs.items():
        assert run["rounds"] == 2 and run["rows"] == 2 * 201 and run["tx"]["p99w_us"] >= 0, name
        assert 0 < run["rows_sent"] <= run["rows"], name
        assert 0 <= run["tx_bursts"] < run["rows_sent"], name  # counted from the send stamps
    with_receiver = ["cfloor", "ours", "ours_relative", "ours_before", "ours_objects", "sleep"] + (
        ["periodic"] if periodic_bus == "serial" else [])
    for name in with_receiver:
        rx = runs[name]["rx"]
        assert rx["received"] > 0 and rx["received"] + rx["missing"] == runs[name]["rows_sent"], (name, rx)
        assert rx["decode_errors"] == 0, (name, rx)
        assert 0 <= rx["bursts"] < rx["received"], (name, rx)
    assert runs["sleep"]["rx"]["missing"] == 0  # it never skips, it only drifts
    assert "rx" not in runs["floor"]
    expected = {"cfloor_tx", "floor_tx", "periodic_tx", "bursts", "drift", "cpu", "cpu_vs_objects"} | (
        {"periodic_rx"} if periodic_bus == "serial" else set())
    ratios = report["ratios"]["1000"]
    assert set(ratios["met"]) == expected
    assert runs["cfloor"]["timer_slack_ns"] == 1  # the C loop ran with the slack it claims
    assert ratios["ours_over_cfloor_p99_tx"] > 0 and ratios["cfloor_cpu_share"] > 0
    assert "ours/cfloor_p99_tx" in proc.stdout


@pytest.mark.slow
def test_bench_firstframe_small(tmp_path: Path) -> None:
    """Whole processes against the import baseline, and the import costs: the plan's own
    imports leave out the session (what the bench shows is what the command does)."""
    out = tmp_path / "firstframe.json"
    proc = run_tool("bench_firstframe.py", "--repeats", "1", "--importtime", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "over_import" in proc.stdout and "stream_first_frame" in proc.stdout
    report = json.loads(out.read_text())
    res = report["processes"]
    assert report["tool"] == "bench_firstframe" and report["bytecode_cache"]
    for name in ("python", "import_baseline", "plan", "stream_first_frame"):
        assert len(res[name]["runs_s"]) == 1 and res[name]["median_s"] > 0, name
    assert res["stream_first_frame"]["median_s"] > res["python"]["median_s"]
    plan, stream = report["imports"]["plan"], report["imports"]["stream_first_frame"]
    assert "streamer.tablebuild" in plan["our_modules"]
    assert "streamer.session" not in plan["our_modules"]
    assert {"streamer.session", "streamer.loop"} <= set(stream["our_modules"])
    assert 0 < plan["ours_ms"] < plan["total_ms"]
