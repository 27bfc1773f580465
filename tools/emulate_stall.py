#!/usr/bin/env python3
"""Run the firmware emulator against ``omnistream stream`` on a pty pair, stall the streamer with
SIGSTOP mid-table, and report what the emulated firmware did: the watchdog trip, the ramp-out, the
ramp-in when the stream resumes, and the largest output change between two ticks.

    tools/emulate_stall.py [MISSION.toml] [--stall-ms 100] [--after-s 1.0] [--keep DIR]

Needs socat and a C compiler.  Without MISSION a short omni3 mission ending at 0.3 m/s is planned.
Every trip is listed (a loaded machine stalls the streamer or socat now and then too); the one
with the longest gap in the rows, the SIGSTOP, is marked.
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from streamer.table import SetpointTable  # noqa: E402
from tests.emulator_support import MOVING_END  # noqa: E402

ACCEL_STEP_LSB = 40


def run(work: Path, mission: Path, stall_ms: float, after_s: float) -> tuple[str, str, str]:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    py = sys.executable
    subprocess.run([py, "-m", "streamer", "plan", str(mission), "-o", str(work / "table.npz")],
                   env=env, check=True, stdout=subprocess.DEVNULL)
    fw, host = work / "fw", work / "host"
    socat = subprocess.Popen(["socat", f"pty,raw,echo=0,link={fw}", f"pty,raw,echo=0,link={host}"])
    try:
        while not (fw.exists() and host.exists()):
            time.sleep(0.02)
        emu = subprocess.Popen([py, "-m", "firmware_protocol", "emulate", "--serial", str(fw),
                                "--wheels", "3", "--rate", "1000", "--accel-step", str(ACCEL_STEP_LSB),
                                "--log", str(work / "emulator.csv")],
                               env=env, stderr=subprocess.PIPE, text=True)
        emu.stderr.readline()  # "omni_emulator: running on ..."
        streamer = subprocess.Popen([py, "-m", "streamer", "stream", str(work / "table.npz"),
                                     "--serial", str(host), "--quiet", "--max-skipped", "1000000",
                                     "--send-timeout-ms", "5000"], env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        streamer.stdout.readline()  # "streaming ...": the loop starts
        time.sleep(after_s)
        os.kill(streamer.pid, signal.SIGSTOP)
        time.sleep(stall_ms / 1000.0)
        os.kill(streamer.pid, signal.SIGCONT)
        out, err = streamer.communicate(timeout=300)
        time.sleep(0.2)
        emu.send_signal(signal.SIGTERM)
        _, emu_err = emu.communicate(timeout=60)
        return out + err + f"(streamer exit {streamer.returncode})", emu_err.strip(), \
            f"emulator exit {emu.returncode}"
    finally:
        socat.terminate()
        socat.wait(timeout=30)


def analyse(work: Path, stall_ms: float) -> list[str]:
    payload = SetpointTable.load(work / "table.npz").payload_lsb()
    with (work / "emulator.csv").open(newline="") as f:
        rows = list(csv.reader(f))[1:]
    state = [r[1] for r in rows]
    seq = np.array([int(r[2]) for r in rows])
    w = np.array([[int(v) for v in r[3:]] for r in rows])
    moves = np.abs(np.diff(np.vstack([np.zeros((1, w.shape[1]), int), w]), axis=0))
    lines = [f"ticks {len(rows)}, largest output change between two ticks {moves.max()} LSB "
             f"(accel step {ACCEL_STEP_LSB})"]
    exact = [k for k in range(len(rows)) if state[k] == "ARMED" and seq[k] < len(payload)
             and (w[k] == payload[seq[k]]).all()]
    trips: list[int] = []
    k = 1
    while k < len(rows):
        if state[k] == "STOPPING" and state[k - 1] == "ARMED" and seq[k - 1] < len(payload) - 1:
            out_end = next((j for j in range(k, len(rows)) if state[j] != "STOPPING"), len(rows))
            moving = next((j for j in range(out_end, len(rows)) if w[j].any()), len(rows))
            back = next((j for j in exact if j > out_end), None)
            if back is None:
                break
            gap = int(seq[back] - seq[k - 1])
            trips.append(gap)
            lines.append(
                f"trip after tick {k - 1} (row {seq[k - 1]}, output {w[k - 1].tolist()}): ramp-out "
                f"{out_end - k} ticks, at rest {moving - out_end} ticks, ramp-in {back - moving} ticks "
                f"({sorted(set(state[moving:back]))}), row {seq[back]} played exactly at tick {back} "
                f"({gap} rows later)")
            k = back
        k += 1
    if trips:  # the longest host gap is the SIGSTOP (the others: the loaded machine)
        longest = 1 + int(np.argmax(trips))
        lines[longest] += f"  <- the {stall_ms:g} ms SIGSTOP"
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mission", nargs="?", type=Path)
    parser.add_argument("--stall-ms", type=float, default=100.0)
    parser.add_argument("--after-s", type=float, default=1.0)
    parser.add_argument("--keep", type=Path, help="write the table and the emulator CSV here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="emulate_stall."))
    work.mkdir(parents=True, exist_ok=True)
    mission = args.mission
    if mission is None:
        mission = work / "moving_end.toml"
        mission.write_text(MOVING_END)
    stream_text, summary, exit_line = run(work, mission, args.stall_ms, args.after_s)
    print(stream_text.strip())
    print(summary.splitlines()[-1])
    print(exit_line)
    print("\n".join(analyse(work, args.stall_ms)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
