"""The cross-test's machinery: the C driver of omni_receiver.h (tests/c/omni_rx_driver.c) built
with gcc, its trace and the Python twin's for one event script, the properties every trace has,
and readers of a trace (counters, states, the STATUS pages sent)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from firmware_protocol import SerialStatus, decode_can_frame, decode_serial_frame
from firmware_protocol.receiver import COUNTER_NAMES, ReceiverConfig

from .receiver_scripts import driver_args, outputs, python_trace, script_text

REPO = Path(__file__).resolve().parent.parent
SOURCE = REPO / "tests" / "c" / "omni_rx_driver.c"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
          "-Wsign-conversion", "-O1", f"-I{REPO / 'firmware_protocol' / 'c'}"]

needs_gcc = pytest.mark.usefixtures("gcc_tool")  # skips naming the fix; fails where required


# (rows, segment pieces) of each build: the default ring and a 16-row one, both with the 16-piece
# segment rings; a 4-piece ring; and a firmware built without segments
BUILDS = ((256, 16), (16, 16), (256, 4), (256, 0))
SEGMENTS = 16  # the segment ring of the builds named by their rows alone


@pytest.fixture(scope="module")
def drivers(tmp_path_factory) -> dict[tuple[int, int], Path]:
    """The driver built for each of BUILDS (also keyed by its rows alone for the segment ring of 16)."""
    out: dict = {}
    for rows, pieces in BUILDS:
        exe = tmp_path_factory.mktemp("rx") / f"omni_rx_driver_{rows}_{pieces}"
        proc = subprocess.run(["gcc", *CFLAGS, f"-DOMNI_BUFFER_ROWS={rows}u", f"-DOMNI_RX_SEGMENTS={pieces}u",
                               str(SOURCE), "-o", str(exe)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        out[(rows, pieces)] = exe
        if pieces == SEGMENTS:
            out[rows] = exe
    return out


def c_trace(exe: Path, cfg: ReceiverConfig, events) -> list[str]:
    proc = subprocess.run([str(exe), *driver_args(cfg)], input=script_text(events).encode(),
                          capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()
    return proc.stdout.decode().splitlines()


def check(drivers, cfg: ReceiverConfig, events, rows: int = 256, pieces: int = SEGMENTS) -> list[str]:
    """Both traces equal, and the properties every trace has; returns the trace."""
    expected = python_trace(cfg, events, rows, pieces)
    assert c_trace(drivers[(rows, pieces)], cfg, events) == expected
    for line in expected:  # every STATUS frame sent is a valid page for the host's decoder
        if line.startswith("TXC"):
            _, can_id, data = line.split()
            assert type(decode_can_frame(int(can_id, 16), bytes.fromhex(data), cfg.base_id)).__name__.startswith("Status")
        elif line.startswith("TXS"):
            raw = bytes.fromhex(line.split()[1])
            assert raw[0] == 0 and raw[-1] == 0  # 0x00 before and after every frame
            assert isinstance(decode_serial_frame(raw[1:-1]), SerialStatus)
    restarts, k = set(), 0  # a reset drops the output with everything else: no ramp across it
    for e in events:
        k += e[0] == "tick"
        if e[0] == "boot":
            restarts.add(k)
    previous = (0,) * cfg.wheels
    for k, (state, out) in enumerate(outputs(expected)):
        if k in restarts:
            previous = (0,) * cfg.wheels
        assert all(abs(a - b) <= cfg.accel_step_lsb for a, b in zip(out, previous)), (previous, out)
        assert state != "DISARMED" or not any(out)
        previous = out
    return expected


def counter(trace: list[str], name: str, tick: int = -1) -> int:
    """Counter ``name`` after tick line ``tick`` (the last by default)."""
    line = [line for line in trace if line.startswith("T ")][tick]
    return int(line.split("|")[2].split()[COUNTER_NAMES.index(name)])


def states(trace: list[str]) -> list[str]:
    return [state for state, _ in outputs(trace)]


def pages(trace: list[str], base_id: int = 0x100) -> list[tuple[int, object]]:
    """(tick index, page) of every CAN STATUS frame sent (tick index: the tick line before it)."""
    out, k = [], -1
    for line in trace:
        if line.startswith("T "):
            k += 1
        elif line.startswith("TXC"):
            _, can_id, data = line.split()
            out.append((k, decode_can_frame(int(can_id, 16), bytes.fromhex(data), base_id)))
    return out
