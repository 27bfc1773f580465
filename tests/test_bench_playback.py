"""tools/bench_playback.py: its trace analysis on logs whose answer is known, and the bench run end
to end at a tiny size against the real emulator on a pty (counts add up, the C receiver's own
counters agree with what the analysis found in its log).  No timing is asserted."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.emulator_support import MOVING_END, exact_ticks, read_trace
from streamer.table import SetpointTable
from tests.helpers import REPO, cli_env

sys.path.insert(0, str(REPO / "tools"))
import bench_playback as bp  # noqa: E402

PAYLOAD = np.array([[0, 0], [10, -10], [20, -20], [30, -30], [30, -30], [20, -20]], dtype=np.int16)


def write_log(path: Path, ticks: list[tuple[int, str, int, tuple[int, int]]]) -> Path:
    lines = ["t_ns,state,seq,w0,w1"] + [f"{t},{s},{q},{w[0]},{w[1]}" for t, s, q, w in ticks]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_clean_trace_is_all_on_time_and_its_jitter_is_the_offsets(tmp_path: Path) -> None:
    ticks = [(0, "DISARMED", 0, (0, 0)), (1_000_000 + 5_000, "DISARMED", 0, (0, 0))]
    ticks += [((2 + i) * 1_000_000 + 1_000 * (i + 1), "ARMED", i, tuple(PAYLOAD[i])) for i in range(6)]
    ticks += [(8_000_000, "STOPPING", 6, (10, -10)), (9_000_000, "DISARMED", 7, (0, 0))]
    got = bp.analyse_log(write_log(tmp_path / "log.csv", ticks), PAYLOAD, 1000.0)
    assert (got["on_time"], got["off_grid"], got["missing"], got["first_tick"]) == (6, 0, 0, 2)
    assert got["grid"]["max_us"] == pytest.approx(6.0) and got["grid"]["p50_us"] == pytest.approx(3.5)


def test_a_hole_a_late_row_and_a_ramp_are_not_on_time(tmp_path: Path) -> None:
    ticks = [(0, "ARMED", 0, (0, 0)),          # row 0 at tick 0: k0 = 0
             (1_000_000, "ARMED", 1, (5, -5)),  # row 1 on its tick but still ramping: off grid
             (2_000_000, "ARMED", 1, (10, -10)),  # held: row 2 did not come
             (3_000_000, "ARMED", 3, (30, -30)),  # row 3 on time; row 2 missing
             (4_000_000, "ARMED", 3, (30, -30)),  # row 4 did not come in time ...
             (5_000_000, "ARMED", 4, (30, -30)),  # ... and was applied one tick late
             (6_000_000, "STOPPING", 4, (20, -20))]  # row 5 never applied (ramp-out)
    got = bp.analyse_log(write_log(tmp_path / "log.csv", ticks), PAYLOAD, 1000.0)
    assert (got["on_time"], got["off_grid"], got["missing"]) == (2, 2, 2)
    assert got["on_time"] + got["off_grid"] + got["missing"] == got["rows"] == len(PAYLOAD)


def test_a_row_that_rearms_after_a_trip_is_off_grid(tmp_path: Path) -> None:
    # a watchdog trip: STOPPING then DISARMED holding seq 2, re-armed by row 2's own resend (live)
    ticks = [(0, "ARMED", 0, (0, 0)), (1_000_000, "ARMED", 1, (10, -10)),
             (2_000_000, "STOPPING", 1, (0, 0)), (3_000_000, "DISARMED", 2, (0, 0)),
             (4_000_000, "ARMED", 2, (10, -10)), (5_000_000, "ARMED", 5, (20, -20))]
    got = bp.analyse_log(write_log(tmp_path / "log.csv", ticks), PAYLOAD, 1000.0)
    assert (got["on_time"], got["off_grid"], got["missing"], got["repeated"]) == (3, 1, 2, 0)


def test_a_row_applied_twice_is_not_on_time_even_at_its_tick(tmp_path: Path) -> None:
    # row 1 on its own tick, then a trip, and row 1 again when the base re-arms
    ticks = [(0, "ARMED", 0, (0, 0)), (1_000_000, "ARMED", 1, (10, -10)),
             (2_000_000, "STOPPING", 1, (0, 0)), (3_000_000, "DISARMED", 1, (0, 0)),
             (4_000_000, "ARMED", 1, (10, -10)), (5_000_000, "ARMED", 5, (20, -20))]
    got = bp.analyse_log(write_log(tmp_path / "log.csv", ticks), PAYLOAD, 1000.0)
    assert (got["on_time"], got["off_grid"], got["missing"], got["repeated"]) == (2, 1, 3, 1)


def test_bad_cases_are_refused() -> None:
    with pytest.raises(bp.BenchError, match="--cases"):
        bp.parse_cases("live,fast", 50.0)
    assert [c.name for c in bp.parse_cases("live,buffered+stall", 50.0)] == ["live", "buffered+stall"]


@pytest.mark.slow
@pytest.mark.usefixtures("socat_tool", "cc_tool")  # the bench links its ptys with socat
def test_bench_playback_short(tmp_path: Path) -> None:
    mission = tmp_path / "moving_end.toml"
    mission.write_text(MOVING_END)
    cases = "live,live+stall" + (",buffered+stall" if bp.supports_buffered() else "")
    out, keep = tmp_path / "playback.json", tmp_path / "keep"
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "bench_playback.py"), str(mission),
                           "--cases", cases, "--stall-ms", "30", "--rounds", "1", "--json", str(out), "--keep", str(keep)],
                          env=cli_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "on time/rows" in proc.stdout and "fw grid p50/p99/max us" in proc.stdout
    report = json.loads(out.read_text())
    assert report["tool"] == "bench_playback" and report["commit"]
    results = report["results"]
    assert [r["case"] for r in results] == cases.split(",")
    table = SetpointTable.load(keep / "table.npz").payload_lsb()
    for r in results:
        assert r["rows"] == len(table) == report["rows"]
        assert r["on_time"] + r["off_grid"] + r["missing"] == r["rows"] and 0 <= r["repeated"] <= r["off_grid"]
        # 1 only for an underrun (a freeze of the machine longer than the lead), never a crash
        assert r["stream_exit"] == 0 or (r["stream_exit"] == 1 and "underrun" in r["stream_report"]), \
            r["stream_report"]
        counts = r["emulator_counts"]
        # a row newly seen in the log took a row at that tick (applied) or was a hole tick
        assert r["on_time"] + r["off_grid"] <= counts["applied"] + counts["holes"]
        assert r["ticks"] == counts["log rows"] == counts["ticks"] and counts["dropped rows"] == 0
        trace = read_trace(Path(r["log"]), table.shape[1])
        assert r["on_time"] <= len(exact_ticks(trace, table))  # on time implies the exact row
        assert 0 <= r["grid"]["p50_us"] <= r["grid"]["p99_us"] <= r["grid"]["max_us"]
        assert 0 <= r["host_late"]["p50_us"] <= r["host_late"]["p99_us"] <= r["host_late"]["max_us"]
        assert r["cpu_s"] > 0
        if not r["stall_ms"]:
            assert r["stall_measured_ms"] == 0.0
        elif r["stall_measured_ms"] is None:  # the stream had ended (an underrun) before the stall
            assert r["stream_exit"] == 1
        else:
            assert r["stall_measured_ms"] >= 30.0  # the kernel saw it stopped at least that long


@pytest.mark.slow
@pytest.mark.usefixtures("socat_tool", "cc_tool")
def test_bench_loop_playback_hook(tmp_path: Path) -> None:
    mission = tmp_path / "moving_end.toml"
    mission.write_text(MOVING_END)
    out = tmp_path / "loop.json"
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "bench_loop.py"), "--rates", "1000",
                           "--seconds", "0.4", "--rounds", "1", "--playback", str(mission), "--json", str(out)],
                          env=cli_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    loop_table = proc.stdout.index("ours/floor_tx")
    assert proc.stdout.index("playback on the emulator's clock") > loop_table  # after the loop's table
    report = json.loads(out.read_text())
    assert report["tool"] == "bench_loop" and report["playback"]["tool"] == "bench_playback"
    cases = [r["case"] for r in report["playback"]["results"]]
    assert cases == list(bp.CASES)
    for r in report["playback"]["results"]:
        assert r["on_time"] + r["off_grid"] + r["missing"] == r["rows"] == report["playback"]["rows"]


def test_a_first_row_that_slipped_does_not_shift_the_grid(tmp_path: Path) -> None:
    # row 0 one tick early (the stream warming up), then rows 1..5 on one phase
    ticks = [(0, "ARMED", 0, (0, 0)), (1_000_000, "ARMED", 0, (0, 0))]  # row 0 at tick 0, held
    ticks += [((1 + i) * 1_000_000, "ARMED", i, tuple(PAYLOAD[i])) for i in range(1, 6)]  # row i at i + 1
    got = bp.analyse_log(write_log(tmp_path / "log.csv", ticks), PAYLOAD, 1000.0)
    assert (got["on_time"], got["off_grid"], got["missing"], got["first_tick"]) == (5, 1, 0, 1)


def test_a_qemu_case_and_the_clock_error_of_the_report() -> None:
    case = bp.parse_cases("buffered+qemu", 50.0)[0]
    assert (case.mode, case.stall_ms, case.target, case.name) == ("buffered", 0.0, "lm3s6965evb",
                                                                 "buffered+qemu")
    report = ("rows sent      10 / 10 at 1000 Hz (0 skipped, longest run 0)\n"
              "lateness       p50 70.00 us, p99 900.00 us, max 2000.00 us (wake-up after the deadline)\n"
              "clock          firmware 980.39 ticks/s for 1000 Hz: +19997 ppm (slow) over 6.7 s; "
              "653 CLOCK pages, 2 that waited set aside\n")
    assert bp.parse_report(report)["clock_ppm"] == 19997.0
    assert bp.parse_report(report.replace("+19997", "-250"))["clock_ppm"] == -250.0
    assert bp.parse_report(report.splitlines()[0] + "\n" + report.splitlines()[1])["clock_ppm"] is None

