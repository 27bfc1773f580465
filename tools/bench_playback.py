#!/usr/bin/env python3
"""Live against buffered playback, measured on the firmware's own clock: ``omnistream stream``
against the firmware emulator on a pty, with the streamer SIGSTOPped mid-table.

    python3 tools/bench_playback.py [MISSION.toml] [--stall-ms 50] [--lead-ms 100]
                                    [--cases live,live+stall,buffered+stall,buffered+qemu]
                                    [--json FILE]

One mission is planned once (default: the case study streamer/examples/table3.toml, 10.7 s at
1 kHz) and streamed once per case, the cases alternating in one run.  Each case is three
processes: ``python -m firmware_protocol emulate --serial`` (the C receiver on its own timerfd
clock, logging every firmware tick), ``socat`` joining two raw ptys (a pty pair has one path,
two programs that open their port by path need two ptys), and ``python -m streamer stream
--serial`` (``--mode live|buffered``).  A ``+stall`` case stops the streamer with SIGSTOP at half
the table's duration and resumes it with SIGCONT; the stall reported is the time between the
kernel reporting the process stopped and continued (waitpid), not the time asked for.  A
``+qemu`` case runs the receiver as ARM firmware under QEMU instead (``emulate --target
lm3s6965evb``: its SysTick is QEMU's emulated clock), with no stall.

Figures per case, all taken from what the processes logged or reported:

* on time / rows: table row i applied at firmware tick k0 + i, newly at
  that tick (the previous tick held another row), ARMED, the output equal to row i, and at no
  other tick; off grid: rows applied at another tick, more than once (``repeated`` in the JSON)
  or while ramping; missing: rows never applied.  The three add up to the rows.  k0 is the
  offset (tick - row) most rows were applied at: in buffered mode the PLAY tick (every row of
  a clean playback has it); in live mode the phase the host's grid settled at after the first
  ENABLE tick (anchoring on row 0 alone would mark every row late after a one-tick slip at the
  start, which a live stream does while it warms up).
* skipped (the streamer's report), holes, underruns, watchdog trips (the emulator's counters).
* fw grid p50/p99/max: the emulator's tick times minus the ideal grid k x period, over the ticks
  that applied a row (its own clock: a late wake-up shows here, the host's stall does not).
* exit: the streamer's exit status (1: e.g. a buffered underrun: a host stall longer than the
  lead; "ended" in the stall column: it ended before the stall was due).
* host late p50/p99/max: the streamer's lateness (its report); lead min: the smallest lead the
  buffered host saw (its report); CPU: the streamer process's user + system time (rusage).
* clock ppm: the firmware's clock error the host measured from its CLOCK pages (its report's
  ``clock`` line; +: the firmware's ticks are long), what the buffered host schedules by (the
  outside check that it followed the firmware's clock is the on-time column: every row applied
  at its own firmware tick).

Needs socat and a C compiler.  Exit 2 with one line if either is missing.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import bench_common as bc

REPO = bc.REPO
DEFAULT_MISSION = REPO / "streamer" / "examples" / "table3.toml"
START_TIMEOUT_S = 120.0  # the first emulator start compiles it
# an emulated firmware on a shared machine is not always scheduled (QEMU even less): the host
# calls the firmware silent after this long, not the default 50 ms an MCU is held to
SILENCE_MS = "300"
CASES = ("live", "live+stall", "buffered+stall")
SEQ_MOD = 1 << 16


class BenchError(Exception):
    """The bench cannot run (missing tool, a process failed to start); exit 2."""


@dataclass(frozen=True)
class Case:
    """One streamed run: the host's mode and the stall injected (0: none)."""

    mode: str
    stall_ms: float
    target: str = "host"  # the emulator's --target: host, or lm3s6965evb (QEMU)

    @property
    def name(self) -> str:
        return (self.mode + ("+stall" if self.stall_ms > 0 else "")
                + ("+qemu" if self.target != "host" else ""))


def parse_cases(text: str, stall_ms: float) -> list[Case]:
    cases = []
    for name in text.split(","):
        mode, _, extra = name.strip().partition("+")
        if mode not in ("live", "buffered") or extra not in ("", "stall", "qemu"):
            raise BenchError(f"--cases: {name!r}; expected live, live+stall, buffered, buffered+stall, "
                             "buffered+qemu")
        cases.append(Case(mode, stall_ms if extra == "stall" else 0.0,
                          "lm3s6965evb" if extra == "qemu" else "host"))
    return cases


# --------------------------------------------------------------------------- processes


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def plan(mission: Path, work: Path) -> Path:
    """The mission planned once into ``work/table.npz``."""
    out = work / "table.npz"
    proc = subprocess.run([sys.executable, "-m", "streamer", "plan", str(mission), "-o", str(out)],
                          env=_env(), capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise BenchError(f"planning {mission} failed: {proc.stderr.strip()}")
    return out


def _wait_path(path: Path, proc: subprocess.Popen, what: str) -> None:
    deadline = time.monotonic() + 30.0
    while not path.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise BenchError(f"{what} did not create {path}")
        time.sleep(0.01)


def _read_line(proc: subprocess.Popen, stream: Any, timeout_s: float, what: str) -> str:
    """One line from ``stream`` of ``proc`` (a pipe), or BenchError after ``timeout_s``."""
    import select
    deadline = time.monotonic() + timeout_s
    while True:
        ready, _, _ = select.select([stream], [], [], 0.1)
        if ready:
            line = stream.readline()
            if line:
                return str(line)
        if proc.poll() is not None or time.monotonic() > deadline:
            rest = stream.read() if proc.poll() is not None else ""
            raise BenchError(f"{what} did not start: {rest.strip() or 'no output'}")


def _stall(pid: int, stall_ms: float) -> tuple[float | None, tuple[int, Any] | None]:
    """SIGSTOP ``pid``, wait ``stall_ms``, SIGCONT: (the stall the kernel saw in ms, None), or
    (None, (wait status, rusage)) if the process had already ended (it is reaped then)."""
    os.kill(pid, signal.SIGSTOP)
    _, status, usage = os.wait4(pid, os.WUNTRACED)
    stopped_ns = time.monotonic_ns()
    if not os.WIFSTOPPED(status):
        return None, (status, usage)
    time.sleep(stall_ms / 1000.0)
    os.kill(pid, signal.SIGCONT)
    os.waitpid(pid, os.WCONTINUED)
    return (time.monotonic_ns() - stopped_ns) / 1e6, None


def run_case(case: Case, table: Path, work: Path, wheels: int, accel_step_lsb: int,
             duration_s: float, mode_args: list[str]) -> dict[str, Any]:
    """Stream ``table`` once against a fresh emulator (``mode_args``: the streamer's mode
    options); the raw results of the processes."""
    tag = case.name.replace("+", "-")
    work.mkdir(parents=True, exist_ok=True)
    fw, host, log = work / f"{tag}.fw", work / f"{tag}.host", work / f"{tag}.csv"
    procs: list[subprocess.Popen] = []
    try:
        socat = subprocess.Popen(["socat", f"pty,raw,echo=0,link={fw}", f"pty,raw,echo=0,link={host}"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(socat)
        _wait_path(fw, socat, "socat")
        _wait_path(host, socat, "socat")
        emu = subprocess.Popen([sys.executable, "-m", "firmware_protocol", "emulate", "--serial", str(fw),
                                "--wheels", str(wheels), "--rate", "1000", "--mode", "buffered",
                                "--accel-step", str(accel_step_lsb), "--log", str(log),
                                "--target", case.target],
                               env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        procs.append(emu)
        _read_line(emu, emu.stderr, START_TIMEOUT_S, "the emulator")
        out_path = work / f"{tag}.stream.txt"
        with out_path.open("w+") as out:
            streamer = subprocess.Popen([sys.executable, "-m", "streamer", "stream", str(table), "--serial",
                                         str(host), "--quiet", "--max-skipped", "1000000",
                                         "--send-timeout-ms", "5000", "--silence-ms", SILENCE_MS,
                                         *mode_args],
                                        env=_env(), stdout=subprocess.PIPE, stderr=out, text=True)
            procs.append(streamer)
            first = _read_line(streamer, streamer.stdout, START_TIMEOUT_S, "the streamer")
            stall_measured_ms: float | None = 0.0
            ended = None
            if case.stall_ms > 0:
                time.sleep(duration_s / 2)
                stall_measured_ms, ended = _stall(streamer.pid, case.stall_ms)
            rest = streamer.stdout.read()  # type: ignore[union-attr]
            status, usage = ended or os.wait4(streamer.pid, 0)[1:]
            streamer.returncode = os.waitstatus_to_exitcode(status)
            out.seek(0)
            report = first + rest + out.read()
        time.sleep(0.3)  # the safe stop's last frames reach the emulator
        emu.send_signal(signal.SIGTERM)
        _, emu_err = emu.communicate(timeout=60)
        summary = [line for line in emu_err.splitlines() if line.startswith("emulator: ")]
        if not summary or not log.exists():
            raise BenchError(f"the emulator gave no summary or log: {emu_err.strip()}")
        return {"case": case.name, "mode": case.mode, "stall_ms": case.stall_ms,
                "stall_measured_ms": stall_measured_ms, "stream_exit": streamer.returncode,
                "stream_report": report, "cpu_s": usage.ru_utime + usage.ru_stime,
                "emulator_summary": summary[-1], "log": log}
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


# --------------------------------------------------------------------------- analysis


def read_log(path: Path, wheels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns, armed, seq, w) of the emulator's per-tick CSV."""
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if rows[0][:3] != ["t_ns", "state", "seq"] or len(rows[0]) != 3 + wheels:
        raise BenchError(f"{path}: unexpected header {rows[0]}")
    body = rows[1:]
    t_ns = np.array([int(r[0]) for r in body], dtype=np.int64)
    armed = np.array([r[1] == "ARMED" for r in body], dtype=bool)
    seq = np.array([int(r[2]) for r in body], dtype=np.int64)
    w = np.array([[int(v) for v in r[3:]] for r in body], dtype=np.int64).reshape(-1, wheels)
    return t_ns, armed, seq, w


def _percentiles_us(values_ns: np.ndarray) -> dict[str, float]:
    if values_ns.size == 0:
        return {"p50_us": float("nan"), "p99_us": float("nan"), "max_us": float("nan")}
    p50, p99 = np.percentile(values_ns, [50, 99])
    return {"p50_us": float(p50) / 1e3, "p99_us": float(p99) / 1e3, "max_us": float(values_ns.max()) / 1e3}


def analyse_log(path: Path, payload: np.ndarray, rate_hz: float) -> dict[str, Any]:
    """Rows on time / off grid / missing and the grid jitter of the row ticks (see the module doc)."""
    n, wheels = payload.shape
    if n > SEQ_MOD:
        raise BenchError(f"{n} rows: the 16-bit seq wraps; plan a mission of at most {SEQ_MOD} rows")
    t_ns, armed, seq, w = read_log(path, wheels)
    if t_ns.size == 0:
        raise BenchError(f"{path}: no tick logged")
    changed = np.concatenate(([True], (seq[1:] != seq[:-1]) | ~armed[:-1]))
    ticks = np.flatnonzero(armed & changed & (seq < n))  # a table row newly applied at this tick
    row_of = seq[ticks]
    result: dict[str, Any] = {"rows": n, "ticks": int(t_ns.size)}
    if ticks.size == 0:
        result.update(on_time=0, off_grid=0, missing=n, repeated=0, first_tick=None,
                      grid=_percentiles_us(np.zeros(0, np.int64)))
        return result
    offsets, counts = np.unique(ticks - row_of, return_counts=True)
    k0 = int(offsets[np.argmax(counts)])  # the phase most rows were applied at (see the module doc)
    exact = (w[ticks] == payload[row_of]).all(axis=1)
    on_grid = ticks == k0 + row_of
    applied_rows, times = np.unique(row_of, return_counts=True)
    once = applied_rows[times == 1]
    on_time_rows = np.intersect1d(np.unique(row_of[exact & on_grid]), once)
    result.update(on_time=int(on_time_rows.size), off_grid=int(applied_rows.size - on_time_rows.size),
                  missing=int(n - applied_rows.size), repeated=int((times > 1).sum()), first_tick=k0)
    rate_mhz = round(rate_hz * 1000)
    ideal_ns = (ticks.astype(object) * 10**12 // rate_mhz).astype(np.int64)
    result["grid"] = _percentiles_us(t_ns[ticks] - ideal_ns)
    return result


_LATENESS = re.compile(r"lateness\s+p50 ([\d.]+) us, p99 ([\d.]+) us, max ([\d.]+) us")
_SKIPPED = re.compile(r"\((\d+) skipped")
_LEAD = re.compile(r"buffered\s+lead target [\d.]+ ms .*: min ([\d.]+) ms")
_CLOCK = re.compile(r"^clock\s+firmware [\d.]+ ticks/s .*: ([+-]\d+) ppm", re.M)


def parse_report(text: str) -> dict[str, Any]:
    """Lateness and skips from the streamer's report (BenchError if they are not there)."""
    late, skipped = _LATENESS.search(text), _SKIPPED.search(text)
    if late is None or skipped is None:
        raise BenchError(f"the streamer's report has no lateness/skipped line:\n{text.strip()}")
    p50, p99, mx = (float(v) for v in late.groups())
    lead, clock = _LEAD.search(text), _CLOCK.search(text)
    return {"host_late": {"p50_us": p50, "p99_us": p99, "max_us": mx}, "skipped": int(skipped.group(1)),
            "lead_min_ms": float(lead.group(1)) if lead else None,
            "clock_ppm": float(clock.group(1)) if clock else None}


def summary_counts(line: str) -> dict[str, int]:
    """The ``name N`` pairs of the emulator's summary line."""
    body = line.removeprefix("emulator: ").replace("errors:", ",")
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"([a-z][a-z_]*(?: [a-z_]+)*) (\d+)", body)}


def result_of(raw: dict[str, Any], payload: np.ndarray, rate_hz: float, duration_s: float) -> dict[str, Any]:
    counts = summary_counts(raw["emulator_summary"])
    out = {**raw, "log": str(raw["log"])}
    out.update(analyse_log(raw["log"], payload, rate_hz), **parse_report(raw["stream_report"]))
    out.update(holes=counts.get("holes"), underruns=counts.get("underruns"),
               watchdog_trips=counts.get("watchdog trips"), emulator_counts=counts,
               cpu_pct=100.0 * raw["cpu_s"] / duration_s)
    return out


# --------------------------------------------------------------------------- report


HEADERS = ("case", "exit", "on time/rows", "off grid", "missing", "skipped", "holes", "underruns", "wd trips",
           "fw grid p50/p99/max us", "host late p50/p99/max us", "lead min ms", "stall ms",
           "clock ppm", "cpu s")


def _triple(d: dict[str, float]) -> str:
    return "/".join(bc.cell(d[k]) for k in ("p50_us", "p99_us", "max_us"))


def _stall_cell(r: dict[str, Any]) -> str:
    if not r["stall_ms"]:
        return "-"
    return "ended" if r["stall_measured_ms"] is None else bc.cell(r["stall_measured_ms"])


def table_text(results: list[dict[str, Any]]) -> str:
    rounds = len({r.get("round", 0) for r in results})
    rows = [(r["case"] + (f" #{r['round'] + 1}" if rounds > 1 else ""), r["stream_exit"],
             f"{r['on_time']}/{r['rows']}", r["off_grid"], r["missing"], r["skipped"],
             r["holes"], r["underruns"], r["watchdog_trips"], _triple(r["grid"]), _triple(r["host_late"]),
             bc.cell(r["lead_min_ms"]), _stall_cell(r), bc.cell(r.get("clock_ppm")), f"{r['cpu_s']:.2f}")
            for r in results]
    return bc.format_table(HEADERS, rows)


def supports_buffered() -> bool:
    """Whether this tree's ``omnistream stream`` has ``--mode`` (buffered playback)."""
    proc = subprocess.run([sys.executable, "-m", "streamer", "stream", "--help"], env=_env(),
                          capture_output=True, text=True, timeout=120)
    return "--mode" in proc.stdout


def run_bench(mission: Path, cases: list[Case], lead_ms: float, work: Path, rounds: int = 1) -> dict[str, Any]:
    """Plan once, stream every case in turn, ``rounds`` times (the cases alternate, so a slow
    spell of the machine hits them alike); the report (results per case and round)."""
    from streamer.cli.cmd_export import table_accel_step_lsb
    from streamer.table import SetpointTable
    for tool in ("socat", os.environ.get("CC", "cc")):
        if shutil.which(tool) is None:
            raise BenchError(f"{tool} not found: install it (apt install socat gcc)")
    has_mode = supports_buffered()
    if any(c.mode == "buffered" for c in cases) and not has_mode:
        raise BenchError("omnistream stream has no --mode here (buffered playback): run the live "
                         "cases only (--cases live,live+stall)")
    table_path = plan(mission, work)
    table = SetpointTable.load(table_path)
    payload = table.payload_lsb()
    duration_s = payload.shape[0] / table.rate_hz
    results = []
    for round_no, case in ((r, c) for r in range(rounds) for c in cases):
        mode_args = ["--mode", case.mode] if has_mode else []
        if case.mode == "buffered":
            mode_args += ["--lead-ms", f"{lead_ms:g}"]
        raw = run_case(case, table_path, work / f"round{round_no}", payload.shape[1],
                       table_accel_step_lsb(table), duration_s, mode_args)
        results.append({**result_of(raw, payload, table.rate_hz, duration_s), "round": round_no})
    return {**bc.header("bench_playback"), "mission": str(mission), "rows": int(payload.shape[0]),
            "rate_hz": table.rate_hz, "lead_ms": lead_ms, "results": results}


def heading(report: dict[str, Any], mission: Path, stall_ms: float, lead_ms: float) -> str:
    return (f"playback on the emulator's clock: {report['rows']} rows at {report['rate_hz']:g} Hz "
            f"({mission.name}), stall {stall_ms:g} ms asked, buffered lead {lead_ms:g} ms, load average "
            f"{'/'.join(f'{v:.2f}' for v in report['machine']['loadavg_start']) or '-'} at the start")


def section(mission: Path = DEFAULT_MISSION, stall_ms: float = 50.0, lead_ms: float = 100.0
            ) -> tuple[str, dict[str, Any]]:
    """The default cases on ``mission`` (tools/bench_loop.py --playback): (text, report).
    Raises :class:`BenchError`."""
    with tempfile.TemporaryDirectory(prefix="bench_playback.") as tmp:
        report = run_bench(mission, parse_cases(",".join(CASES), stall_ms), lead_ms, Path(tmp))
    return heading(report, mission, stall_ms, lead_ms) + "\n" + table_text(report["results"]), report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mission", nargs="?", type=Path, default=DEFAULT_MISSION)
    p.add_argument("--cases", default=",".join(CASES), help="comma list (default %(default)s)")
    p.add_argument("--stall-ms", type=float, default=50.0, help="SIGSTOP length of the +stall cases")
    p.add_argument("--lead-ms", type=float, default=100.0, help="the buffered host's lead")
    p.add_argument("--rounds", type=int, default=1, help="repeat the cases, alternating (default 1)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    p.add_argument("--keep", type=Path, metavar="DIR", help="keep the table, logs and reports here")
    args = p.parse_args(argv)
    try:
        cases = parse_cases(args.cases, args.stall_ms)
        if not args.mission.is_file():
            raise BenchError(f"{args.mission}: no such mission file")
        with tempfile.TemporaryDirectory(prefix="bench_playback.") as tmp:
            work = args.keep or Path(tmp)
            work.mkdir(parents=True, exist_ok=True)
            report = run_bench(args.mission, cases, args.lead_ms, work, max(1, args.rounds))
    except BenchError as err:
        print(f"bench_playback: {err}", file=sys.stderr)
        return 2
    print(heading(report, args.mission, args.stall_ms, args.lead_ms))
    print(table_text(report["results"]))
    if args.json:
        bc.write_json(args.json, {**report, "argv": sys.argv[1:] if argv is None else argv})
    return 0


if __name__ == "__main__":
    sys.exit(main())
