#!/usr/bin/env python3
"""The child processes of tools/bench_loop.py: one loop under test, or the receiver.

    bench_loop_run.py loop NAME --table TABLE.npz --out FILE [--tty PATH] [--realtime]
    bench_loop_run.py receive FD FORMAT OUT

Each loop runs in a fresh process so that none disturbs another and the CPU time is
its own.  ``NAME`` is ``floor`` (a pure spin loop over the same deadlines, no I/O:
the lateness this machine allows any host loop, and its stalls), ``cfloor`` (the C
floor loop, tools/floor_loop.c: the same rule and frames on absolute ``clock_nanosleep``
with 1 ns timer slack), ``ours`` (the real
``streamer.session.run_session`` -> ``Streamer`` -> ``SerialTransport`` on a pty),
``ours_relative`` / ``ours_before`` (the same with relative sleeps; and with the default
timer slack, a 200 us spin and pyserial's write for every frame: the loop before),
``ours_objects`` (the same with one ``bytes`` object per frame, the previous layout),
``sleep`` (the same precomputed frames written with a relative ``time.sleep(period)``)
or ``periodic`` (python-can's ``send_periodic`` on its ``serial`` interface over the
pty, or on the ``virtual`` bus with ``--tty virtual``).  The receiver reads the pty's
master side in another process and stamps every frame on arrival (CLOCK_MONOTONIC,
the same clock as the senders' ``perf_counter_ns``).  Nothing is pinned (as
``omnistream stream`` without ``--realtime``; with ``--realtime`` every loop asks for
SCHED_FIFO, mlockall and the last CPU, as the CLI does).  Writes may block up to
``SEND_TIMEOUT_S``: the receiver is a process on a shared machine, not a device, and
may fall behind for a while; that must not end the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import gc
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_common  # noqa: E402,F401  (puts the repository on sys.path)

import numpy as np  # noqa: E402

import firmware_protocol as fp  # noqa: E402
from streamer.loop import DEFAULT_SPIN_NS  # noqa: E402

import bench_cfloor  # noqa: E402

STALL_NS = 50_000
STALL_BINS_NS = (50_000, 1_000_000, 10_000_000)
BAUD = 1_000_000
WAIT_FOR_WRITER_S = 60.0
TABLE3_S = 10.7
SEND_TIMEOUT_S = 1.0


# --------------------------------------------------------------------------- the table

def table_for(rate_hz: float, seconds: float) -> Any:
    """The paper's Table 3 mission at ``rate_hz``, cut (or chained) to ``seconds`` of rows."""
    from bench_planner import scaled_mission, table3
    from streamer.table import STATE_ARRAYS, SetpointTable
    from streamer.tablebuild import build_table
    mission = scaled_mission(table3(), max(1, math.ceil(seconds / TABLE3_S)))
    table, _report = build_table(mission, rate_hz=rate_hz)
    rows = int(round(seconds * rate_hz)) + 1
    if rows >= table.rows:
        return table
    cut = {attr: getattr(table, attr)[:rows] for attr in STATE_ARRAYS.values()}
    return SetpointTable(rate_hz=table.rate_hz, robot=table.robot, mission_sha256=table.mission_sha256,
                         scale_radps_per_lsb=table.scale_radps_per_lsb, **cut,
                         wheel_radps=table.wheel_radps[:rows], segment=table.segment[:rows],
                         segments=table.segments, stream=table.stream, source=table.source)


def realtime() -> list[str]:
    from streamer.realtime import request_realtime
    return [g.line() for g in request_realtime()]


# --------------------------------------------------------------------------- loops

def run_floor(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """The streamer's deadline rule (late: take the row for now, skip the rest; no two ticks
    under half a period apart), but spinning all the time and sending nothing: the best
    lateness any host loop can reach on this machine.  Also counts the stalls it saw."""
    n, period = table.rows, int(round(1e9 / table.rate_hz))
    half = period // 2
    lateness = np.zeros(n, dtype=np.int64)
    stamps = np.zeros(n, dtype=np.int64)
    clock = time.perf_counter_ns
    stalls = [0] * len(STALL_BINS_NS)
    worst_gap = skipped = sent = 0
    if args.realtime:
        print("\n".join(realtime()), file=sys.stderr)
    gc.disable()
    cpu0, t0 = time.process_time(), clock()
    prev, last_now, k = t0, -(1 << 62), 0
    while k < n:
        deadline = t0 + (k + 1) * period
        target = deadline if deadline - last_now >= half else last_now + half
        while True:  # every clock reading counts: a gap between two is a stall
            now = clock()
            gap, prev = now - prev, now
            if gap > STALL_NS:
                worst_gap = max(worst_gap, gap)
                stalls = [c + (gap > edge) for c, edge in zip(stalls, STALL_BINS_NS)]
            if now >= target:
                break
        j = min(k + (now - deadline) // period, n - 1)
        skipped += j - k
        lateness[sent] = now - deadline
        stamps[sent] = now
        sent += 1
        last_now, k = now, j + 1
    elapsed = (clock() - t0) * 1e-9
    gc.enable()
    return {"tx_lateness_ns": lateness[:sent].tolist(), "cpu_share": (time.process_time() - cpu0) / elapsed,
            "tx_bursts": bursts(stamps[:sent], table.rate_hz), "skipped": int(skipped), "elapsed_s": elapsed,
            "stalls": {f"over_{e // 1000}us": c for e, c in zip(STALL_BINS_NS, stalls)},
            "worst_stall_us": worst_gap / 1e3}


def _stamping(transport: Any, stamps: np.ndarray, count: list[int]) -> None:
    """Record the send time of every tick the transport is handed (one clock read, one store)."""
    send_tick, clock = transport._send_tick, time.perf_counter_ns

    def stamped(frames: Any) -> None:
        i = count[0]
        if i < stamps.size:
            stamps[i] = clock()
            count[0] = i + 1
        send_tick(frames)

    transport._send_tick = stamped


BEFORE_SPIN_NS = 200_000  # the loop's spin before its sleeps became absolute with 1 ns slack


def run_ours(table: Any, args: argparse.Namespace, objects: bool = False,
             sleep: str = "absolute") -> dict[str, Any]:
    """The real stream path of ``omnistream stream TABLE --serial TTY``; each send is stamped.

    With ``objects`` the table's ticks are first turned into a list of tuples of ``bytes``
    (one Python object per frame, built before the stream: how the frames were held before
    they became one buffer), to compare the loop's CPU on the same run.  ``sleep``:
    ``absolute`` (the loop as it is), ``relative`` (``time.sleep`` of the time left, the
    same 1 ns slack and spin) or ``before`` (relative, the thread's default slack, a
    200 us spin, every frame through pyserial's write: the loop before)."""
    from streamer.session import LinkOptions, LoopOptions, PlaybackOptions, SessionHooks, run_session
    stream = dataclasses.replace(table.stream, rate_hz=table.rate_hz)
    stamps, count = np.zeros(table.rows + 64, dtype=np.int64), [0]

    def before(streamer: Any, transport: Any) -> None:
        if objects:
            streamer._table_ticks = [tuple(bytes(f) for f in tick) for tick in streamer._table_ticks]
        if sleep != "absolute":
            streamer._sleep_until_ns = None  # the relative time.sleep
        if sleep == "before":  # and every frame through pyserial's write, as before
            streamer._timer_slack_ns, streamer.spin_ns = None, BEFORE_SPIN_NS
            transport._fd = None
        _stamping(transport, stamps, count)

    session = run_session(table, stream, LinkOptions(serial_url=args.tty, baud=BAUD, send_timeout_s=SEND_TIMEOUT_S),
                          loop=LoopOptions(spin_ns=int(args.spin_us * 1000),
                                           max_skipped=None),  # measure, never abort
                          realtime=args.realtime,
                          hooks=SessionHooks(before_start=before, on_realtime=lambda grants: print(
                              "\n".join(g.line() for g in grants), file=sys.stderr)),
                          playback=PlaybackOptions(handshake=False))  # the pty reader is protocol 1
    res, stats = session.result, session.stats
    if res.error is not None:
        raise SystemExit(f"bench_loop: the stream failed: {res.error}")
    table_stamps = stamps[:min(count[0], res.table.count)]  # the table phase: ramp and STOP after it
    return {"tx_lateness_ns": res.table.sent_lateness_ns().tolist(), "cpu_share": stats.cpu_share,
            "tx_bursts": bursts(table_stamps, table.rate_hz), "skipped": stats.skipped_rows,
            "elapsed_s": res.elapsed_s}


def run_ours_objects(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """``ours`` with the frames held as one ``bytes`` object per frame (the previous layout)."""
    return run_ours(table, args, objects=True)


def run_cfloor(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """The C floor loop (tools/floor_loop.c): the same rule and frames, compiled, on absolute
    ``clock_nanosleep`` with 1 ns timer slack.  With ``--realtime`` the policy and affinity asked
    here are inherited by the C process."""
    if args.realtime:
        print("\n".join(realtime()), file=sys.stderr)
    lateness, stamps, facts = bench_cfloor.run(serial_frames(table), table.rate_hz, args.tty,
                                               int(args.cfloor_spin_us * 1000))
    return {"tx_lateness_ns": lateness.tolist(), "cpu_share": facts["cpu_s"] / facts["elapsed_s"],
            "tx_bursts": bursts(stamps, table.rate_hz), "skipped": int(facts["skipped"]),
            "elapsed_s": facts["elapsed_s"], "timer_slack_ns": facts["slack_during_ns"]}


def run_ours_relative(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """``ours`` sleeping with ``time.sleep`` of the time left instead of an absolute sleep."""
    return run_ours(table, args, sleep="relative")


def run_ours_before(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """``ours`` as it was: relative sleeps, the default timer slack, a 200 us spin."""
    return run_ours(table, args, sleep="before")


def bursts(stamps_ns: np.ndarray, rate_hz: float) -> int:
    """Consecutive stamps closer than half a period: two frames that went out (or arrived) in a burst."""
    return int(np.count_nonzero(np.diff(stamps_ns) < 0.5e9 / rate_hz))


def serial_frames(table: Any) -> list[bytes]:
    from streamer.protocols.native import NativeAdapter
    adapter = NativeAdapter(table, "serial", dataclasses.replace(table.stream, rate_hz=table.rate_hz))
    return [tick[0] for tick in adapter.table_ticks()]


def run_sleep(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """The naive loop: write a row, ``time.sleep(period)``, repeat (relative, so it drifts)."""
    import serial
    frames, period_s = serial_frames(table), 1.0 / table.rate_hz
    stamps = np.zeros(len(frames), dtype=np.int64)
    port = serial.serial_for_url(args.tty, baudrate=BAUD, timeout=0, write_timeout=SEND_TIMEOUT_S)
    if args.realtime:
        print("\n".join(realtime()), file=sys.stderr)
    clock, sleep, write = time.perf_counter_ns, time.sleep, port.write
    cpu0, t0 = time.process_time(), clock()
    stop_ns = t0 + int(len(frames) * period_s * 1e9)  # same wall time as the others: it drifts behind
    sent = 0
    for frame in frames:
        now = clock()
        if now > stop_ns:
            break
        stamps[sent] = now
        write(frame)
        sent += 1
        sleep(period_s)
    elapsed = (clock() - t0) * 1e-9
    cpu = time.process_time() - cpu0
    port.close()
    out = _from_stamps(stamps[:sent], table.rate_hz, cpu / elapsed, elapsed)
    out["rows_sent"] = sent
    return out


def run_periodic(table: Any, args: argparse.Namespace) -> dict[str, Any]:
    """python-can's ``send_periodic`` (its thread-based cyclic task) cycling the SYNC frames."""
    import can
    lsb = table.payload_lsb()
    ticks = fp.encode_can_ticks(lsb, 0, np.full(table.rows, int(fp.Flag.ENABLE), dtype=np.uint8))
    sync_id = int(np.asarray(ticks.arbitration_ids).reshape(-1)[ticks.data.shape[1] - 1])
    msgs = [can.Message(arbitration_id=sync_id, data=bytes(ticks.data[r, -1, :4]), is_extended_id=False)
            for r in range(table.rows)]
    if args.tty == "virtual":
        bus = can.Bus(interface="virtual", channel=f"bench-{os.getpid()}", receive_own_messages=False)
    else:
        bus = can.Bus(interface="serial", channel=args.tty, baudrate=BAUD)
    n = len(msgs)
    stamps = np.zeros(n, dtype=np.int64)
    count = [0]
    task: Any = None

    def mark(_msg: Any) -> None:  # runs in the task's thread, just before each send
        i = count[0]
        if i < n:
            stamps[i] = time.perf_counter_ns()
            count[0] = i + 1
        elif task is not None:
            task.stop()

    if args.realtime:
        print("\n".join(realtime()), file=sys.stderr)
    cpu0, t0 = time.process_time(), time.perf_counter_ns()
    task = bus.send_periodic(msgs, 1.0 / table.rate_hz, modifier_callback=mark)
    while count[0] < n:
        time.sleep(0.01)
    task.stop()
    if getattr(task, "thread", None) is not None:
        task.thread.join(timeout=5.0)  # the last frame is still being sent: let it finish
    elapsed = (time.perf_counter_ns() - t0) * 1e-9
    cpu = time.process_time() - cpu0
    bus.shutdown()
    return _from_stamps(stamps, table.rate_hz, cpu / elapsed, elapsed)


def _from_stamps(stamps: np.ndarray, rate_hz: float, cpu_share: float, elapsed_s: float) -> dict[str, Any]:
    """Sender-side lateness against the absolute grid from the first send, bursts, drift."""
    period = 1e9 / rate_hz
    k = np.arange(stamps.size)
    lateness = stamps - (stamps[0] + np.round(k * period).astype(np.int64))
    return {"tx_lateness_ns": lateness.tolist(), "cpu_share": cpu_share, "elapsed_s": elapsed_s,
            "tx_bursts": bursts(stamps, rate_hz), "skipped": 0,
            "tx_drift_pct": drift_pct(k, stamps, period)}


def drift_pct(index: np.ndarray, stamps_ns: np.ndarray, period_ns: float) -> float:
    """(actual period - nominal period) / nominal, in %.

    Fitted to the lower envelope: in each of ~10 windows the earliest stamp relative to
    the nominal grid, then a least-squares line through those; a receiver that falls
    behind for a while (the machine is shared) delays stamps but never advances them,
    so the envelope follows the sender's own schedule.
    """
    if index.size < 4:
        return float("nan")
    offset = ((stamps_ns - stamps_ns[0]) - np.round((index - index[0]) * period_ns)).astype(float)
    pieces = np.array_split(np.arange(index.size), min(10, index.size // 2))
    best = [p[np.argmin(offset[p])] for p in pieces if p.size]
    slope = np.polyfit(index[best].astype(float), offset[best], 1)[0]
    return float(slope / period_ns * 100.0)


LOOPS = {"floor": run_floor, "cfloor": run_cfloor, "ours": run_ours, "ours_relative": run_ours_relative,
         "ours_before": run_ours_before, "ours_objects": run_ours_objects, "sleep": run_sleep,
         "periodic": run_periodic}


# --------------------------------------------------------------------------- receiver

def _pycan_serial(buf: bytearray, out: list[tuple[int, int]]) -> None:
    """python-can ``serial`` frames: 0xAA, u32 stamp, u8 dlc, u32 id, data, 0xBB; SYNC seq = data[0:2]."""
    while len(buf) >= 11:
        if buf[0] != 0xAA:
            del buf[0]
            continue
        size = 11 + buf[5]
        if len(buf) < size:
            return
        data = bytes(buf[10:size - 1])
        out.append((data[0] | data[1] << 8, data[2]))
        del buf[:size]


def receiver_realtime() -> list[str]:
    from streamer.realtime import DEFAULT_PRIORITY, request_realtime
    try:
        first = min(os.sched_getaffinity(0))
    except (AttributeError, OSError, ValueError):
        first = None
    return [g.line() for g in request_realtime(DEFAULT_PRIORITY + 10, first)]


def receive(fd: int, fmt: str, out_path: str) -> None:
    """Read the pty master until the writer goes away; stamp each decoded table row.

    The receiver stands in for a separate device, so it asks for SCHED_FIFO above the
    loops' priority on the first CPU (granted for root); otherwise its own scheduling
    delays on a shared machine would be most of what it measures.
    """
    granted = receiver_realtime()
    decoder, buf = fp.SerialStreamDecoder(), bytearray()
    seqs, stamps = [], []
    started, seen = time.monotonic(), False
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError as err:
            if err.errno != errno.EIO:
                raise
            chunk = b""
        now = time.perf_counter_ns()
        if not chunk:
            if seen or time.monotonic() - started > WAIT_FOR_WRITER_S:
                break
            time.sleep(0.005)  # EIO before the writer opened its side is not the end
            continue
        seen = True
        found: list[tuple[int, int]] = []
        if fmt == "native":
            found = [(m.seq, int(m.flags)) for m in decoder.feed(chunk) if isinstance(m, fp.SerialSetpoint)]
        else:
            buf += chunk
            _pycan_serial(buf, found)
        for seq, flags in found:
            if not flags & int(fp.Flag.STOP):  # table rows only, not the safe-stop ramp
                seqs.append(seq)
                stamps.append(now)
    os.close(fd)
    Path(out_path).write_text(json.dumps({"seq": seqs, "rx_ns": stamps, "realtime": granted,
                                          "decode_errors": decoder.errors.as_dict()}))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    lp = sub.add_parser("loop")
    lp.add_argument("name", choices=sorted(LOOPS))
    lp.add_argument("--table", required=True, help="a SetpointTable .npz (bench_loop.py writes it)")
    lp.add_argument("--out", required=True)
    lp.add_argument("--tty", default="")
    lp.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_NS / 1000)
    lp.add_argument("--cfloor-spin-us", type=float, default=0.0)
    lp.add_argument("--realtime", action="store_true")
    rp = sub.add_parser("receive")
    rp.add_argument("fd", type=int)
    rp.add_argument("format", choices=("native", "pycan"))
    rp.add_argument("out")
    args = p.parse_args(argv)
    if args.what == "receive":
        receive(args.fd, args.format, args.out)
        return 0
    from streamer.table import SetpointTable
    table = SetpointTable.load(args.table)
    result = LOOPS[args.name](table, args)
    result.update(rows=table.rows, rate_hz=table.rate_hz)
    Path(args.out).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
