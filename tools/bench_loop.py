#!/usr/bin/env python3
"""Benchmark: the streamer loop at 1, 2 and 5 kHz against three baselines, same run.

    python3 tools/bench_loop.py [--rates 1000,2000,5000] [--seconds 10] [--json FILE] [--realtime]

For each rate, one after another in fresh processes (never concurrently: they would
disturb each other), interleaved per rate:

* ``floor``    a pure spin loop over the same deadlines: the lateness this machine lets
               any host loop reach (its own stalls: preemption, interrupts);
* ``ours``     the real ``omnistream stream --serial`` path (``run_session`` ->
               ``Streamer`` -> ``SerialTransport``) writing the Table 3 mission to a pty;
* ``sleep``    the same frames written with a relative ``time.sleep(period)``;
* ``periodic`` python-can's ``send_periodic`` cycling the SYNC frames, on python-can's
               ``serial`` interface over the same kind of pty (``--periodic-bus virtual``:
               on the virtual bus, sender-side timestamps only, since that bus cannot
               leave the process).

The pty's master side is read by a separate receiver process that stamps each frame
(same CLOCK_MONOTONIC as the senders).  Lateness is reported on both sides: ``tx``
from the sender's own clock against its absolute grid, ``rx`` as arrival minus the
ideal grid ``offset + k * period`` (offset = the earliest arrival).  ``p99w`` is the
median over 1-s windows of the p99 (robust to one noisy second on a shared machine);
the ratios use it.  Drift is the least-squares period of the arrivals against the
nominal one.  See the README's Performance section for figures.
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

from bench_loop_run import drift_pct  # noqa: E402

RUNNER = Path(__file__).resolve().parent / "bench_loop_run.py"
LOOP_ORDER = ("floor", "ours", "sleep", "periodic")
TARGET_FLOOR_RATIO, TARGET_PERIODIC_RATIO = 1.2, 0.5
TARGET_DRIFT_PCT, TARGET_CPU_SHARE_1KHZ = 0.01, 0.25
WINDOW_S = 1.0


def run_loop(name: str, rate_hz: float, args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """One loop in its own process; with a receiver process on the pty unless it is the floor."""
    out = work / f"{name}-{rate_hz:g}.json"
    cmd = [sys.executable, str(RUNNER), "loop", name, "--rate", str(rate_hz), "--seconds",
           str(args.seconds), "--out", str(out), "--spin-us", str(args.spin_us)]
    if args.realtime:
        cmd.append("--realtime")
    timeout_s = 60 + 3 * args.seconds
    if name == "floor" or (name == "periodic" and args.periodic_bus == "virtual"):
        subprocess.run(cmd + ["--tty", "virtual"], check=True, timeout=timeout_s)
        return json.loads(out.read_text())
    master, slave = os.openpty()
    rx_out = work / f"{name}-{rate_hz:g}-rx.json"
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
        for child in (receiver,):
            if child.poll() is None:
                child.kill()
    if proc.returncode:
        raise SystemExit(f"bench_loop: the {name} loop at {rate_hz:g} Hz exited {proc.returncode}")
    result = json.loads(out.read_text())
    result["rx"] = json.loads(rx_out.read_text())
    return result


def window_p99_median_us(lateness_ns: np.ndarray, rate_hz: float) -> float:
    """Median over consecutive 1-s windows of each window's p99, in µs."""
    size = max(1, int(WINDOW_S * rate_hz))
    windows = [lateness_ns[i:i + size] for i in range(0, lateness_ns.size, size)]
    windows = [w for w in windows if w.size >= size // 2] or windows
    return float(np.median([np.percentile(w, 99) for w in windows])) / 1e3


def lateness_summary(lateness_ns: np.ndarray, rate_hz: float) -> dict[str, float]:
    if lateness_ns.size == 0:
        return {"p50_us": float("nan"), "p99_us": float("nan"), "p99w_us": float("nan"), "max_us": float("nan")}
    p50, p99 = np.percentile(lateness_ns, [50, 99])
    return {"p50_us": float(p50) / 1e3, "p99_us": float(p99) / 1e3,
            "p99w_us": window_p99_median_us(lateness_ns, rate_hz), "max_us": float(lateness_ns.max()) / 1e3}


def receiver_side(rx: dict[str, Any], rows: int, rate_hz: float) -> dict[str, Any]:
    """Arrival lateness against the ideal grid, drift and rows never received."""
    seq = np.asarray(rx["seq"], dtype=np.int64)
    stamps = np.asarray(rx["rx_ns"], dtype=np.int64)
    if seq.size:  # the table's rows in order: unwrap the 16-bit seq, stop where it starts over
        row = seq[0] + np.concatenate([[0], np.cumsum((np.diff(seq) % 65536))])
        keep = np.flatnonzero(row < rows)
        row, stamps = row[keep], stamps[keep]
    else:
        row = seq
    period = 1e9 / rate_hz
    ideal = np.round(row * period).astype(np.int64)
    late = stamps - ideal - (np.min(stamps - ideal) if row.size else 0)
    out = lateness_summary(late, rate_hz)
    out.update(received=int(np.unique(row).size), missing=int(rows - np.unique(row).size),
               drift_pct=drift_pct(row, stamps, period) if row.size > 1 else float("nan"),
               decode_errors=sum(rx.get("decode_errors", {}).values()))
    return out


def summarize(name: str, raw: dict[str, Any]) -> dict[str, Any]:
    rate = raw["rate_hz"]
    out = {"loop": name, "rate_hz": rate, "rows": raw["rows"], "rows_sent": raw.get("rows_sent", raw["rows"]),
           "cpu_share": raw["cpu_share"],
           "bursts": raw["bursts"], "skipped": raw["skipped"], "elapsed_s": raw["elapsed_s"],
           "tx": lateness_summary(np.asarray(raw["tx_lateness_ns"], dtype=np.int64), rate)}
    if "rx" in raw:  # the sleep loop stops at the others' wall time, behind: count what it sent
        out["rx"] = receiver_side(raw["rx"], raw.get("rows_sent", raw["rows"]), rate)
        out["skipped"] = max(out["skipped"], out["rx"]["missing"])
    for key in ("stalls", "worst_stall_us", "tx_drift_pct"):
        if key in raw:
            out[key] = raw[key]
    return out


def ratios(by_loop: dict[str, dict[str, Any]]) -> dict[str, Any]:
    ours, floor, periodic = by_loop["ours"], by_loop["floor"], by_loop["periodic"]

    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else float("inf")

    side = "rx" if "rx" in periodic else "tx"
    drift = ours.get("rx", {}).get("drift_pct", float("nan"))
    out = {"ours_over_floor_p99w_tx": ratio(ours["tx"]["p99w_us"], floor["tx"]["p99w_us"]),
           "ours_over_periodic_p99w": ratio(ours[side]["p99w_us"], periodic[side]["p99w_us"]),
           "ours_over_periodic_side": side,
           "ours_over_periodic_p99w_tx": ratio(ours["tx"]["p99w_us"], periodic["tx"]["p99w_us"]),
           "ours_bursts": ours["bursts"], "ours_drift_pct": drift, "ours_cpu_share": ours["cpu_share"]}
    out["met"] = {"floor_ratio": out["ours_over_floor_p99w_tx"] <= TARGET_FLOOR_RATIO,
                  "periodic_ratio": out["ours_over_periodic_p99w"] <= TARGET_PERIODIC_RATIO,
                  "bursts": ours["bursts"] == 0, "drift": abs(drift) < TARGET_DRIFT_PCT}
    if ours["rate_hz"] == 1000:
        out["met"]["cpu"] = ours["cpu_share"] <= TARGET_CPU_SHARE_1KHZ
    return out


def print_report(runs: list[dict[str, Any]], rate_ratios: dict[float, dict[str, Any]]) -> None:
    headers = ["rate_Hz", "loop", "tx_p50", "tx_p99", "tx_p99w", "tx_max", "rx_p50", "rx_p99", "rx_p99w",
               "rx_max", "drift_%", "bursts", "skipped", "cpu_%"]
    rows = []
    for r in runs:
        rx = r.get("rx", {})
        drift = rx.get("drift_pct", r.get("tx_drift_pct"))
        rows.append([round(r["rate_hz"]), r["loop"], r["tx"]["p50_us"], r["tx"]["p99_us"], r["tx"]["p99w_us"],
                     r["tx"]["max_us"], rx.get("p50_us"), rx.get("p99_us"), rx.get("p99w_us"), rx.get("max_us"),
                     None if drift is None else f"{drift:.4f}", r["bursts"], r["skipped"], r["cpu_share"] * 100])
    print(bc.format_table(headers, rows))
    print("lateness in us; tx = sender's clock vs its absolute grid, rx = arrival in the receiver process "
          "vs the ideal grid; p99w = median of 1-s-window p99s")
    for r in runs:
        if "stalls" in r:
            print(f"stall floor {r['rate_hz']:g} Hz: stalls {r['stalls']}, worst {r['worst_stall_us']:.0f} us")
    headers = ["rate_Hz", "ours/floor(tx)", "ours/periodic", "side", "ours/periodic(tx)", "bursts",
               "drift_%", "cpu_%", "targets"]
    rows = []
    for rate, q in rate_ratios.items():
        flags = " ".join(f"{k}:{'ok' if v else 'MISS'}" for k, v in q["met"].items())
        rows.append([round(rate), q["ours_over_floor_p99w_tx"], q["ours_over_periodic_p99w"],
                     q["ours_over_periodic_side"], q["ours_over_periodic_p99w_tx"], q["ours_bursts"],
                     f"{q['ours_drift_pct']:.4f}", q["ours_cpu_share"] * 100, flags])
    print(bc.format_table(headers, rows))
    print(f"targets: ours/floor <= {TARGET_FLOOR_RATIO}, ours/periodic <= {TARGET_PERIODIC_RATIO} (p99w), "
          f"bursts 0, |drift| < {TARGET_DRIFT_PCT} %, cpu <= {TARGET_CPU_SHARE_1KHZ * 100:.0f} % at 1 kHz")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rates", default="1000,2000,5000", help="rates in Hz, comma separated (default %(default)s)")
    p.add_argument("--seconds", type=float, default=10.0, help="length of each run (default %(default)g s)")
    p.add_argument("--spin-us", type=float, default=200.0, help="the streamer's spin window (default %(default)g)")
    p.add_argument("--periodic-bus", choices=("serial", "virtual"), default="serial",
                   help="where send_periodic sends: python-can's serial interface on a pty (default), "
                        "or the virtual bus (sender-side timestamps only)")
    p.add_argument("--realtime", action="store_true", help="every loop asks for SCHED_FIFO, mlockall, affinity")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = p.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",")]
    runs: list[dict[str, Any]] = []
    rate_ratios: dict[float, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_loop.") as tmp:
        for rate in rates:
            by_loop = {name: summarize(name, run_loop(name, rate, args, Path(tmp))) for name in LOOP_ORDER}
            runs += by_loop.values()
            rate_ratios[rate] = ratios(by_loop)
    print_report(runs, rate_ratios)
    if args.json:
        bc.write_json(args.json, {**bc.header("bench_loop"), "seconds": args.seconds, "realtime": args.realtime,
                                  "spin_us": args.spin_us, "periodic_bus": args.periodic_bus, "runs": runs,
                                  "ratios": {f"{rate:g}": q for rate, q in rate_ratios.items()}})
    return 0


if __name__ == "__main__":
    sys.exit(main())
