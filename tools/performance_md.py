#!/usr/bin/env python3
"""Write tools/PERFORMANCE.md from the benchmarks' JSON results.

    python3 tools/bench_planner.py --json planner.json
    python3 tools/bench_loop.py --json loop.json
    python3 tools/bench_firstframe.py --importtime --json firstframe.json
    python3 tools/bench_playback.py --cases buffered,buffered+qemu --json playback.json
    python3 tools/performance_md.py planner.json loop.json firstframe.json playback.json \
        > tools/PERFORMANCE.md

Each result file is recognised by its ``tool`` field (bench_planner, bench_loop,
bench_firstframe or bench_playback); any may be left out.  The page gives, per benchmark, the date, the machine (CPU
model, cores, kernel, Python, numpy) and the command, then its tables.  Bad input (a
file that is not JSON or not a benchmark's result): one line on stderr, exit 2.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import Any, Sequence

TITLE = "# Performance"
INTRO = ("Figures from the benchmarks in `tools/`, written by `tools/performance_md.py` from their "
         "`--json` results (do not edit by hand: re-run the benchmarks and the generator). The "
         "machines are shared and noisy: read the ratios, which come from one run, more than the "
         "absolute times.")
TOOLS = {"bench_planner": "tools/bench_planner.py", "bench_loop": "tools/bench_loop.py",
         "bench_firstframe": "tools/bench_firstframe.py", "bench_playback": "tools/bench_playback.py"}


class ResultError(Exception):
    """A results file this generator cannot use."""


def cell(value: Any) -> str:
    """A number as the benchmarks print it: 3 significant digits, no exponent below 1e6."""
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    if isinstance(value, bool):
        return "met" if value else "not met"
    if isinstance(value, float):
        magnitude = abs(value)
        if magnitude >= 100 or value == 0:
            return f"{value:.0f}"
        return f"{value:.3g}" if magnitude < 10 else f"{value:.1f}"
    return str(value)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A markdown table, numbers right-aligned."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---:" for _ in headers) + "|"]
    out += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return out


def machine_lines(report: dict[str, Any]) -> list[str]:
    m = report.get("machine", {})
    load, end = m.get("loadavg_start") or [], report.get("loadavg_end") or []
    return [f"- date: {report.get('utc', '?')}",
            f"- machine: {m.get('cpu_model', '?')}, {m.get('cpus', '?')} cores, Linux "
            f"{m.get('kernel', '?')}, Python {m.get('python', '?')}, numpy {m.get('numpy', '?')}"
            + (f" (load average {load[0]:.2f} at the start" if load else "")
            + (f", {end[0]:.2f} at the end" if load and end else "") + (")" if load else ""),
            f"- command: `{shlex.join(['python3', TOOLS[report['tool']], *report.get('argv', [])])}`"]


def planner_section(r: dict[str, Any]) -> list[str]:
    out = ["## Planner: plan + IK + encode, first frame, frames memory", ""] + machine_lines(r) + [""]
    mark = lambda s: "*" if s["baseline_extrapolated"] else ""  # noqa: E731
    out += table(
        ["rows", "waypoints", "rate Hz", "plan ms", "build ms", "encode ms", "Mrows/s", "ns/row",
         "baseline ns/row", "speedup", "vec_x", "algo_x", "enc_x", "peak/table"],
        [[s["rows"], s["waypoints"], round(s["rate_hz"]), s["plan_s"] * 1e3, s["build_s"] * 1e3,
          s["encode_s"] * 1e3, s["plan_ik_rows_per_s"] / 1e6, s["ns_per_row"],
          cell(s["baseline_ns_per_row"]) + mark(s), cell(s["speedup_plan_ik"]) + mark(s),
          cell(s["vectorisation_gain"]) + mark(s), cell(s["algorithm_gain"]) + mark(s),
          cell(s["speedup_encode"]) + mark(s), s["peak_over_table"]] for s in r["sizes"]])
    out += ["", "build = `build_table` (plan + IK + limit check + int16 payload); the baseline is "
            "tools/bench_scalar.py, the same eight columns one sample at a time in plain Python. "
            "speedup = the Newton baseline (plan + rows) over build; vec_x = the scalar baseline "
            "with the planner's fitted u(s) over the numpy rows (same algorithm: the vectorisation "
            "gain); algo_x = scalar Newton u(s) over scalar fitted u(s) (the algorithm gain); "
            "enc_x = per-row `encode_can_tick` over `encode_can_ticks`; * = per-row cost "
            "extrapolated from the first rows. Rows agree with numpy to 1e-9 (payload and frames "
            "exact) before any figure is taken.", ""]
    out += table(["rows", "frames ms", "messages ms", "messages/frames", "frames MB", "messages MB",
                  "table MB", "frames/table", "messages/table"],
                 [[s["rows"], s["frames_s"] * 1e3, _scaled(s.get("messages_s"), 1e3),
                   None if s.get("messages_s") is None else s["messages_s"] / s["frames_s"],
                   s["frames_bytes"] / 2**20, _scaled(s.get("messages_bytes"), 2**-20),
                   s["table_bytes"] / 2**20, s["frames_over_table"], s.get("messages_over_table")]
                  for s in r["sizes"]])
    out += ["", "frames = the native adapter's CAN ticks as one array of 16-byte `struct can_frame` "
            "records; messages = one `can.Message` per frame, the layout before (built in the same "
            "run as the baseline; - = not run at that size). MB = bytes held once built "
            "(tracemalloc).", ""]
    out += table(["mission", "rate Hz", "rows", "time to first frame ms", "parse + plan ms",
                  "open bus ms", "encode ms", "loop ms"],
                 [["streamer/examples/table3.toml", round(f["rate_hz"]), f["rows"],
                   f["first_frame_s"] * 1e3, f["load_s"] * 1e3, f["open_s"] * 1e3,
                   f["encode_s"] * 1e3, f["loop_s"] * 1e3] for f in r["first_frame"]])
    out += ["", "Time to first frame: the mission file to its first frame handed to python-can's "
            "virtual bus, in one process (imports excluded): parse, plan, IK and limit check "
            "(`session.load_source`), open the bus, encode every frame (the `Streamer`), the loop "
            "up to its first send (it waits for its first deadline, one period). Medians.", ""]
    out += _targets(r["targets"])
    return out


LOOP_NOTE = ("tx = the sender's own clock against its absolute grid; rx = arrival in a separate "
             "receiver process against the ideal grid; p99w = median of the 1-s-window p99s; cpu = "
             "the loop process's CPU time over its wall time, % of one core (median of the rounds). "
             "Bursts are counted from timestamps, for every loop: consecutive sends (tx) or arrivals "
             "(rx) closer than half a period (rx includes the receiver's own scheduling delays). "
             "cfloor = the same deadline rule and frames in C (tools/floor_loop.c) on absolute "
             "clock_nanosleep with 1 ns timer slack; ours_relative = ours with time.sleep of the "
             "time left; ours_before = relative sleeps, the default timer slack, a 200 us spin and "
             "pyserial's write for every frame (the loop before); ours_objects = ours with one "
             "bytes object per frame; periodic = python-can's send_periodic on its {bus} "
             "interface.")


def loop_section(r: dict[str, Any]) -> list[str]:
    out = ["## Loop: lateness, bursts and CPU against baselines", ""] + machine_lines(r) + [""]
    rows = []
    for run in r["runs"]:
        rx = run.get("rx", {})
        rows.append([round(run["rate_hz"]), run["loop"], run["tx"]["p50_us"], run["tx"].get("p99_us"),
                     run["tx"]["p99w_us"], run["tx"]["max_us"], rx.get("p50_us"), rx.get("p99_us"),
                     rx.get("max_us"), rx.get("drift_pct", run.get("tx_drift_pct")), run["tx_bursts"],
                     rx.get("bursts"), run["skipped"], run["cpu_share"] * 100])
    out += table(["rate Hz", "loop", "tx p50 us", "tx p99 us", "tx p99w us", "tx max us", "rx p50 us",
                  "rx p99 us", "rx max us", "drift %", "tx bursts", "rx bursts", "skipped", "cpu %"], rows)
    out += ["", LOOP_NOTE.format(bus=r.get("periodic_bus", "?")), ""]
    pct = lambda v: None if v is None else v * 100  # noqa: E731
    ratio_rows = [[rate, q.get("ours_over_cfloor_p99_tx"), q.get("ours_over_cfloor_p99_rx"),
                   pct(q["ours_cpu_share"]), pct(q.get("cfloor_cpu_share")), q.get("ours_over_cfloor_cpu"),
                   q.get("relative_over_ours_p99_tx"), pct(q.get("relative_cpu_share")),
                   pct(q.get("before_cpu_share")), q.get("ours_over_floor_p99w_tx"),
                   q.get("ours_over_periodic_p99w_tx"), q.get("ours_over_periodic_p99w_rx"),
                   q["ours_tx_bursts"], q.get("ours_drift_pct"),
                   ", ".join(f"{k} {cell(v)}" for k, v in q["met"].items())]
                  for rate, q in r["ratios"].items()]
    out += table(["rate Hz", "ours/cfloor tx p99", "ours/cfloor rx p99", "cpu %", "cfloor cpu %",
                  "ours/cfloor cpu", "relative/ours tx p99", "relative cpu %", "before cpu %",
                  "ours/floor tx", "ours/periodic tx", "ours/periodic rx", "tx bursts", "drift %",
                  "targets"], ratio_rows)
    out += ["", "Targets: ours' CPU <= 6 % of a core at 1 kHz and <= 20 % at 4 kHz, its tx p99 within "
            "1.5x of the C floor loop's (median over rounds of the p99 ratio of the same round), "
            "ours/floor <= 1.2 and ours/periodic <= 0.5 (p99w), no tx bursts, |drift| < 0.01 %, CPU "
            "not above ours_objects.", ""]
    if isinstance(r.get("playback"), dict):
        out += playback_section(r["playback"])
    return out


def playback_section(p: dict[str, Any], title: str = "### Playback on the firmware emulator's "
                     "clock: live vs buffered, same run") -> list[str]:
    """The `--playback` rows: live vs buffered on the firmware emulator's own clock."""
    out = [title, "",
           f"{p['rows']} rows at {cell(p['rate_hz'])} Hz ({Path(p['mission']).name}), the streamer "
           f"SIGSTOPped mid-table in the `+stall` cases, buffered lead {cell(p['lead_ms'])} ms.", ""]
    rows = []
    for c in p["results"]:
        grid, late = c["grid"], c["host_late"]
        rows.append([c["case"], c["stream_exit"], f"{c['on_time']}/{c['rows']}", c["off_grid"],
                     c["missing"], c["skipped"], c["holes"], c["underruns"], c["watchdog_trips"],
                     grid["p99_us"], grid["max_us"], late["p99_us"], late["max_us"],
                     c["lead_min_ms"], c["stall_measured_ms"], _ppm(c.get("clock_ppm"))])
    out += table(["case", "exit", "on time/rows", "off grid", "missing", "skipped", "holes",
                  "underruns", "wd trips", "fw grid p99 us", "fw grid max us", "host late p99 us",
                  "host late max us", "lead min ms", "stall ms", "clock ppm"], rows)
    out += ["", "on time = row i newly applied by the emulator at its own tick k0 + i, in ARMED, "
            "exactly once; off grid = applied at another tick, twice or while ramping; missing = "
            "never applied (the three add up to the rows). fw grid = the emulator's applied ticks "
            "against its ideal grid (its own timerfd clock); host late = the streamer's lateness; "
            "stall ms = the stop measured by waitpid; clock ppm = the firmware's clock error the "
            "streamer measured from its CLOCK pages (+: ticks longer than nominal), which it "
            "schedules by (`+qemu`: the receiver as ARM firmware under qemu-system-arm, whose "
            "emulated clock is far from nominal and moves with the host's load).", ""]
    return out


def _ppm(value: float | None) -> str:
    return "-" if value is None else f"{value:+.0f}"


def playback_bench_section(r: dict[str, Any]) -> list[str]:
    """bench_playback run on its own (e.g. the QEMU case at 1 kHz)."""
    return ["## Playback: the firmware's clock followed", ""] + machine_lines(r) + [""] + \
        playback_section(r, "### Buffered playback against the emulator and the QEMU firmware")


def _scaled(value: float | None, factor: float) -> float | None:
    return None if value is None else value * factor


def _targets(goals: dict[str, Any]) -> list[str]:
    return table(["target", "value", "goal", "result"],
                 [[name, g["value"], g["target"], bool(g["met"])] for name, g in goals.items()]) + [""]


PROCESS_NOTE = ("Whole processes, spawned one after another and interleaved round by round "
                "(medians over the rounds): import_baseline = `python -c \"import numpy, can, "
                "serial\"`; plan = `omnistream plan streamer/examples/table3.toml -o T.npz` to its "
                "exit; stream_first_frame = `omnistream stream streamer/examples/table3.toml "
                "--dry-run` to its first frame (the handshake's, stamped in the process on the same "
                "clock); @other = the same commands in another checkout (the code before), in the "
                "same rounds. The commands run as `python -m streamer` (no launcher script), {cache}.")


def firstframe_section(r: dict[str, Any]) -> list[str]:
    """Whole processes against the import baseline, and the largest import costs."""
    out = ["## Start: whole processes against the import baseline", ""] + machine_lines(r) + [""]
    res = r["processes"]
    names = [n for n in res if n != "ratios"]
    out += table(["process", "median ms", "min ms", "max ms", "over import"],
                 [[n, res[n]["median_s"] * 1e3, res[n]["min_s"] * 1e3, res[n]["max_s"] * 1e3,
                   1.0 if n == "import_baseline" else res["ratios"].get(f"{n}_over_import")]
                  for n in names])
    cache = ("with a bytecode cache, as an installed package has" if r.get("bytecode_cache", True)
             else "every module of the project compiled from source each time")
    out += ["", PROCESS_NOTE.format(cache=cache), ""]
    for case, c in (r.get("imports") or {}).items():
        out += [f"### Import costs: {case}", "",
                f"{c['modules']} modules, {c['total_ms']:.0f} ms of import bodies (`python -X "
                f"importtime`, self times, median of 3 runs), of which this project's "
                f"{c['ours_ms']:.0f} ms ({c['ours_share'] * 100:.0f} %) in {len(c['our_modules'])} "
                "modules.", ""]
        ours, packages = c["top_ours_ms"], c["top_packages_ms"]
        rows = [[*(ours[i] if i < len(ours) else ("", None)), *(packages[i] if i < len(packages)
                                                               else ("", None))]
                for i in range(max(len(ours), len(packages)))]
        out += table(["our module", "self ms", "package", "self ms"], rows) + [""]
    return out


SECTIONS = {"bench_planner": planner_section, "bench_loop": loop_section,
            "bench_firstframe": firstframe_section, "bench_playback": playback_bench_section}


def render(reports: Sequence[dict[str, Any]]) -> str:
    """The whole page for the given results (planner first, then loop)."""
    lines = [TITLE, "", INTRO, ""]
    for tool in SECTIONS:
        for report in reports:
            if report.get("tool") == tool:
                lines += SECTIONS[tool](report)
    return "\n".join(lines).rstrip() + "\n"


def load(path: str) -> dict[str, Any]:
    try:
        report = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise ResultError(f"{path}: cannot read benchmark JSON: {err}") from err
    if not isinstance(report, dict) or report.get("tool") not in SECTIONS:
        raise ResultError(f"{path}: field 'tool' is not one of {', '.join(SECTIONS)}; give the file "
                          "a benchmark wrote with --json")
    return report


def main(argv: Sequence[str] | None = None) -> int:
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths or any(p in ("-h", "--help") for p in paths):
        print(__doc__.strip(), file=sys.stderr if not paths else sys.stdout)
        return 2 if not paths else 0
    try:
        reports = [load(p) for p in paths]
        text = render(reports)
    except ResultError as err:
        print(f"performance_md: {err}", file=sys.stderr)
        return 2
    except (KeyError, TypeError) as err:
        print(f"performance_md: a results file lacks field {err}; re-run the benchmark that wrote it",
              file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
