"""Serial for real: ``omnistream stream --serial /dev/pts/N`` at 1 kHz in its own
process, decoded in another process (tests/serial_reader.py) with the Python
codec only.  Every row the streamer says it sent arrives once, in order, with a
valid CRC; SIGINT/SIGTERM/SIGHUP/SIGQUIT 2 s in produce the ramp (every step within
the acceleration limit, seq without a gap) then STOP frames and exit 128 + n; a
reader that goes away makes the streamer exit 1 with one clear line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import Flag, StopReason
from streamer.mission import load_mission
from streamer.tablebuild import build_table
from tests.helpers import REPO, cli_env
from tests.hoststream import short_mission as write_mission  # noqa: F401 (test_stream_cli, test_vcan_stream)

ACCEL_LSB_PER_TICK = 400.0 / 1000.0 / 0.01  # max_wheel_accel / rate / scale


# The reader is a process on a shared machine: it can stall for longer than the pty buffer
# (about 240 rows) lasts, and a stalled reader is not what these tests are about.  A closed
# reader fails the write at once (EIO), whatever this timeout.
READER_STALL_MS = 5000


class PtyRun:
    """A pty pair, the reader process on the master side, the streamer on the slave side."""

    def __init__(self, tmp_path: Path, close_after: int | None = None) -> None:
        self.master, slave = os.openpty()
        self.slave_path = os.ttyname(slave)
        self.report_path = tmp_path / "reader.json"
        args = [sys.executable, str(REPO / "tests" / "serial_reader.py"), str(self.master),
                str(self.report_path)]
        if close_after is not None:
            args += ["--close-after", str(close_after)]
        self.reader = subprocess.Popen(args, pass_fds=(self.master,))
        os.close(self.master)  # the reader owns the master side now
        self._slave = slave

    def start_streamer(self, source: Path, *extra: str,
                       policy: tuple[str, ...] = ("--max-skipped", "none")) -> subprocess.Popen:
        """The streamer on the slave side.  ``policy``: the host stalls of this machine (10-80
        ms) are not what most of these tests are about, so the miss policy is off unless the
        test gives one (``()`` = the default, one watchdog period)."""
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamer", "stream", str(source), "--serial", self.slave_path,
             "--quiet", "--send-timeout-ms", str(READER_STALL_MS), "--no-handshake", *policy,
             *extra], env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        return proc

    def finish(self, proc: subprocess.Popen) -> tuple[int, str, str, dict]:
        out, err = proc.communicate(timeout=120)
        os.close(self._slave)  # last slave fd: the reader sees EIO and writes its report
        self.reader.wait(timeout=60)
        return proc.returncode, out, err, json.loads(self.report_path.read_text())


def reported(stdout: str, key: str) -> str:
    return next(line for line in stdout.splitlines() if line.startswith(key))


def test_every_row_sent_arrives_once_in_order_with_valid_crc(tmp_path):
    run = PtyRun(tmp_path)
    mission = write_mission(tmp_path, 0.4, 0.4)
    proc = run.start_streamer(mission)
    code, out, err, report = run.finish(proc)
    assert code == 0, err
    payload = build_table(load_mission(mission), rate_hz=1000.0)[0].payload_lsb()
    assert report["errors"] == {k: 0 for k in report["errors"]}
    setpoints = report["setpoints"]
    table = [s for s in setpoints if s[1] & Flag.ENABLE and not s[1] & Flag.STOP]
    seqs = [s[0] for s in table]
    rows_line = reported(out, "rows sent")  # "rows sent      N / M at 1000 Hz (K skipped, ..."
    sent, rows = int(rows_line.split()[2]), int(rows_line.split()[4])
    skipped = int(rows_line.split("(")[1].split()[0])
    assert len(seqs) == sent == rows - skipped
    assert seqs == sorted(set(seqs)) and seqs[0] == 0 and seqs[-1] == rows - 1
    assert table[-1][1] & Flag.LAST
    assert all(wheels == payload[seq].tolist() for seq, _, wheels in table)  # the row's own values
    # the end: the ramp (STOP-flagged ticks, seq continuing), then STOP frames, reason end of table
    ramp = setpoints[len(table):]
    assert ramp and all(s[1] & Flag.STOP for s in ramp) and ramp[-1][2] == [0, 0, 0]
    assert [s[0] for s in ramp] == list(range(rows, rows + len(ramp)))
    assert ending_stops(report) == [StopReason.END_OF_TABLE] * 3


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143),
                                       (signal.SIGHUP, 129), (signal.SIGQUIT, 131)])
def test_signal_mid_table_gives_the_ramp_then_stop_frames(tmp_path, sig, code):
    run = PtyRun(tmp_path)
    proc = run.start_streamer(write_mission(tmp_path, 2.4, 0.8))  # about 6 s of table
    assert proc.stdout.readline().startswith("streaming")  # frames are precomputed: it is playing
    time.sleep(2.0)
    proc.send_signal(sig)
    rc, out, err, report = run.finish(proc)
    assert rc == code, (out, err)
    assert "Traceback" not in err
    assert f"interrupted by {sig.name}" in err and "safe stop sent" in err
    setpoints = report["setpoints"]
    first_ramp = next(i for i, s in enumerate(setpoints) if s[1] & Flag.STOP)
    table, ramp = setpoints[:first_ramp], setpoints[first_ramp:]
    assert not table[-1][1] & Flag.LAST  # stopped mid-table
    start = np.array(table[-1][2], dtype=float)
    assert np.abs(start).max() > 10 * ACCEL_LSB_PER_TICK  # wheels were moving: a real ramp
    wheels = np.array([start] + [s[2] for s in ramp], dtype=float)
    seqs = np.array([table[-1][0]] + [s[0] for s in ramp])
    assert np.all(np.diff(seqs) == 1)  # the ramp never skips a tick, however late the host
    # each wheel changes by at most max_wheel_accel / rate per tick (+ 1 LSB of rounding)
    assert np.all(np.abs(np.diff(wheels, axis=0)) <= ACCEL_LSB_PER_TICK + 1.0)
    assert np.all(wheels[-1] == 0)
    assert ending_stops(report) == [StopReason.OPERATOR_ABORT] * 3


def test_reader_gone_mid_stream_is_exit_1_with_one_clear_line(tmp_path):
    run = PtyRun(tmp_path, close_after=300)
    proc = run.start_streamer(write_mission(tmp_path, 2.4, 0.8))
    rc, out, err, report = run.finish(proc)
    assert len(report["setpoints"]) >= 300
    assert rc == 1, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and run.slave_path in lines[0] and "send failed" in lines[0]
    assert "STOP could not be sent" in lines[0]


def test_a_host_stall_past_the_watchdog_ends_the_stream_safely_with_exit_1(tmp_path):
    """The streamer stopped (SIGSTOP) for 100 ms, five times the firmware's watchdog: the
    default miss policy (one watchdog period of rows) ends the stream with the ramp and the
    STOP frames, exit 1 and one line saying why and what would help."""
    run = PtyRun(tmp_path)
    proc = run.start_streamer(write_mission(tmp_path, 2.4, 0.8), policy=())
    assert proc.stdout.readline().startswith("streaming")
    time.sleep(1.0)
    proc.send_signal(signal.SIGSTOP)
    time.sleep(0.1)
    proc.send_signal(signal.SIGCONT)
    rc, out, err, report = run.finish(proc)
    assert rc == 1, (out, err)
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    for needle in ("deadline policy", "rows in a row were skipped", "--max-skipped 19",
                   "--realtime", "--max-skipped none", "safe stop sent"):
        assert needle in line, line
    setpoints = report["setpoints"]
    first_ramp = next(i for i, s in enumerate(setpoints) if s[1] & Flag.STOP)
    table, ramp = setpoints[:first_ramp], setpoints[first_ramp:]
    assert not table[-1][1] & Flag.LAST and ramp[-1][2] == [0, 0, 0]
    assert [s[0] for s in ramp] == list(range(table[-1][0] + 1, table[-1][0] + 1 + len(ramp)))
    assert ending_stops(report) == [StopReason.FAULT] * 3


def ending_stops(report: dict) -> list[int]:
    """The reasons of the STOP frames after the table: without the handshake a native stream
    begins with three STOP frames (reason end of table, seq 0..2), the session edge a firmware
    of protocol 1 arms after (PROTOCOL.md 5.2), then row 0."""
    stops = report["stops"]
    assert stops[:3] == [[seq, int(StopReason.END_OF_TABLE)] for seq in range(3)], stops
    return [r for _, r in stops[3:]]


def test_a_dropped_terminal_then_sighup_still_stops_safely_with_129(tmp_path):
    """What a dropped SSH session does: the terminal the streamer prints to goes away (its
    master side closes: writes fail with EIO), then SIGHUP.  The wheels still get the ramp and
    the STOP frames, and the exit code is still 129."""
    run = PtyRun(tmp_path)
    term_master, term_slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "streamer", "stream", str(write_mission(tmp_path, 2.4, 0.8)),
         "--serial", run.slave_path, "--send-timeout-ms", str(READER_STALL_MS),
         "--max-skipped", "none", "--no-handshake"], env=cli_env(), stdout=term_slave,
        stderr=term_slave)
    os.close(term_slave)
    seen = b""
    while b"streaming" not in seen:
        seen += os.read(term_master, 4096)
    time.sleep(1.0)
    os.close(term_master)  # the terminal is gone
    proc.send_signal(signal.SIGHUP)
    proc.wait(timeout=120)
    os.close(run._slave)
    run.reader.wait(timeout=60)
    report = json.loads(run.report_path.read_text())
    assert proc.returncode == 129
    setpoints = report["setpoints"]
    first_ramp = next(i for i, s in enumerate(setpoints) if s[1] & Flag.STOP)
    assert not setpoints[first_ramp - 1][1] & Flag.LAST and setpoints[-1][2] == [0, 0, 0]
    assert ending_stops(report) == [StopReason.OPERATOR_ABORT] * 3
