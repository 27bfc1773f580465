#!/usr/bin/env python3
"""Benchmark: the streamer loop at 1 and 4 kHz against a C loop and other baselines, same run.

    python3 tools/bench_loop.py [--rates 1000,4000] [--seconds 10] [--loops ...] [--json FILE] [--realtime]

For each rate, one after another in fresh processes (never concurrently: they would
disturb each other), each loop's ``--seconds`` split into ``--rounds`` runs played in
turn (floor, cfloor, ours, ..., floor, ...), so that a noisy spell of the shared
machine hits every loop alike:

* ``floor``    a pure spin loop over the same deadlines: the lateness this machine lets
               any host loop reach (its own stalls: preemption, interrupts);
* ``cfloor``   the C floor loop (tools/floor_loop.c, built with ``cc`` and cached like the
               firmware emulator): the same deadline rule and the same frames to the same
               kind of pty, on absolute ``clock_nanosleep(TIMER_ABSTIME)`` with the
               timer slack at 1 ns and no spin: what a compiled loop costs and reaches here;
* ``ours``     the real ``omnistream stream --serial`` path (``run_session`` ->
               ``Streamer`` -> ``SerialTransport``) writing the Table 3 mission to a pty;
* ``ours_relative`` the same with ``time.sleep`` of the time left instead of the
               absolute sleep (same 1 ns slack and spin): which sleep is better;
* ``ours_before`` the loop before: relative sleeps, the default 50 us timer slack, a
               200 us spin, every frame through pyserial's write;
* ``ours_objects`` the same, with the frames held as one ``bytes`` object per frame
               (the layout before they became one buffer): its CPU is today's reference;
* ``sleep``    the same frames written with a relative ``time.sleep(period)``;
* ``periodic`` python-can's ``send_periodic`` cycling the SYNC frames, on python-can's
               ``serial`` interface over the same kind of pty (``--periodic-bus virtual``:
               on the virtual bus, sender-side timestamps only, since that bus cannot
               leave the process).

The pty's master side is read by a separate receiver process that stamps each frame
(same CLOCK_MONOTONIC as the senders).  Lateness is reported on both sides: ``tx``
from the sender's own clock against its absolute grid, ``rx`` as arrival minus the
ideal grid ``offset + k * period`` (offset = the earliest arrival; k = the row due, i.e.
the one after the previous row received, so skipping rows does not hide lateness).  ``p99w`` is the
median over 1-s windows of the p99 (robust to one noisy second on a shared machine);
the ratios against the floor and send_periodic use it; against the C floor loop the
ratio is the median over rounds of the two loops' p99 in the same round (the target:
ours within 1.5x).  ``--rounds`` repeats every loop that many times, interleaved.  CPU is % of one core: the loop process's CPU time
(user + system, every thread) over the loop's wall time.  Drift is the least-squares period of the arrivals against the
nominal one.  Bursts are counted from timestamps for every loop: two consecutive sends
(``tx``, stamped by each loop as it hands a frame over) or arrivals (``rx``, stamped by
the receiver: its own scheduling delays show up here too) closer than half a period.  See the README's Performance section for figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_common as bc  # noqa: E402

import numpy as np  # noqa: E402

from bench_loop_run import drift_pct, table_for  # noqa: E402
from streamer.loop import DEFAULT_SPIN_NS  # noqa: E402
import bench_cfloor  # noqa: E402
import bench_playback  # noqa: E402

RUNNER = Path(__file__).resolve().parent / "bench_loop_run.py"
LOOP_ORDER = ("floor", "cfloor", "ours", "ours_relative", "ours_before", "ours_objects", "sleep",
              "periodic")
TARGET_FLOOR_RATIO, TARGET_PERIODIC_RATIO, TARGET_CFLOOR_RATIO = 1.2, 0.5, 1.5
TARGET_DRIFT_PCT = 0.01
TARGET_CPU_SHARE = {1000.0: 0.06, 4000.0: 0.20}  # of one core, at these rates
WINDOW_S = 1.0


def run_loop(name: str, table_path: Path, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """One loop in its own process; with a receiver process on the pty unless it is the floor."""
    cmd = [sys.executable, str(RUNNER), "loop", name, "--table", str(table_path), "--out", str(out),
           "--spin-us", str(args.spin_us), "--cfloor-spin-us", str(args.cfloor_spin_us)]
    if args.realtime:
        cmd.append("--realtime")
    timeout_s = 60 + 3 * args.seconds
    if name == "floor" or (name == "periodic" and args.periodic_bus == "virtual"):
        subprocess.run(cmd + ["--tty", "virtual"], check=True, timeout=timeout_s)
        return json.loads(out.read_text())
    master, slave = os.openpty()
    rx_out = out.with_suffix(".rx.json")
    receiver = subprocess.Popen([sys.executable, str(RUNNER), "receive", str(master),
                                 "pycan" if name == "periodic" else "native", str(rx_out)],
                                pass_fds=(master,))
    os.close(master)
    try:
        proc = subprocess.Popen(cmd + ["--tty", os.ttyname(slave)])
        os.close(slave)  # the loop holds the slave side now: its exit is the receiver's EOF
        slave = -1
        proc.wait(timeout=timeout_s)
        receiver.wait(timeout=30)
    finally:
        if slave >= 0:
            os.close(slave)
        if receiver.poll() is None:
            receiver.kill()
    if proc.returncode:
        raise SystemExit(f"bench_loop: the {name} loop ({table_path.name}) exited {proc.returncode}")
    result = json.loads(out.read_text())
    result["rx"] = json.loads(rx_out.read_text())
    return result


def window_p99s_ns(lateness_ns: np.ndarray, rate_hz: float) -> list[float]:
    """The p99 of each consecutive 1-s window (a last window under half a second is dropped)."""
    size = max(1, int(WINDOW_S * rate_hz))
    windows = [lateness_ns[i:i + size] for i in range(0, lateness_ns.size, size)]
    windows = [w for w in windows if w.size >= size // 2] or windows
    return [float(np.percentile(w, 99)) for w in windows if w.size]


def lateness_summary(rounds_ns: list[np.ndarray], rate_hz: float) -> dict[str, float]:
    """p50, p99, max over all rounds pooled; p99w = median of the 1-s-window p99s of all rounds;
    the p99 of each round (``p99_rounds_us``, for ratios paired round by round)."""
    pooled = np.concatenate(rounds_ns) if rounds_ns else np.empty(0, dtype=np.int64)
    if pooled.size == 0:
        return {"p50_us": float("nan"), "p99_us": float("nan"), "p99w_us": float("nan"),
                "max_us": float("nan"), "p99_rounds_us": []}
    p50, p99 = np.percentile(pooled, [50, 99])
    windows = [p for r in rounds_ns for p in window_p99s_ns(r, rate_hz)]
    return {"p50_us": float(p50) / 1e3, "p99_us": float(p99) / 1e3,
            "p99w_us": float(np.median(windows)) / 1e3, "max_us": float(pooled.max()) / 1e3,
            "p99_rounds_us": [float(np.percentile(r, 99)) / 1e3 if r.size else float("nan")
                              for r in rounds_ns]}


def receiver_round(rx: dict[str, Any], rows: int, rate_hz: float) -> tuple[np.ndarray, dict[str, Any]]:
    """One round at the receiver: tick lateness against the ideal grid, drift, rows never received."""
    seq = np.asarray(rx["seq"], dtype=np.int64)
    stamps = np.asarray(rx["rx_ns"], dtype=np.int64)
    if seq.size:  # the table's rows in order: unwrap the 16-bit seq, stop where it starts over
        row = seq[0] + np.concatenate([[0], np.cumsum((np.diff(seq) % 65536))])
        keep = np.flatnonzero(row < rows)
        row, stamps = row[keep], stamps[keep]
    else:
        row = seq
    period = 1e9 / rate_hz
    # a tick is due when the row after the previous one received is: a late tick that skips
    # rows is as late as on the sender's clock (tx), not only as old as the row it carries
    due_row = np.concatenate([row[:1], row[:-1] + 1]) if row.size else row
    ideal = np.round(due_row * period).astype(np.int64)
    late = stamps - ideal - (np.min(stamps - ideal) if row.size else 0)
    received = int(np.unique(row).size)
    rx_bursts = int(np.count_nonzero(np.diff(stamps) < period / 2))
    return late, {"received": received, "missing": int(rows - received), "bursts": rx_bursts,
                  "drift_pct": drift_pct(row, stamps, period) if row.size > 1 else float("nan"),
                  "decode_errors": sum(rx.get("decode_errors", {}).values()),
                  "receiver_realtime": rx.get("realtime", [])}


def summarize(name: str, raws: list[dict[str, Any]]) -> dict[str, Any]:
    """One loop at one rate over all its rounds: pooled lateness, sums, medians of the rest."""
    rate = raws[0]["rate_hz"]
    sent = [r.get("rows_sent", r["rows"]) for r in raws]
    out: dict[str, Any] = {
        "loop": name, "rate_hz": rate, "rounds": len(raws), "rows": sum(r["rows"] for r in raws),
        "rows_sent": sum(sent), "cpu_share": bc.median([r["cpu_share"] for r in raws]),
        "cpu_rounds": [r["cpu_share"] for r in raws],
        "tx_bursts": sum(r["tx_bursts"] for r in raws), "skipped": sum(r["skipped"] for r in raws),
        "elapsed_s": sum(r["elapsed_s"] for r in raws),
        "tx": lateness_summary([np.asarray(r["tx_lateness_ns"], dtype=np.int64) for r in raws], rate)}
    if "rx" in raws[0]:  # the sleep loop stops at the others' wall time, behind: count what it sent
        per_round = [receiver_round(r["rx"], n, rate) for r, n in zip(raws, sent)]
        rx = lateness_summary([late for late, _ in per_round], rate)
        facts = [f for _, f in per_round]
        rx.update(received=sum(f["received"] for f in facts), missing=sum(f["missing"] for f in facts),
                  bursts=sum(f["bursts"] for f in facts),
                  drift_pct=bc.median([f["drift_pct"] for f in facts]),
                  decode_errors=sum(f["decode_errors"] for f in facts),
                  receiver_realtime=facts[0]["receiver_realtime"])
        out["rx"] = rx
        out["skipped"] = max(out["skipped"], rx["missing"])
    if "stalls" in raws[0]:
        out["stalls"] = {k: sum(r["stalls"][k] for r in raws) for k in raws[0]["stalls"]}
        out["worst_stall_us"] = max(r["worst_stall_us"] for r in raws)
    if "timer_slack_ns" in raws[0]:  # the C loop's, read back in each round
        out["timer_slack_ns"] = max(r["timer_slack_ns"] for r in raws)
    if "tx_drift_pct" in raws[0]:
        out["tx_drift_pct"] = bc.median([r["tx_drift_pct"] for r in raws])
    return out


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or a != a or b != b:
        return None
    return a / b if b > 0 else float("inf")


def _at(by_loop: dict[str, dict[str, Any]], name: str, *path: str) -> Any:
    """``by_loop[name][path...]``, or None when that loop (or side) was not run."""
    value: Any = by_loop.get(name)
    for key in path:
        value = value.get(key) if isinstance(value, dict) else None
    return value


def _paired(by_loop: dict[str, dict[str, Any]], a: str, b: str, side: str) -> float | None:
    """The median over rounds of a's p99 over b's in the same round (rounds run back to back,
    so a noisy spell of the machine weighs on both)."""
    pa, pb = _at(by_loop, a, side, "p99_rounds_us"), _at(by_loop, b, side, "p99_rounds_us")
    if not pa or not pb:
        return None
    pairs = [x / y for x, y in zip(pa, pb) if y > 0 and x == x and y == y]
    return bc.median(pairs) if pairs else None


def ratios(by_loop: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """ours against the C floor loop (p99 paired round by round, both sides, and CPU), the spin floor (p99w,
    sender side: the floor sends nothing) and send_periodic (both sides where the receiver saw
    it); ours' bursts, drift and CPU against the loop before, the relative sleep and one object
    per frame.  Loops not run give None."""
    ours = by_loop["ours"]
    at = lambda *path: _at(by_loop, *path)  # noqa: E731
    out: dict[str, Any] = {
        "ours_over_cfloor_p99_tx": _paired(by_loop, "ours", "cfloor", "tx"),
        "ours_over_cfloor_p99_rx": _paired(by_loop, "ours", "cfloor", "rx"),
        "ours_over_cfloor_cpu": _ratio(ours["cpu_share"], at("cfloor", "cpu_share")),
        "ours_over_floor_p99w_tx": _ratio(ours["tx"]["p99w_us"], at("floor", "tx", "p99w_us")),
        "ours_over_periodic_p99w_tx": _ratio(ours["tx"]["p99w_us"], at("periodic", "tx", "p99w_us")),
        "ours_over_periodic_p99w_rx": _ratio(at("ours", "rx", "p99w_us"), at("periodic", "rx", "p99w_us")),
        "relative_over_ours_p99_tx": _paired(by_loop, "ours_relative", "ours", "tx"),
        "ours_tx_bursts": ours["tx_bursts"], "ours_rx_bursts": at("ours", "rx", "bursts"),
        "ours_drift_pct": at("ours", "rx", "drift_pct"), "ours_cpu_share": ours["cpu_share"],
        "cfloor_cpu_share": at("cfloor", "cpu_share"), "relative_cpu_share": at("ours_relative", "cpu_share"),
        "before_cpu_share": at("ours_before", "cpu_share"), "objects_cpu_share": at("ours_objects", "cpu_share")}
    met: dict[str, bool] = {}
    for key, name, goal in (("ours_over_cfloor_p99_tx", "cfloor_tx", TARGET_CFLOOR_RATIO),
                            ("ours_over_floor_p99w_tx", "floor_tx", TARGET_FLOOR_RATIO),
                            ("ours_over_periodic_p99w_tx", "periodic_tx", TARGET_PERIODIC_RATIO),
                            ("ours_over_periodic_p99w_rx", "periodic_rx", TARGET_PERIODIC_RATIO)):
        if out[key] is not None:
            met[name] = out[key] <= goal
    met["bursts"] = ours["tx_bursts"] == 0
    if out["ours_drift_pct"] is not None:
        met["drift"] = abs(out["ours_drift_pct"]) < TARGET_DRIFT_PCT
    if ours["rate_hz"] in TARGET_CPU_SHARE:
        met["cpu"] = ours["cpu_share"] <= TARGET_CPU_SHARE[ours["rate_hz"]]
    if out["objects_cpu_share"] is not None:
        met["cpu_vs_objects"] = ours["cpu_share"] <= out["objects_cpu_share"]
    out["met"] = met
    return out


def print_report(runs: list[dict[str, Any]], rate_ratios: dict[float, dict[str, Any]]) -> None:
    headers = ["rate_Hz", "loop", "tx_p50", "tx_p99", "tx_p99w", "tx_max", "rx_p50", "rx_p99", "rx_p99w",
               "rx_max", "drift_%", "tx_bursts", "rx_bursts", "skipped", "cpu_%"]
    rows = []
    for r in runs:
        rx = r.get("rx", {})
        drift = rx.get("drift_pct", r.get("tx_drift_pct"))
        rows.append([round(r["rate_hz"]), r["loop"], r["tx"]["p50_us"], r["tx"]["p99_us"], r["tx"]["p99w_us"],
                     r["tx"]["max_us"], rx.get("p50_us"), rx.get("p99_us"), rx.get("p99w_us"), rx.get("max_us"),
                     None if drift is None else f"{drift:.4f}", r["tx_bursts"], rx.get("bursts"),
                     r["skipped"], r["cpu_share"] * 100])
    print(bc.format_table(headers, rows))
    print("lateness in us; tx = sender's clock vs its absolute grid, rx = arrival in the receiver process "
          "vs the ideal grid; p99w = median of 1-s-window p99s; cpu = % of one core")
    granted = next((r["rx"]["receiver_realtime"] for r in runs if "rx" in r), [])
    if granted:
        print("receiver: " + "; ".join(granted))
    for r in runs:
        if "stalls" in r:
            print(f"stall floor {r['rate_hz']:g} Hz: stalls {r['stalls']}, worst {r['worst_stall_us']:.0f} us")
    headers = ["rate_Hz", "ours/cfloor_p99_tx", "ours/cfloor_p99_rx", "ours/cfloor_cpu", "ours/floor_tx",
               "ours/periodic_tx", "ours/periodic_rx", "relative/ours_p99", "tx_bursts", "drift_%", "cpu_%",
               "cfloor_cpu_%", "relative_cpu_%", "before_cpu_%", "objects_cpu_%", "targets"]
    rows = []
    pct = lambda v: None if v is None else v * 100  # noqa: E731
    for rate, q in rate_ratios.items():
        flags = " ".join(f"{k}:{'met' if v else 'not met'}" for k, v in q["met"].items())
        rows.append([round(rate), q["ours_over_cfloor_p99_tx"], q["ours_over_cfloor_p99_rx"],
                     q["ours_over_cfloor_cpu"], q["ours_over_floor_p99w_tx"], q["ours_over_periodic_p99w_tx"],
                     q["ours_over_periodic_p99w_rx"], q["relative_over_ours_p99_tx"], q["ours_tx_bursts"],
                     None if q["ours_drift_pct"] is None else f"{q['ours_drift_pct']:.4f}",
                     pct(q["ours_cpu_share"]), pct(q["cfloor_cpu_share"]), pct(q["relative_cpu_share"]),
                     pct(q["before_cpu_share"]), pct(q["objects_cpu_share"]), flags])
    print(bc.format_table(headers, rows))
    cpu_goals = ", ".join(f"{v * 100:.0f} % at {k / 1000:g} kHz" for k, v in TARGET_CPU_SHARE.items())
    print(f"targets: ours/cfloor <= {TARGET_CFLOOR_RATIO} (p99), ours/floor <= {TARGET_FLOOR_RATIO}, "
          f"ours/periodic <= {TARGET_PERIODIC_RATIO} (p99w), tx bursts 0, |drift| < {TARGET_DRIFT_PCT} %, "
          f"cpu <= {cpu_goals} and not above ours_objects (one object per frame)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rates", default="1000,4000", help="rates in Hz, comma separated (default %(default)s)")
    p.add_argument("--seconds", type=float, default=10.0,
                   help="time each loop runs at each rate, over all rounds (default %(default)g s)")
    p.add_argument("--rounds", type=int, default=2,
                   help="split each loop's time into this many runs, interleaved (default %(default)d)")
    p.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_NS / 1000,
                   help="the streamer's spin window (default %(default)g)")
    p.add_argument("--cfloor-spin-us", type=float, default=0.0,
                   help="the C floor loop's spin window (default %(default)g: none)")
    p.add_argument("--loops", default=",".join(LOOP_ORDER),
                   help="the loops to run, comma separated; ours is always run (default: all)")
    p.add_argument("--periodic-bus", choices=("serial", "virtual"), default="serial",
                   help="where send_periodic sends: python-can's serial interface on a pty (default), "
                        "or the virtual bus (sender-side timestamps only)")
    p.add_argument("--realtime", action="store_true", help="every loop asks for SCHED_FIFO, mlockall, affinity")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    p.add_argument("--playback", nargs="?", const=bench_playback.DEFAULT_MISSION, type=Path, metavar="MISSION",
                   help="then live vs buffered against the firmware emulator with a stall "
                        "(tools/bench_playback.py; default mission: Table 3)")
    args = p.parse_args(argv)
    head = bc.header("bench_loop")  # commit, time and load at the start
    rates = [float(r) for r in args.rates.split(",")]
    chosen = set(args.loops.split(",")) | {"ours"}
    if chosen - set(LOOP_ORDER):
        print(f"bench_loop: --loops: unknown {', '.join(sorted(chosen - set(LOOP_ORDER)))}; "
              f"choose from {', '.join(LOOP_ORDER)}", file=sys.stderr)
        return 2
    order = [name for name in LOOP_ORDER if name in chosen]
    if "cfloor" in order:
        try:
            bench_cfloor.build()  # once, before any round: compiling is not part of a run
        except bench_cfloor.BuildError as err:
            print(err, file=sys.stderr)
            return 2
    runs: list[dict[str, Any]] = []
    rate_ratios: dict[float, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_loop.") as tmp:
        for rate in rates:
            table_path = Path(tmp) / f"table-{rate:g}.npz"
            table_for(rate, args.seconds / args.rounds).save(table_path)
            raws: dict[str, list[dict[str, Any]]] = {name: [] for name in order}
            for i in range(args.rounds):  # interleaved, so a noisy spell hits every loop alike
                for name in order:
                    raws[name].append(run_loop(name, table_path, args, Path(tmp) / f"{name}-{rate:g}-{i}.json"))
            by_loop = {name: summarize(name, raws[name]) for name in order}
            runs += by_loop.values()
            rate_ratios[rate] = ratios(by_loop)
    print_report(runs, rate_ratios)
    start, end = head["machine"].get("loadavg_start") or [float("nan")], os.getloadavg()
    print(f"load average {start[0]:.2f} at the start, {end[0]:.2f} at the end ({os.cpu_count()} CPUs)")
    playback = None
    if args.playback:
        try:
            text, playback = bench_playback.section(args.playback)
        except bench_playback.BenchError as err:
            print(f"bench_loop: --playback: {err}", file=sys.stderr)
            return 2
        print(text)
    if args.json:
        bc.write_json(args.json, {**head, "argv": sys.argv[1:] if argv is None else argv,
                                  "seconds": args.seconds, "rounds": args.rounds,
                                  "realtime": args.realtime,
                                  "spin_us": args.spin_us, "cfloor_spin_us": args.cfloor_spin_us,
                                  "loops": order, "loadavg_end": list(os.getloadavg()),
                                  "periodic_bus": args.periodic_bus, "runs": runs,
                                  "ratios": {f"{rate:g}": q for rate, q in rate_ratios.items()},
                                  **({"playback": playback} if playback else {})})
    return 0


if __name__ == "__main__":
    sys.exit(main())
