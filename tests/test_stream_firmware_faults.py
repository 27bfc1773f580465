"""The host follows what the firmware confirms, against the C emulator on real ptys, each in its own
process: a firmware restarted mid-table (kill -9, then a new boot on the same path) is exit 1 naming
the restart, and the new boot never arms; a firmware killed and gone silent is exit 1 naming the
silence, soon after (the delay is measured from outside and printed, bounded only generously);
a firmware clock 2 % fast or slow is measured (the report's ppm within 10 % of the injected error)
and every row is applied exactly once, in order; a second streamer on the same port is refused
and the first completes.  Set OMNISTREAM_SLOW=1 for the 30 s tables of the clock test."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import emulator
from streamer.errors import TransportError
from streamer.mission import load_mission
from streamer.tablebuild import build_table
from streamer.transport.serial_port import SerialTransport
from tests.emulator_support import pty_links, pty_pair, reaper  # noqa: F401 (fixtures)
from tests.emulator_support import (ACCEL_STEP_LSB, MOVING_END, START_TIMEOUT_S, EmulatorRun, Reaper,
                                    Trace, start_streamer, summary_counts, wait_streaming)

pytestmark = pytest.mark.usefixtures("cc_tool")
SLOW = os.environ.get("OMNISTREAM_SLOW") == "1"


def table_of(tmp: Path, end_x_m: float) -> tuple[Path, np.ndarray]:
    mission = tmp / f"to{end_x_m:g}.toml"
    mission.write_text(MOVING_END.replace("x = 0.6", f"x = {end_x_m}"))
    table, _ = build_table(load_mission(mission), rate_hz=1000.0)
    path = tmp / f"to{end_x_m:g}.npz"
    table.save(path)
    return path, table.payload_lsb()


@pytest.fixture(scope="module")
def long_table(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """About 6.5 s at 1 kHz."""
    return table_of(tmp_path_factory.mktemp("fwfaults"), 2.0)


class BootedEmulator(EmulatorRun):
    """The emulator's binary started directly (no Python start-up first): it boots in
    milliseconds, as an MCU that resets does."""

    def __init__(self, reaper: Reaper, tmp_path: Path, port: str, mode: str = "buffered") -> None:
        self.log = tmp_path / "emulator.csv"
        self.wheels = 3
        cfg = emulator.EmulatorConfig(link="serial", path=port, wheels=3, accel_step_lsb=ACCEL_STEP_LSB,
                                      mode=mode, log_path=str(self.log))
        self.proc = reaper.add(subprocess.Popen(cfg.argv(emulator.build()), stdout=subprocess.PIPE,
                                                stderr=subprocess.PIPE, text=True))
        self.banner = self._read_banner()


def armed_seqs(trace: Trace) -> np.ndarray:
    return np.array([trace.seq[k] for k, s in enumerate(trace.state) if s == "ARMED"], dtype=int)


def played_once_in_order(trace: Trace, n: int) -> None:
    """Every row of the table applied exactly once, in order, on consecutive firmware ticks."""
    seqs = armed_seqs(trace)
    first = int(np.flatnonzero(seqs == 0)[0])
    assert seqs[first:first + n].tolist() == list(range(n))
    assert set(seqs[first + n:].tolist()) <= {n - 1}  # after LAST: held until the STOP
    assert (seqs[:first] == 0).all()


def test_a_restart_mid_table_is_exit_1_naming_it_and_the_new_boot_never_arms(
        tmp_path, long_table, pty_pair, reaper):
    (tmp_path / "first").mkdir()
    (tmp_path / "second").mkdir()
    first = BootedEmulator(reaper, tmp_path / "first", pty_pair[0])
    streamer = start_streamer(reaper, long_table[0], ["--serial", pty_pair[1]], "--mode", "buffered",
                              "--realtime")
    wait_streaming(streamer)
    time.sleep(1.5)
    assert streamer.poll() is None, streamer.communicate()
    os.kill(first.proc.pid, signal.SIGKILL)
    first.proc.communicate(timeout=60)
    second = BootedEmulator(reaper, tmp_path / "second", pty_pair[0])
    out, err = streamer.communicate(timeout=120)
    print(out, err)
    time.sleep(0.1)
    code, summary, trace = second.stop()
    assert streamer.returncode == 1, err
    line = next(x for x in err.splitlines() if x.startswith("omnistream: error:"))
    assert "the firmware restarted mid-stream (boot id" in line, line
    reached, rows, played = map(int, re.search(r"the table reached row (\d+) of (\d+), (\d+) played "
                                               r"by its last report", line).groups())
    assert rows == len(long_table[1]) and 0 < played <= reached < rows
    assert "verdict        failed (exit 1): the firmware restarted mid-stream" in out
    # the restarted firmware: no ARMED tick, nothing moved
    assert code == 128 + 15 and "ARMED" not in trace.state and not trace.w.any(), summary


def test_a_firmware_killed_mid_stream_is_silence_exit_1_soon_after(tmp_path, long_table, pty_pair, reaper):
    run = BootedEmulator(reaper, tmp_path, pty_pair[0])
    # 100 ms, not the default 50: an emulator on this shared machine is not always scheduled
    streamer = start_streamer(reaper, long_table[0], ["--serial", pty_pair[1]], "--mode", "buffered",
                              "--silence-ms", "100")
    wait_streaming(streamer)
    time.sleep(1.5)
    assert streamer.poll() is None, streamer.communicate()  # still streaming when the firmware dies
    os.kill(run.proc.pid, signal.SIGKILL)
    killed = time.monotonic()
    out, err = streamer.communicate(timeout=120)
    delay_ms = (time.monotonic() - killed) * 1000.0
    print(f"kill -9 to the streamer's exit: {delay_ms:.0f} ms\n", out, err)
    assert streamer.returncode == 1, err
    line = next(x for x in err.splitlines() if x.startswith("omnistream: error:"))
    assert "the firmware went silent: no STATUS for" in line and "safe stop sent" in line, line
    assert re.search(r"the table reached row \d+ of \d+, \d+ played by its last report", line), line
    assert "verdict        failed (exit 1): the firmware went silent" in out
    assert delay_ms < 2500  # generous (a shared machine); without the watch it took the pty's 3 s to fill


@pytest.mark.parametrize("ppm", [-20000, 20000])
def test_a_firmware_clock_2_percent_off_is_measured_and_every_row_plays_once(
        tmp_path_factory, pty_links, reaper, ppm):
    tmp = tmp_path_factory.mktemp(f"clock{ppm}")
    source, payload = table_of(tmp, 10.3) if SLOW else table_of(tmp, 2.0)
    run = EmulatorRun(reaper, tmp, pty_links[0], 3, "--mode", "buffered", "--clock-ppm", str(ppm))
    streamer = start_streamer(reaper, source, pty_links[1], "--mode", "buffered", "--lead-ms", "100",
                              "--realtime")
    out, err = streamer.communicate(timeout=600)
    time.sleep(0.1)
    code, summary, trace = run.stop()
    print(f"--clock-ppm {ppm}, {len(payload)} rows\n", out, err, summary)
    assert streamer.returncode == 0, err
    assert "verdict        ok: the firmware confirmed every row applied" in out
    measured = float(re.search(r"^clock .*: ([+-]\d+) ppm", out, re.M).group(1))
    assert abs(measured - ppm) <= 0.1 * abs(ppm), (measured, ppm)
    counts = summary_counts(summary)
    assert counts["applied"] == len(payload) and counts["underruns"] == 0 and counts["holes"] == 0
    played_once_in_order(trace, len(payload))


def test_a_second_streamer_on_the_port_is_refused_and_the_first_completes(tmp_path, long_table, pty_links,
                                                                          reaper):
    source, payload = long_table
    run = EmulatorRun(reaper, tmp_path, pty_links[0], 3, "--mode", "buffered")
    first = start_streamer(reaper, source, pty_links[1], "--mode", "buffered", "--lead-ms", "250",
                           "--realtime")
    wait_streaming(first)
    time.sleep(0.5)  # the first has the port (its line comes before it opens it)
    second = start_streamer(reaper, source, pty_links[1], "--mode", "buffered")
    out2, err2 = second.communicate(timeout=START_TIMEOUT_S)
    out, err = first.communicate(timeout=600)
    time.sleep(0.1)
    code, summary, trace = run.stop()
    print(out2, err2, out, err, summary)
    assert first.returncode == 0, err  # (had it ended early, the port would be free again)
    assert second.returncode == 1 and out2 == "", (out2, err2)
    assert "is in use by another program (another streamer?): one host per link" in err2
    assert len(err2.strip().splitlines()) == 1 and "Traceback" not in err2
    assert "verdict        ok" in out, out
    assert summary_counts(summary)["config_errors"] == 0
    played_once_in_order(trace, len(payload))


def test_the_port_lock_comes_before_any_byte(tmp_path):
    """The second open is refused and nothing reached the other end (a pty's master)."""
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        one = SerialTransport(port).open()
        try:
            with pytest.raises(TransportError, match="in use by another program"):
                SerialTransport(port).open()
            os.set_blocking(master, False)
            with pytest.raises(BlockingIOError):
                os.read(master, 64)
            one.send_tick([b"\x00abc"])
            time.sleep(0.05)
            assert os.read(master, 64) == b"\x00abc"  # the check above could see a byte
        finally:
            one.close()
    finally:
        os.close(slave)
        os.close(master)


def test_without_the_handshake_the_stream_is_unconfirmed_and_the_verdict_says_so(tmp_path, long_table,
                                                                                  pty_links, reaper):
    """``--no-handshake`` (a firmware of protocol 1, driven deliberately): nothing it applied is
    confirmed, so the verdict is never ``ok``, whatever the rows did."""
    run = EmulatorRun(reaper, tmp_path, pty_links[0], 3)
    streamer = start_streamer(reaper, long_table[0], pty_links[1], "--no-handshake", "--realtime")
    out, err = streamer.communicate(timeout=600)
    time.sleep(0.1)
    run.stop()
    print(out, err)
    assert streamer.returncode in (0, 1), err  # 1: a host stall past the watchdog tripped it
    line = next(x for x in out.splitlines() if x.startswith("verdict"))
    if streamer.returncode == 0:
        assert line.startswith("verdict        degraded") and "unconfirmed: no handshake" in line, line
    else:
        assert line.startswith("verdict        failed (exit 1)") and "watchdog tripped" in err, (line, err)
