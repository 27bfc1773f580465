"""Helpers for the firmware emulator tests: start ``python -m firmware_protocol emulate`` and the
streamer as separate processes, read the emulator's per-tick CSV and check what must hold in any
trace, however loaded the machine (no step, ramps towards their target, zero when disarmed)."""

from __future__ import annotations

import contextlib
import csv
import os
import re
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import cli_env

ACCEL_STEP_LSB = 40  # 400 rad/s^2 at 1 kHz and 0.01 rad/s per LSB: the missions' max_wheel_accel
# an emulator on this shared 2-core machine stalls up to ~80 ms (a real MCU does not): silence
# is a fault after this long in these tests (the silence tests themselves use the default)
SILENCE_MS = "300"
# the emulator answers the handshake from its own process: in the VM of tools/vcan-vm or on a
# loaded machine that can take longer than the 500 ms a real MCU is given (a later value wins)
HANDSHAKE_MS = "5000"
START_TIMEOUT_S = 120.0  # the first start compiles the emulator; the VM is several times slower
# The short mission of test_stream_pty, ending at 0.3 m/s: the last row is not zero, so the
# streamer's safe stop ramps it down and the receiver's STOPPING ticks carry that ramp.
MOVING_END = """
[units]
length = "m"
angle = "deg"
[path]
posture = "cycloidal"
[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.20
max_wheel_speed = 60.0
max_wheel_accel = 400.0
[[waypoints]]
x = 0.0
y = 0.0
v = 0.0
heading = 0
theta = 0
[[waypoints]]
x = 0.3
y = 0.1
v = 0.4
heading = 10
theta = 20
[[waypoints]]
x = 0.6
y = 0.0
v = 0.3
heading = -10
theta = 30
"""


@dataclass(frozen=True)
class Trace:
    """The emulator's log: one entry per firmware tick."""

    t_ns: np.ndarray      # (ticks,) int64
    state: list[str]      # DISARMED | ARMED | STOPPING | LATCHED
    seq: np.ndarray       # (ticks,) int
    w: np.ndarray         # (ticks, wheels) int, LSB as applied

    def runs(self) -> list[tuple[str, int, int]]:
        """(state, first tick, last tick + 1) of each run of equal states."""
        out: list[tuple[str, int, int]] = []
        for k, s in enumerate(self.state):
            if out and out[-1][0] == s:
                out[-1] = (s, out[-1][1], k + 1)
            else:
                out.append((s, k, k + 1))
        return out


def read_trace(path: Path, wheels: int) -> Trace:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t_ns", "state", "seq", *(f"w{i}" for i in range(wheels))], rows[0]
    body = rows[1:]
    return Trace(t_ns=np.array([int(r[0]) for r in body], dtype=np.int64),
                 state=[r[1] for r in body], seq=np.array([int(r[2]) for r in body]),
                 w=np.array([[int(v) for v in r[3:]] for r in body], dtype=np.int64).reshape(-1, wheels))


def assert_no_step(trace: Trace, step: int = ACCEL_STEP_LSB) -> int:
    """No applied output changes by more than ``step`` between two ticks (from rest at boot);
    returns the largest change seen."""
    moves = np.abs(np.diff(np.vstack([np.zeros((1, trace.w.shape[1]), np.int64), trace.w]), axis=0))
    worst = int(moves.max())
    k = int(np.argmax(moves.max(axis=1)))
    assert worst <= step, f"tick {k} ({trace.state[k]}) moved by {worst} LSB > {step}"
    return worst


def assert_states_are_consistent(trace: Trace, payload: np.ndarray) -> None:
    """DISARMED outputs are zero; STOPPING never moves away from zero; ARMED never moves away from
    the table row of its seq."""
    assert set(trace.state) <= {"DISARMED", "ARMED", "STOPPING", "LATCHED"}, set(trace.state)
    prev = np.zeros(trace.w.shape[1], np.int64)
    for k, state in enumerate(trace.state):
        w = trace.w[k]
        if state in ("DISARMED", "LATCHED"):
            assert not w.any(), (k, state, w)
        elif state == "STOPPING":
            assert (np.abs(w) <= np.abs(prev)).all(), (k, prev, w)
        elif trace.seq[k] < len(payload):
            target = payload[trace.seq[k]].astype(np.int64)
            assert (np.abs(w - target) <= np.abs(prev - target)).all(), (k, prev, w, target)
        prev = w


def exact_ticks(trace: Trace, payload: np.ndarray) -> np.ndarray:
    """Indices of ARMED ticks whose output is exactly the table row of their seq."""
    idx = [k for k, s in enumerate(trace.state) if s == "ARMED" and trace.seq[k] < len(payload)
           and (trace.w[k] == payload[trace.seq[k]]).all()]
    return np.array(idx, dtype=int)


FINAL_COUNTS_MISSING = "counts after the stop did not come"  # a verdict's words for it


def verdict_line(report: str) -> str:
    """The ``verdict ...`` line of a streamer's report."""
    return next(line for line in report.splitlines() if line.startswith("verdict "))


def applied_in_verdict(report: str, rows: int) -> int | None:
    """The rows the host's verdict says the firmware applied (all of them when it names no count);
    None when the verdict says the firmware's counts after the stop did not come (the host's
    count is then its last page's, behind the firmware's by design)."""
    verdict = verdict_line(report)
    if FINAL_COUNTS_MISSING in verdict:
        return None
    found = re.search(r"the firmware applied (\d+) of the (\d+) rows", verdict)
    return int(found.group(1)) if found else rows


def summary_counts(line: str) -> dict[str, int]:
    """The ``name N`` pairs of the summary line: ``emulator: ticks 123, applied 100, ...``."""
    body = line.removeprefix("emulator: ").replace("errors:", ",")
    return {m.group(1): int(m.group(2))
            for m in re.finditer(r"([a-z][a-z_]*(?: [a-z_]+)*) (\d+)", body)}


class Reaper:
    """Processes a test started; :meth:`reap` kills whatever still runs (a failed assertion must not
    leave an emulator ticking on the shared machine)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def add(self, proc: subprocess.Popen) -> subprocess.Popen:
        self.procs.append(proc)
        return proc

    def reap(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGCONT)
                proc.kill()
                proc.communicate(timeout=30)


class EmulatorRun:
    """``python -m firmware_protocol emulate`` in its own process, logging to ``log``."""

    def __init__(self, reaper: Reaper, tmp_path: Path, link: list[str], wheels: int = 3,
                 *extra: str) -> None:
        self.log = tmp_path / "emulator.csv"
        self.wheels = wheels
        self.proc = reaper.add(subprocess.Popen(
            [sys.executable, "-m", "firmware_protocol", "emulate", *link, "--wheels", str(wheels),
             "--accel-step", str(ACCEL_STEP_LSB), "--log", str(self.log), *extra],
            env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        self.banner = self._read_banner()

    def _read_banner(self) -> str:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.proc.stderr], [], [], 1.0)
            if ready:
                line = self.proc.stderr.readline()
                if "running on" in line:
                    return line
                if not line:
                    break
        self.proc.kill()
        raise AssertionError(f"the emulator did not start: {self.proc.communicate()}")

    def stop(self) -> tuple[int, str, Trace]:
        """SIGTERM; returns (exit status, summary line, trace)."""
        self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=60)
        lines = err.strip().splitlines()
        assert lines and lines[-1].startswith("emulator: "), err
        return self.proc.returncode, lines[-1], read_trace(self.log, self.wheels)


def start_streamer(reaper: Reaper, source: Path, link: list[str], *extra: str) -> subprocess.Popen:
    """``python -m streamer stream SOURCE LINK`` (no live progress line); ``--max-skipped`` is
    raised so a stall resumes the table instead of ending it, a port that a loaded machine
    drains late (the emulator, on a loaded machine) is waited for, and so is an emulator that
    the machine did not schedule (``SILENCE_MS``; a later ``--silence-ms`` wins), and so is its
    handshake answer (``HANDSHAKE_MS``)."""
    return reaper.add(subprocess.Popen(
        [sys.executable, "-m", "streamer", "stream", str(source), *link, "--quiet",
         "--max-skipped", "1000000", "--send-timeout-ms", "5000", "--silence-ms", SILENCE_MS,
         "--handshake-ms", HANDSHAKE_MS, *extra],
        env=cli_env(),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))


def wait_streaming(proc: subprocess.Popen, timeout_s: float = START_TIMEOUT_S) -> str:
    """The streamer's first stdout line (``streaming ...``), printed when the loop starts."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    assert ready, "the streamer printed nothing"
    line = proc.stdout.readline()
    assert line.startswith("streaming"), (line, proc.stderr.read() if proc.poll() is not None else "")
    return line


def stall(proc: subprocess.Popen, after_s: float, for_s: float) -> None:
    """SIGSTOP ``proc`` ``after_s`` from now for ``for_s``, then SIGCONT; nothing when it has
    ended by then (a slow guest's stream can end before the stall it was meant to get)."""
    time.sleep(after_s)
    if proc.poll() is not None:
        return
    try:
        os.kill(proc.pid, signal.SIGSTOP)
    except ProcessLookupError:
        return
    try:
        time.sleep(for_s)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)


# fixtures of the emulator tests (pty and process ones), imported by those modules
@pytest.fixture()
def reaper():
    reaper = Reaper()
    yield reaper
    reaper.reap()


@pytest.fixture()
def pty_pair(tmp_path: Path, socat_tool: str):
    """Two linked ptys (socat), as paths: (emulator side, streamer side).  Unlike ``pty_links`` the
    pair outlives the emulator, as a UART outlives a resetting MCU: the restart tests need it."""
    a, b = tmp_path / "pty-emulator", tmp_path / "pty-streamer"
    proc = subprocess.Popen([socat_tool, f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while not (a.exists() and b.exists()):
        assert time.monotonic() < deadline and proc.poll() is None, "socat did not start"
        time.sleep(0.02)
    yield str(a), str(b)
    proc.terminate()
    proc.wait(timeout=30)


@pytest.fixture()
def pty_links(tmp_path: Path) -> tuple[list[str], list[str]]:
    """(the emulator's link options, the streamer's) over a real pty: ``emulate --pty PATH``
    opens the pty and links PATH to the end the streamer opens (``--serial PATH``)."""
    link = str(tmp_path / "fw")
    return ["--pty", link], ["--serial", link]
