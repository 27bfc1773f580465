#!/usr/bin/env python3
"""Benchmark: the streamer loop at 1, 2 and 5 kHz against three baselines, same run.

    python3 tools/bench_loop.py [--rates 1000,2000,5000] [--seconds 10] [--json FILE] [--realtime]

For each rate, one after another in fresh processes (never concurrently: they would
disturb each other), each loop's ``--seconds`` split into ``--rounds`` runs played in
turn (floor, ours, sleep, periodic, floor, ...), so that a noisy spell of the shared
machine hits every loop alike:

* ``floor``    a pure spin loop over the same deadlines: the lateness this machine lets
               any host loop reach (its own stalls: preemption, interrupts);
* ``ours``     the real ``omnistream stream --serial`` path (``run_session`` ->
               ``Streamer`` -> ``SerialTransport``) writing the Table 3 mission to a pty;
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
the ratios use it.  Drift is the least-squares period of the arrivals against the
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
import bench_playback  # noqa: E402

RUNNER = Path(__file__).resolve().parent / "bench_loop_run.py"
LOOP_ORDER = ("floor", "ours", "ours_objects", "sleep", "periodic")
TARGET_FLOOR_RATIO, TARGET_PERIODIC_RATIO = 1.2, 0.5
TARGET_DRIFT_PCT, TARGET_CPU_SHARE_1KHZ = 0.01, 0.25
WINDOW_S = 1.0


def run_loop(name: str, table_path: Path, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """One loop in its own process; with a receiver process on the pty unless it is the floor."""
    cmd = [sys.executable, str(RUNNER), "loop", name, "--table", str(table_path), "--out", str(out),
           "--spin-us", str(args.spin_us)]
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
    """p50, p99, max over all rounds pooled; p99w = median of the 1-s-window p99s of all rounds."""
    pooled = np.concatenate(rounds_ns) if rounds_ns else np.empty(0, dtype=np.int64)
    if pooled.size == 0:
        return {"p50_us": float("nan"), "p99_us": float("nan"), "p99w_us": float("nan"), "max_us": float("nan")}
    p50, p99 = np.percentile(pooled, [50, 99])
    windows = [p for r in rounds_ns for p in window_p99s_ns(r, rate_hz)]
    return {"p50_us": float(p50) / 1e3, "p99_us": float(p99) / 1e3,
            "p99w_us": float(np.median(windows)) / 1e3, "max_us": float(pooled.max()) / 1e3}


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
    if "tx_drift_pct" in raws[0]:
        out["tx_drift_pct"] = bc.median([r["tx_drift_pct"] for r in raws])
    return out


def ratios(by_loop: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """ours against the floor (sender side: the floor sends nothing) and against send_periodic
    (both sides where the receiver saw it), and ours' own bursts, drift and CPU (against the
    same loop with one object per frame)."""
    ours, floor, periodic = by_loop["ours"], by_loop["floor"], by_loop["periodic"]
    objects = by_loop["ours_objects"]

    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else float("inf")

    drift = ours.get("rx", {}).get("drift_pct", float("nan"))
    out = {"ours_over_floor_p99w_tx": ratio(ours["tx"]["p99w_us"], floor["tx"]["p99w_us"]),
           "ours_over_periodic_p99w_tx": ratio(ours["tx"]["p99w_us"], periodic["tx"]["p99w_us"]),
           "ours_over_periodic_p99w_rx": (ratio(ours["rx"]["p99w_us"], periodic["rx"]["p99w_us"])
                                          if "rx" in periodic else None),
           "ours_tx_bursts": ours["tx_bursts"], "ours_rx_bursts": ours.get("rx", {}).get("bursts"),
           "ours_drift_pct": drift, "ours_cpu_share": ours["cpu_share"],
           "objects_cpu_share": objects["cpu_share"]}
    out["met"] = {"floor_tx": out["ours_over_floor_p99w_tx"] <= TARGET_FLOOR_RATIO,
                  "periodic_tx": out["ours_over_periodic_p99w_tx"] <= TARGET_PERIODIC_RATIO}
    if out["ours_over_periodic_p99w_rx"] is not None:
        out["met"]["periodic_rx"] = out["ours_over_periodic_p99w_rx"] <= TARGET_PERIODIC_RATIO
    out["met"].update(bursts=ours["tx_bursts"] == 0, drift=abs(drift) < TARGET_DRIFT_PCT)
    if ours["rate_hz"] == 1000:
        out["met"]["cpu"] = ours["cpu_share"] <= TARGET_CPU_SHARE_1KHZ
        out["met"]["cpu_vs_objects"] = ours["cpu_share"] <= objects["cpu_share"]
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
          "vs the ideal grid; p99w = median of 1-s-window p99s")
    granted = next((r["rx"]["receiver_realtime"] for r in runs if "rx" in r), [])
    if granted:
        print("receiver: " + "; ".join(granted))
    for r in runs:
        if "stalls" in r:
            print(f"stall floor {r['rate_hz']:g} Hz: stalls {r['stalls']}, worst {r['worst_stall_us']:.0f} us")
    headers = ["rate_Hz", "ours/floor_tx", "ours/periodic_tx", "ours/periodic_rx", "tx_bursts", "rx_bursts",
               "drift_%", "cpu_%", "objects_cpu_%", "targets"]
    rows = []
    for rate, q in rate_ratios.items():
        flags = " ".join(f"{k}:{'met' if v else 'not met'}" for k, v in q["met"].items())
        rows.append([round(rate), q["ours_over_floor_p99w_tx"], q["ours_over_periodic_p99w_tx"],
                     q["ours_over_periodic_p99w_rx"], q["ours_tx_bursts"], q["ours_rx_bursts"],
                     f"{q['ours_drift_pct']:.4f}", q["ours_cpu_share"] * 100, q["objects_cpu_share"] * 100,
                     flags])
    print(bc.format_table(headers, rows))
    print(f"targets: ours/floor <= {TARGET_FLOOR_RATIO}, ours/periodic <= {TARGET_PERIODIC_RATIO} (p99w), "
          f"tx bursts 0, |drift| < {TARGET_DRIFT_PCT} %, cpu <= {TARGET_CPU_SHARE_1KHZ * 100:.0f} % at 1 kHz "
          "and not above ours_objects (one object per frame)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rates", default="1000,2000,5000", help="rates in Hz, comma separated (default %(default)s)")
    p.add_argument("--seconds", type=float, default=10.0,
                   help="time each loop runs at each rate, over all rounds (default %(default)g s)")
    p.add_argument("--rounds", type=int, default=2,
                   help="split each loop's time into this many runs, interleaved (default %(default)d)")
    p.add_argument("--spin-us", type=float, default=200.0, help="the streamer's spin window (default %(default)g)")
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
    runs: list[dict[str, Any]] = []
    rate_ratios: dict[float, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_loop.") as tmp:
        for rate in rates:
            table_path = Path(tmp) / f"table-{rate:g}.npz"
            table_for(rate, args.seconds / args.rounds).save(table_path)
            raws: dict[str, list[dict[str, Any]]] = {name: [] for name in LOOP_ORDER}
            for i in range(args.rounds):  # interleaved, so a noisy spell hits every loop alike
                for name in LOOP_ORDER:
                    raws[name].append(run_loop(name, table_path, args, Path(tmp) / f"{name}-{rate:g}-{i}.json"))
            by_loop = {name: summarize(name, raws[name]) for name in LOOP_ORDER}
            runs += by_loop.values()
            rate_ratios[rate] = ratios(by_loop)
    print_report(runs, rate_ratios)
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
                                  "spin_us": args.spin_us, "periodic_bus": args.periodic_bus, "runs": runs,
                                  "ratios": {f"{rate:g}": q for rate, q in rate_ratios.items()},
                                  **({"playback": playback} if playback else {})})
    return 0


if __name__ == "__main__":
    sys.exit(main())
