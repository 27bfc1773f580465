"""``omnistream stream``: bad input is exit 2 with one line, runtime failures exit 1,
a dry run of a mission or a table reports the simulated base, --log writes a
candump file of every frame sent."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import can
import pytest

from streamer.mission import load_mission
from streamer.tablebuild import build_table
from tests.helpers import EXAMPLES, assert_bad_input, run_cli
from tests.test_stream_pty import write_mission


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("tables") / "short.npz"
    mission = write_mission(path.parent, 0.3, 0.4)
    table, _ = build_table(load_mission(mission), rate_hz=1000.0)
    table.save(path)
    return path


# These check the live wire and report; buffered playback (the dry run's default) has its own
# tests (test_buffered_dryrun.py), where a host stall past the lead is an underrun by design.
LIVE = ("--mode", "live")


def test_dry_run_of_a_table_reports_the_simulated_base(table_path):
    proc = run_cli("stream", table_path, "--dry-run", "--quiet", *LIVE)
    assert proc.returncode == 0, proc.stderr
    assert "CRC 0" in proc.stdout and "reason end of table" in proc.stdout
    assert float(re.search(r"pose error\s+([0-9.]+) mm", proc.stdout).group(1)) < 1.0


def test_dry_run_of_a_mission_plans_at_the_rate_asked(tmp_path):
    mission = write_mission(tmp_path, 0.3, 0.4)
    proc = run_cli("stream", mission, "--dry-run", "--quiet", "--rate", "500", *LIVE)
    assert proc.returncode == 0, proc.stderr
    assert "at 500 Hz" in proc.stdout


def test_log_records_every_frame_sent_in_candump_format(table_path, tmp_path):
    log = tmp_path / "sent.log"
    proc = run_cli("stream", table_path, "--dry-run", "--quiet", "--log", log, *LIVE)
    assert proc.returncode == 0, proc.stderr
    frames = int(re.search(r"frames sent\s+(\d+)", proc.stdout).group(1))
    logged = list(can.LogReader(str(log)))
    assert len(logged) == frames
    assert logged[-1].arbitration_id == 0x103 and logged[-1].data[0] == 0  # STOP, end of table


@pytest.mark.parametrize("args, needles", [
    (["--rate", "500"], ["--rate", "1000 Hz", "re-plan"]),
    (["--dry-run", "--serial", "loop://"], ["--serial", "--dry-run"]),
    (["--serial", "loop://", "--interface", "virtual"], ["--interface --serial", "not both"]),
    (["--serial", "loop://", "--log", "x.log"], ["--log", "spy://"]),
    (["--dry-run", "--log", "x.txt2"], ["x.txt2", "--log", ".blf"]),
    (["--dry-run", "--interface", "socketcan"], ["--interface", "--channel", "vcan0"]),
    (["--dry-run", "--channel", "vcan0"], ["--channel", "--interface"]),
    (["--dry-run", "--interface", "pcan", "--channel", "PCAN_USBBUS1"], ["--interface", "'pcan'",
                                                                        "socketcan"]),
    (["--dry-run", "--bitrate", "500000"], ["--bitrate", "--dry-run", "vcan0"]),
    (["--protocol", "nonsense"], ["--protocol", "nonsense", "native", "odrive"]),
    (["--protocol", "odrive", "--dry-run"], ["--protocol", "simulated base", "native"]),
    (["--interface", "nonsense"], ["--interface", "socketcan"]),
    (["--dry-run", "--max-skipped", "-1"], ["--max-skipped"]),
    (["--dry-run", "--spin-us", "-5"], ["--spin-us"]),
    (["--dry-run", "--send-timeout-ms", "0"], ["--send-timeout-ms"]),
    (["--serial", "loop://", "--baud", "0"], ["--baud", "> 0"]),
])
def test_bad_options_are_exit_2_with_one_line(table_path, tmp_path, args, needles):
    proc = run_cli("stream", table_path, *args, cwd=tmp_path)
    assert_bad_input(proc, *needles)
    assert list(tmp_path.iterdir()) == []  # no log or other file left behind


def test_bad_source_is_exit_2(tmp_path):
    bad = tmp_path / "table.csv"
    bad.write_text("t\n0\n")
    assert_bad_input(run_cli("stream", bad, "--dry-run"), "table.csv", ".npz")
    assert_bad_input(run_cli("stream", tmp_path / "missing.npz", "--dry-run"), "missing.npz")


def test_unopenable_port_is_exit_1_with_one_line(table_path):
    proc = run_cli("stream", table_path, "--serial", "/dev/omnistream-no-such-port")
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open" in lines[0]
    assert "/dev/omnistream-no-such-port" in lines[0]


def test_unopenable_can_bus_is_exit_1(table_path):
    proc = run_cli("stream", table_path, "--interface", "socketcan", "--channel", "omni-none0")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "cannot open" in proc.stderr


def test_missing_vcan0_is_exit_1_with_one_line_naming_it_and_the_fix(table_path):
    proc = run_cli("stream", table_path, "--interface", "socketcan", "--channel", "vcan7")
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "vcan7" in lines[0] and "sudo tools/setup-vcan vcan7" in lines[0]


def test_example_missions_stream_in_a_dry_run():
    proc = run_cli("stream", EXAMPLES / "table2.toml", "--dry-run", "--quiet", *LIVE)
    assert proc.returncode == 0, proc.stderr
    assert "reason end of table" in proc.stdout and "CRC 0" in proc.stdout


# What this machine grants a fresh process, asked with the system calls themselves (not the
# project's code): the CLI's answers must agree with it.
_GRANTS_PROBE = """
import ctypes, os
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50)); fifo = 1
except OSError:
    fifo = 0
mlock = int(ctypes.CDLL(None, use_errno=True).mlockall(3) == 0)
print(fifo, mlock)
"""


def test_realtime_says_what_the_system_granted(table_path):
    probe = subprocess.run([sys.executable, "-c", _GRANTS_PROBE], capture_output=True, text=True,
                           check=True)
    fifo, mlock = (bool(int(v)) for v in probe.stdout.split())
    proc = run_cli("stream", table_path, "--dry-run", "--quiet", "--realtime")
    assert proc.returncode == 0, proc.stderr
    lines = {what: next(x for x in proc.stderr.splitlines() if what in x)
             for what in ("SCHED_FIFO priority 50", "mlockall", "CPU affinity")}
    for what, granted in (("SCHED_FIFO priority 50", fifo), ("mlockall", mlock)):
        expected = f"realtime: {what}: yes" if granted else f"realtime: {what}: no ("
        assert lines[what].startswith(expected), (lines[what], granted)
    # pinned to the last CPU this process may run on
    assert lines["CPU affinity"] == f"realtime: CPU affinity {max(os.sched_getaffinity(0))}: yes"


def test_a_plan_beyond_the_wheel_limits_is_refused_before_anything_is_sent(tmp_path):
    mission = write_mission(tmp_path, 0.4, 0.4)
    text = mission.read_text().replace("max_wheel_speed = 60.0", "max_wheel_speed = 2.0")
    mission.write_text(text)
    proc = run_cli("stream", mission, "--serial", "loop://")
    assert_bad_input(proc, "mission.toml", "robot.max_wheel_speed", "exceeds", "scale_time = true")
