#!/usr/bin/env python3
"""Measure the streaming loop: lateness p50/p99/max and CPU share at a fixed rate.

Streams a synthetic table (smooth wheel speeds, the native protocol) through the
real loop for ``--seconds`` to a real pty (drained by a separate process) or to
python-can's virtual bus, and prints the figures with the command that made
them.  Example::

    python3 tools/measure_loop.py --target pty --seconds 10 --rate 1000
    python3 tools/measure_loop.py --target virtual --seconds 10 --realtime
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from streamer.loop import DEFAULT_SPIN_NS, Streamer  # noqa: E402
from streamer.loopstats import summarize  # noqa: E402
from streamer.mission import RobotConfig, StreamConfig  # noqa: E402
from streamer.protocols.native import NativeAdapter  # noqa: E402
from streamer.table import SetpointTable  # noqa: E402
from streamer.transport import CanTransport, SerialTransport  # noqa: E402

DRAIN = ("import os, sys\nfd = int(sys.argv[1])\nwhile True:\n    try:\n        d = os.read(fd, 65536)\n"
         "    except OSError:\n        break\n    if not d:\n        break\n")


def synthetic_table(seconds: float, rate_hz: float) -> SetpointTable:
    robot = RobotConfig(kind="omni3", wheel_radius_m=0.05, max_wheel_speed_radps=60.0,
                        max_wheel_accel_radps2=400.0, base_radius_m=0.2,
                        wheel_angles_rad=tuple(np.radians([90.0, 210.0, 330.0])), directions=(1, 1, 1))
    rows = int(round(seconds * rate_hz)) + 1
    t_s = np.arange(rows) / rate_hz
    wheel = 20.0 * np.sin(2 * np.pi * 0.2 * t_s[:, None] + np.array([0.0, 2.1, 4.2]))
    zeros = np.zeros(rows)
    return SetpointTable(rate_hz=rate_hz, robot=robot, mission_sha256="0" * 64,
                         scale_radps_per_lsb=0.01, t_s=t_s, x_m=zeros, y_m=zeros, theta_rad=zeros,
                         vx_mps=zeros, vy_mps=zeros, omega_radps=zeros, vx_body_mps=zeros,
                         vy_body_mps=zeros, wheel_radps=wheel, stream=StreamConfig(rate_hz=rate_hz))


def open_target(target: str) -> tuple[object, subprocess.Popen | None]:
    if target == "virtual":
        return CanTransport(interface="virtual", channel=f"measure-{uuid.uuid4().hex}"), None
    master, slave = os.openpty()
    path = os.ttyname(slave)
    drain = subprocess.Popen([sys.executable, "-c", DRAIN, str(master)], pass_fds=(master,))
    os.close(master)
    transport = SerialTransport(path)
    transport.open()
    os.close(slave)
    return transport, drain


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", choices=("pty", "virtual"), default="pty")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_NS / 1000)
    parser.add_argument("--realtime", action="store_true")
    args = parser.parse_args()
    table = synthetic_table(args.seconds, args.rate)
    transport, drain = open_target(args.target)
    if args.realtime:
        from streamer.realtime import request_realtime
        for grant in request_realtime():
            print(f"realtime: {grant.line()}")
    with transport:
        adapter = NativeAdapter(table, transport.kind, table.stream)
        streamer = Streamer(transport, adapter, rate_hz=args.rate,
                            max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2,
                            spin_ns=int(args.spin_us * 1000))
        result = streamer.run()
    if drain is not None:
        drain.wait(timeout=10)
    stats = summarize(result, adapter.bus_load(1_000_000))
    print("command: python3 tools/measure_loop.py " + shlex.join(sys.argv[1:]))
    print(f"target {args.target}, {table.rows} rows at {args.rate:g} Hz, spin {args.spin_us:g} us, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    for line in stats.lines():
        print(line)
    if result.error is not None:
        print(f"error: {result.error}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
