"""The buffered-playback integration of tests/test_buffered_emulator.py on SocketCAN (vcan0):
``omnistream stream --interface socketcan`` against ``python -m firmware_protocol emulate --can``,
each in its own process.  Runs where tests/conftest.py finds vcan0 (this host, or the VM of
tools/vcan-vm, several times slower: content is asserted, never timing).  In the VM the emulator
cannot keep a 1 kHz clock and the streamer stalls for hundreds of ms, so the table runs at 100 Hz
(the lowest native rate: the watchdog is 2 ticks) with a 1 s lead."""

from __future__ import annotations

import shutil
import time

import pytest

import firmware_protocol as fp

pytest.importorskip("tests.vcan_support")

from tests.hoststream import short_table  # noqa: E402
from tests.test_buffered_emulator import (check_100ms_stop, check_300ms_stop,  # noqa: E402,F401
                                          check_sigint, reaper)

pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")]
RATE_HZ = 100
LEAD_MS = "1000"  # 100 rows at 100 Hz
# the emulator at the table's rate, with the accel step the host computes there (400 rad/s^2 over
# 10 ms at 0.01 rad/s per LSB)
STEP_LSB = 400
EMULATOR = ("--rate", str(RATE_HZ), "--accel-step", str(STEP_LSB))


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bufvcan")
    table = short_table(tmp, length_m=1.6, speed_mps=0.5, rate_hz=RATE_HZ)
    assert table.rows > 3 * PLAYING_ROW
    path = tmp / "short100.npz"
    table.save(path)
    return path, table.payload_lsb()


PLAYING_ROW = 150  # a queued row this far into the table is sent only while the ring plays


def can_links(channel: str) -> tuple[list[str], list[str]]:
    return ["--can", channel], ["--interface", "socketcan", "--channel", channel]


def when_playing(channel: str):
    """Returns once vcan0 carries the SYNC of row PLAYING_ROW (the VM starts slowly: no clock)."""
    def wait(streamer) -> None:
        import can
        sync_id = fp.DEFAULT_BASE_ID + 2
        with can.Bus(interface="socketcan", channel=channel) as bus:
            deadline = time.monotonic() + 600
            while time.monotonic() < deadline:
                if streamer.poll() is not None:
                    return  # it ended before (a live trip in a slow guest): the checks judge it
                msg = bus.recv(1.0)
                if (msg is not None and msg.arbitration_id == sync_id and msg.dlc == 4
                        and int.from_bytes(msg.data[:2], "little") >= PLAYING_ROW):
                    return
        raise AssertionError(f"no SYNC of row {PLAYING_ROW} on {channel}")
    return wait


def vm(channel: str) -> dict:
    """How the VM runs these: wait for the table on the bus; no SCHED_FIFO (one vCPU, which the
    emulator and this test need too)."""
    return {"playing": when_playing(channel), "realtime": False,
            "stream_extra": ("--handshake-ms", "5000")}  # the emulator answers slowly there


def test_vcan_buffered_100ms_stop_changes_nothing_live_shows_the_hole(tmp_path, table, reaper,
                                                                      vcan_channel):
    check_100ms_stop(tmp_path, table, can_links(vcan_channel), reaper, lead_ms=LEAD_MS,
                     emu_args=EMULATOR, step=STEP_LSB, **vm(vcan_channel))


def test_vcan_300ms_stop_past_a_100ms_lead_is_a_clean_underrun(tmp_path, table, reaper,
                                                                vcan_channel):
    check_300ms_stop(tmp_path, table, can_links(vcan_channel), reaper, emu_args=EMULATOR,
                     step=STEP_LSB, **vm(vcan_channel))


def test_vcan_sigint_with_a_full_ring_ramps_out_at_once(tmp_path, table, reaper, vcan_channel):
    check_sigint(tmp_path, table, can_links(vcan_channel), reaper, lead_ms=LEAD_MS,
                 emu_args=EMULATOR, step=STEP_LSB, **vm(vcan_channel))
