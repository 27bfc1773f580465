#!/usr/bin/env python3
"""Stop latency seen from the receiving side: signal -> first safe-stop ramp tick on the bus.

    python3 tools/measure_stop_latency.py [--rate HZ] [--trials N]

Each trial streams the paper's case study (planned at ``--rate``) with the real loop and the
native adapter onto python-can's virtual bus; a receiver thread on the same channel stamps
every SYNC as it arrives; a timer thread sends this process a real SIGINT at a random phase of
a period, half a second in.  The figure is the arrival of the first STOP-ramp SYNC minus the
moment the signal was sent: what a firmware would see.  Run it with ``PYTHONPATH`` pointing
at two checkouts to compare them in the same conditions.  It prints the median, the maximum
and the minimum over the trials, and the rate's period for scale.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import threading
import time
import uuid

import can

import firmware_protocol as fp
from streamer import examples
from streamer.loop import Streamer
from streamer.mission import load_mission
from streamer.protocols.native import NativeAdapter
from streamer.safestop import stop_signals
from streamer.transport import CanTransport


def build(rate_hz: float):
    try:
        from streamer.tablebuild import build_table
    except ImportError:  # an older checkout
        from streamer.table import build_table  # type: ignore[attr-defined,no-redef]
    return build_table(load_mission(examples.path("table3")), rate_hz=rate_hz)[0]


def one_trial(table, rate_hz: float) -> float:
    """Milliseconds from the signal to the first STOP-ramp SYNC at the receiver."""
    channel = uuid.uuid4().hex
    sync_id = table.stream.base_id + 2
    rx = can.Bus(interface="virtual", channel=channel)
    first_ns: list[int] = []

    def receive() -> None:
        while (msg := rx.recv(2.0)) is not None:
            if msg.arbitration_id == sync_id and msg.data[2] & int(fp.Flag.STOP) and not first_ns:
                first_ns.append(time.perf_counter_ns())

    receiver = threading.Thread(target=receive)
    receiver.start()
    sent_ns: list[int] = []

    def fire() -> None:
        time.sleep(0.5 + random.random() / rate_hz)
        sent_ns.append(time.perf_counter_ns())
        os.kill(os.getpid(), signal.SIGINT)

    with CanTransport(interface="virtual", channel=channel) as transport:
        streamer = Streamer(transport, NativeAdapter(table, "can", table.stream),
                            rate_hz=rate_hz,
                            max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2)
        threading.Thread(target=fire).start()
        with stop_signals(streamer.request_stop):  # what the command line wraps a stream in
            streamer.run()
    receiver.join()
    rx.shutdown()
    return (first_ns[0] - sent_ns[0]) / 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=10.0, help="stream rate in Hz (default 10)")
    parser.add_argument("--trials", type=int, default=20)
    args = parser.parse_args()
    table = build(args.rate)
    latencies = sorted(one_trial(table, args.rate) for _ in range(args.trials))
    print(f"rate {args.rate:g} Hz (period {1000 / args.rate:g} ms), {args.trials} trials: signal -> "
          f"first ramp SYNC at the receiver: median {statistics.median(latencies):.1f} ms, "
          f"max {latencies[-1]:.1f} ms, min {latencies[0]:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
