"""What ``omnistream stream`` checks before the first frame (bit rate, native rate against
the watchdog, ids against the wheels, --max-skipped), and what a dry run reports after an
interrupt (the pose against the plan at the row where it stopped)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
import uuid

import can
import pytest

from streamer import examples
from streamer.errors import InputError
from streamer.mission import StreamConfig, load_mission
from streamer.session import LinkOptions, run_session
from streamer.tablebuild import build_table
from tests.helpers import assert_bad_input, cli_env, run_cli
from tests.tablemaker import circle_table


@pytest.fixture(scope="module")
def table_50hz(tmp_path_factory):
    """A 50 Hz table planned for ODrives (plan refuses 50 Hz for the native protocol)."""
    folder = tmp_path_factory.mktemp("t")
    mission = folder / "odrive.toml"
    mission.write_text(examples.path("table2").read_text() + '\n[stream]\nprotocol = "odrive"\n')
    path = folder / "slow.npz"
    proc = run_cli("plan", mission, "--rate", "50", "-o", path)
    assert proc.returncode == 0, proc.stderr
    return path


def test_a_bitrate_above_classic_can_is_bad_input(tmp_path):
    proc = run_cli("stream", examples.path("table2"), "--interface", "virtual", "--channel",
                   "x", "--bitrate", "5000000", cwd=tmp_path)
    assert_bad_input(proc, "--bitrate", "5000000", "1 Mbit/s")


def test_a_native_rate_the_watchdog_cannot_cover_is_refused_at_stream_time(table_50hz):
    proc = run_cli("stream", table_50hz, "--protocol", "native", "--serial", "loop://")
    assert_bad_input(proc, "slow.npz", "--rate", "50 Hz", "watchdog", "100 Hz")
    assert "streaming" not in proc.stdout


@pytest.mark.parametrize("value", ["-1", "lots"])
def test_a_bad_max_skipped_is_one_line(value):
    assert_bad_input(run_cli("stream", examples.path("table2"), "--dry-run", "--max-skipped",
                             value), "--max-skipped", "none")


def test_ids_shorter_than_the_wheels_are_refused_before_any_frame():
    import dataclasses

    from streamer.protocols.odrive import OdriveConfig
    table = circle_table(rows=50, rate_hz=200.0)
    stream = StreamConfig(rate_hz=200.0, protocol="odrive")
    stream = dataclasses.replace(stream, config=dataclasses.replace(OdriveConfig(),
                                                                    node_ids=(1, 2)))
    channel = uuid.uuid4().hex
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        with pytest.raises(InputError, match="node_ids"):
            run_session(table, stream, LinkOptions(interface="virtual", channel=channel))
        assert rx.recv(timeout=0.2) is None  # not one frame went out
    finally:
        rx.shutdown()


def dry_run_interrupted(after_s: float) -> tuple[int, str, str]:
    proc = subprocess.Popen([sys.executable, "-m", "streamer", "stream",
                             str(examples.path("table3")), "--dry-run", "--quiet"],
                            env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().startswith("streaming")  # all checks passed, frames built
    time.sleep(after_s)
    proc.send_signal(signal.SIGINT)  # the table is 10.7 s long: it stops early
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err


def test_a_signal_before_the_first_row_still_sends_the_stop_frames():
    code, out, err = dry_run_interrupted(0.0)
    assert code == 130 and "Traceback" not in err, err
    assert "interrupted by SIGINT" in err and "safe stop sent" in err
    assert re.search(r"sim stop\s+3 STOP frames, reason operator abort", out), out


def test_after_ctrl_c_a_dry_run_compares_the_pose_where_it_stopped():
    table, _ = build_table(load_mission(examples.path("table3")), rate_hz=1000.0)
    code, out, err = dry_run_interrupted(1.5)
    assert code == 130, err
    row = int(re.search(r"pose error\s+[0-9.]+ mm, [0-9.]+ deg at row (\d+)", out).group(1))
    assert 100 < row < table.rows
    error_mm = float(re.search(r"pose error\s+([0-9.]+) mm", out).group(1))
    assert error_mm < 1.0, out
    # a signal's exit code is not 0: the verdict is failed, whatever the pose
    assert re.search(r"^verdict        failed \(exit 130\): interrupted by SIGINT", out, re.M), out


def eight_wheels_at_2khz(tmp_path) -> "Path":
    """8 wheels at 2 kHz on the dry run's 1 Mbit/s: live fits (73 %), the buffered refill does
    not (2 rows per tick period + STATUS: above 100 %)."""
    from tests.hoststream import short_mission
    path = short_mission(tmp_path, rate_hz=2000.0)
    angles = ", ".join(str(45 * i) for i in range(8))
    path.write_text(path.read_text().replace('kind = "omni3"',
                                             f'kind = "omni"\nwheel_angles = [{angles}]'))
    return path


def test_buffered_asked_on_a_link_too_slow_for_its_refill_is_refused_before_any_frame(tmp_path):
    import firmware_protocol.busload as bl
    assert bl.native_can_load(8, 2000, 1e6).load < 1 < bl.buffered_refill_can_load(8, 2000, 1e6).load
    log = tmp_path / "sent.log"
    proc = run_cli("stream", eight_wheels_at_2khz(tmp_path), "--dry-run", "--quiet", "--mode",
                   "buffered", "--log", log)
    assert_bad_input(proc, "--mode buffered", "bus load", "8 wheels at 2000 Hz", "--mode live",
                     "lower the rate to at most")
    assert proc.stdout == "" and not log.exists()  # nothing announced, nothing sent


def test_no_mode_asked_on_such_a_link_plays_segments(tmp_path):
    """The buffered refill does not fit, the pieces do and the simulated base plays them: the
    host picks segments (a firmware without them gets live: tests/test_segments_stream_pty.py)."""
    proc = run_cli("stream", eight_wheels_at_2khz(tmp_path), "--dry-run", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"^handshake .* mode segments \(supports live, buffered, segments\)",
                     proc.stdout, re.M), proc.stdout
    assert "buffered       lead" not in proc.stdout and re.search(r"^segments +\d+ pieces for 8 wheels",
                                                                 proc.stdout, re.M), proc.stdout
