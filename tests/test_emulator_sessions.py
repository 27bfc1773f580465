"""The firmware emulator and sessions (protocol 3), on real pty pairs: an emulator killed (-9) mid-table
and restarted on the same path is a new boot that never arms from the stream that began before it
(live without a handshake, and buffered), while a stream that starts after it does arm; ``--clock-ppm``
detunes its tick while it reports the nominal rate."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol.messages import ControlConfigA, ControlConfigB, ControlSession, StatusEchoA
from firmware_protocol.definition import Mode
from firmware_protocol.serial import encode_serial_multiplexed
from streamer.mission import load_mission
from streamer.tablebuild import build_table
from tests.emulator_support import pty_pair, reaper  # noqa: F401 (fixtures)
from tests.emulator_support import (MOVING_END, EmulatorRun, read_trace, start_streamer, summary_counts,
                                    wait_streaming)
from tests.helpers import cli_env
from tests.test_emulator import needs_cc, needs_socat, read_messages


@pytest.fixture(scope="module")
def long_table(tmp_path_factory) -> Path:
    """The moving-end mission stretched to 2 m: about 6.5 s at 1 kHz."""
    path = tmp_path_factory.mktemp("emu-restart") / "long.npz"
    mission = path.parent / "long.toml"
    mission.write_text(MOVING_END.replace("x = 0.6", "x = 2.0"))
    table, _ = build_table(load_mission(mission), rate_hz=1000.0)
    table.save(path)
    return path


def boot_id(run: EmulatorRun) -> int:
    found = re.search(r"boot id 0x([0-9a-f]{4})", run.banner)
    assert found, run.banner
    return int(found.group(1), 16)


def restart_mid_table(tmp_path: Path, reaper, pty_pair, source: Path, emulate: list[str],
                      stream: list[str]) -> tuple[EmulatorRun, tuple[int, int], float]:
    """Stream ``source``; kill -9 the emulator 1 s into it and start another on the same pty path;
    returns, once the streamer ended, the second emulator (still running), both boot ids and how
    long the streamer went on after the second emulator started."""
    (tmp_path / "first").mkdir()
    (tmp_path / "second").mkdir()
    first = EmulatorRun(reaper, tmp_path / "first", ["--serial", pty_pair[0], *emulate])
    streamer = start_streamer(reaper, source, ["--serial", pty_pair[1], *stream])
    wait_streaming(streamer)
    time.sleep(1.0)
    os.kill(first.proc.pid, signal.SIGKILL)
    first.proc.communicate(timeout=60)
    second = EmulatorRun(reaper, tmp_path / "second", ["--serial", pty_pair[0], *emulate])
    started = time.monotonic()
    streamer.communicate(timeout=120)
    return second, (boot_id(first), boot_id(second)), time.monotonic() - started


def short_stream(reaper, source: Path, link: list[str], seconds: float) -> None:
    """A new stream that the operator ends (SIGINT: the safe stop) after ``seconds``."""
    streamer = start_streamer(reaper, source, link)
    wait_streaming(streamer)
    time.sleep(seconds)
    streamer.send_signal(signal.SIGINT)
    streamer.communicate(timeout=120)


@needs_cc
@needs_socat
def test_a_restarted_live_emulator_never_arms_from_the_old_stream(tmp_path, long_table, pty_pair, reaper):
    second, boots, after_s = restart_mid_table(tmp_path, reaper, pty_pair, long_table, [], ["--no-handshake"])
    # the control: the same emulator arms on a stream that begins after its boot
    short_stream(reaper, long_table, ["--serial", pty_pair[1], "--no-handshake"], 0.5)
    time.sleep(0.1)
    code, summary, trace = second.stop()
    assert code == 128 + 15, summary
    armed = [k for k, s in enumerate(trace.state) if s == "ARMED"]
    assert armed, "the new stream did not arm"
    # every ARMED tick is the new stream's (seq from 0, 0.5 s of rows); the old one was 1 s in
    assert trace.seq[armed[0]] < 8 and trace.seq[armed].max() < 1000
    assert boots[0] != boots[1]  # a new boot id (from the kernel's RNG: equal once in 65536 starts)
    if after_s > 0.5:  # the old stream went on long enough to reach the new emulator: refused
        assert summary_counts(summary)["ignored"] > 100, summary


@needs_cc
@needs_socat
def test_a_restarted_buffered_emulator_never_arms_from_the_old_stream(tmp_path, long_table, pty_pair,
                                                                      reaper):
    second, boots, after_s = restart_mid_table(tmp_path, reaper, pty_pair, long_table, ["--mode", "buffered"], [])
    code, summary, trace = second.stop()
    counts = summary_counts(summary)
    assert code == 128 + 15, summary
    assert "ARMED" not in trace.state and not trace.w.any()
    assert boots[0] != boots[1]
    if after_s > 0.5:  # the queued rows reached it: refused (no session, and it boots live)
        assert counts["rejected_rows"] > 100 and counts["applied"] == 0, counts


# --------------------------------------------------------------------------- --clock-ppm


def run_idle(tmp_path: Path, port: str, ppm: float, ticks: int = 2000) -> np.ndarray:
    """The tick times (ns since the first) of an emulator on ``port`` running ``ticks`` ticks."""
    log = tmp_path / f"idle{ppm:+g}.csv"
    proc = subprocess.run([sys.executable, "-m", "firmware_protocol", "emulate", "--serial", port,
                           "--wheels", "3", "--duration", str(ticks / 1000), "--log", str(log),
                           "--clock-ppm", str(ppm)], env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"clock {ppm:+.3f} ppm" in proc.stderr
    return read_trace(log, 3).t_ns


@pytest.fixture()
def pty_fds():
    """A pty (master, slave) in raw mode; the emulator opens the slave by its name."""
    master, slave = os.openpty()
    tty.setraw(master)
    yield master, slave
    os.close(slave)
    os.close(master)


@needs_cc
def test_clock_ppm_detunes_the_tick_and_the_nominal_rate_is_reported(tmp_path, pty_fds, reaper):
    # a clock 2 % slow: tick k never runs before k x 1.02 ms (a timer fires late, never early)
    port = os.ttyname(pty_fds[1])
    slow = run_idle(tmp_path, port, 20000)
    k = np.arange(slow.size)
    assert slow.size == 2000 and (slow >= k * 1_020_000 - 1).all()
    # a clock 2 % fast runs ticks before their nominal time, which a nominal clock never does
    fast = run_idle(tmp_path, port, -20000)
    assert fast.size == 2000 and (fast >= k * 980_000 - 1).all() and (fast < k * 1_000_000).any()
    # and it still says 1 kHz: the host has to measure the error, not read it
    run = EmulatorRun(reaper, tmp_path, ["--serial", port, "--clock-ppm", "-20000"])
    os.write(pty_fds[0], encode_serial_multiplexed(0, ControlSession(5, 77))
             + encode_serial_multiplexed(0, ControlConfigA(5, 3, Mode.LIVE, 1_000_000))
             + encode_serial_multiplexed(0, ControlConfigB(5, 40, 0.01)))
    answer = read_messages(pty_fds[0], lambda m: any(isinstance(x, StatusEchoA) for x in m))
    assert [m.rate_mhz for m in answer if isinstance(m, StatusEchoA)] == [1_000_000]
    run.stop()


def test_clock_ppm_out_of_range_is_bad_input(pty_fds):
    proc = subprocess.run([sys.executable, "-m", "firmware_protocol", "emulate", "--serial", os.ttyname(pty_fds[1]),
                           "--wheels", "3", "--clock-ppm", "200000"], env=cli_env(), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "--clock-ppm 200000" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
