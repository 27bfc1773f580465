#!/usr/bin/env python3
"""Time the precompute side: build_table (plan + IK + limits), save/load, dumps.

Runs each step ``--repeat`` times on a shipped example (default: the Table 3
case study) and prints the best time per step with the command that made it::

    python3 tools/bench_table.py --example table3 --rate 1000 --repeat 5
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from firmware_protocol.dumps import c_header, table_bin  # noqa: E402
from streamer import examples  # noqa: E402
from streamer.csvdump import table_csv  # noqa: E402
from streamer.mission import load_mission  # noqa: E402
from streamer.table import SetpointTable  # noqa: E402
from streamer.tablebuild import build_table  # noqa: E402


def best_s(step: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", default="table3", choices=examples.names())
    parser.add_argument("--rate", type=float, default=1000.0, help="table rate in Hz")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    mission = load_mission(examples.path(args.example))
    table, _ = build_table(mission, rate_hz=args.rate)
    kin = table.kinematics
    rows = 1_000_000
    twist = np.random.default_rng(0).uniform(-2, 2, (3, rows))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.npz"
        steps = {
            "build_table": lambda: build_table(mission, rate_hz=args.rate),
            "save": lambda: table.save(path),
            "load (CRC verified)": lambda: SetpointTable.load(path),
            "csv": lambda: table_csv(table),
            "c-header": lambda: c_header(table.payload_lsb(), rate_hz=table.rate_hz,
                                         scale_radps_per_lsb=table.scale_radps_per_lsb),
            "bin": lambda: table_bin(table.payload_lsb(), rate_hz=table.rate_hz,
                                     scale_radps_per_lsb=table.scale_radps_per_lsb),
            f"IK {rows} rows": lambda: kin.inverse(*twist),
            f"FK {rows} rows": lambda: kin.forward(kin.inverse(*twist)),
        }
        print(f"$ python3 tools/bench_table.py {shlex.join(sys.argv[1:])}")
        print(f"{args.example}: {table.rows} rows x {table.n_wheels} wheels at {args.rate:g} Hz, "
              f"best of {args.repeat}")
        for name, step in steps.items():
            print(f"  {name:<22} {best_s(step, args.repeat) * 1e3:9.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
