"""``omnistream stream`` on real SocketCAN (vcan0), received by a second socketcan bus and
decoded with ``firmware_protocol.CanLatch`` only: every row sent arrives once, in
order, with a valid CRC-8, then the ramp and the STOP frames.  A transmit queue
that refuses frames (ENOBUFS) or an interface that goes down (ENETDOWN) mid-table
is exit 1 with one clear line, never a hang.  Runs where tests/conftest.py finds
vcan0 (host or the VM of tools/vcan-vm)."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time

import can
import pytest

pytest.importorskip("tests.vcan_support")

import firmware_protocol as fp  # noqa: E402
from streamer.mission import load_mission  # noqa: E402
from streamer.tablebuild import build_table  # noqa: E402
from tests.helpers import cli_env  # noqa: E402
from tests.test_stream_pty import write_mission  # noqa: E402
from tests.vcan_support import full_tx_queue, interface_down  # noqa: E402

pytestmark = pytest.mark.vcan
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="changes interfaces: needs root")


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("vcan") / "short.npz"
    table, _ = build_table(load_mission(write_mission(path.parent, 0.4, 0.4)), rate_hz=1000.0)
    table.save(path)
    return path


def stream(table_path, channel: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "streamer", "stream", str(table_path), "--interface", "socketcan",
         "--channel", channel, "--quiet", "--max-skipped", "none"],  # host stalls: not tested here
        env=cli_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)


def big_buffer_receiver(channel: str) -> can.BusABC:
    """A socketcan receiver whose kernel buffer holds the whole stream (read after it ends).

    candump, or any reader that falls behind on a slow VM, would see the kernel drop
    frames at the default receive buffer (about 200 frames), which says nothing
    about the streamer.
    """
    bus = can.Bus(interface="socketcan", channel=channel)
    option = getattr(socket, "SO_RCVBUFFORCE", 33) if os.geteuid() == 0 else socket.SO_RCVBUF
    bus.socket.setsockopt(socket.SOL_SOCKET, option, 64 * 1024 * 1024)
    return bus


def test_every_row_sent_arrives_in_order_then_ramp_then_stop(vcan_channel, table_path):
    with big_buffer_receiver(vcan_channel) as rx:
        proc = stream(table_path, vcan_channel)
        out, err = proc.communicate(timeout=300)
        frames = []
        while (msg := rx.recv(timeout=1.0)) is not None:
            frames.append(msg)
    assert proc.returncode == 0, err
    assert len(frames) == int(re.search(r"frames sent\s+(\d+)", out).group(1))
    latch = fp.CanLatch(3)
    applied = [a for f in frames if (a := latch.feed(f.arbitration_id, f.data)) is not None]
    assert latch.errors.crc == latch.errors.rejected == 0
    table = [a for a in applied if not a.flags & fp.Flag.STOP]
    match = re.search(r"rows sent\s+(\d+) / (\d+) at .*\((\d+) skipped", out)
    sent, rows, skipped = map(int, match.groups())
    assert [a.seq for a in table] == sorted({a.seq for a in table})
    assert len(table) == sent == rows - skipped and table[-1].flags & fp.Flag.LAST
    assert applied[-1].flags & fp.Flag.STOP and applied[-1].wheel_lsb == (0, 0, 0)
    assert latch.stop_count == 3 and latch.stop_reason == fp.StopReason.END_OF_TABLE


@needs_root
def test_full_transmit_queue_is_exit_1_not_a_hang(vcan_channel, table_path):
    with full_tx_queue(vcan_channel):
        proc = stream(table_path, vcan_channel)
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "send failed" in lines[0] and "Traceback" not in err


@needs_root
def test_interface_down_mid_table_is_exit_1(vcan_channel, tmp_path):
    table, _ = build_table(load_mission(write_mission(tmp_path, 2.4, 0.8)), rate_hz=1000.0)
    path = tmp_path / "long.npz"
    table.save(path)
    proc = stream(path, vcan_channel)
    assert proc.stdout.readline().startswith("streaming")
    time.sleep(1.0)
    with interface_down(vcan_channel):
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "send failed" in lines[0] and "Traceback" not in err
