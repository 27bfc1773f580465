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

from tests.emulator_support import (EmulatorRun, start_streamer, summary_counts,  # noqa: E402
                                    wait_streaming)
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


def test_a_second_host_on_the_bus_is_answered_busy_and_plays_nothing(tmp_path_factory, reaper,
                                                                     vcan_channel, capsys):
    """Two hosts on one CAN bus: while the first streamer's table plays, a second host's
    handshake is answered BUSY -- it exits 1 naming it -- and the first completes (exit 0, verdict
    ok).  The second host is this test's own process (``omnistream stream`` through its entry
    point: a one-vCPU guest takes a minute to start another Python beside a streamer, and the
    first table would be over by then).  Its table differs from the first's: the emulator's log,
    every armed tick equal to the first table's row of its seq, each row once and in order, shows
    that none of its rows (and no STOP of it) reached the firmware."""
    from streamer.cli import main

    tmp = tmp_path_factory.mktemp("twohosts")
    first_table = short_table(tmp, length_m=6.0, speed_mps=0.5, rate_hz=RATE_HZ)  # ~22 s
    (tmp / "second").mkdir()
    second_table = short_table(tmp / "second", length_m=1.0, speed_mps=0.3, rate_hz=RATE_HZ)
    first_path, second_path = tmp / "first.npz", tmp / "second.npz"
    first_table.save(first_path)
    second_table.save(second_path)
    payload, n = first_table.payload_lsb(), first_table.rows
    emulator, link = can_links(vcan_channel)
    run = EmulatorRun(reaper, tmp, emulator, 3, "--mode", "buffered", *EMULATOR)
    extra = ("--mode", "buffered", "--lead-ms", LEAD_MS, "--handshake-ms", "5000")
    first = start_streamer(reaper, first_path, link, *extra)
    wait_streaming(first)
    when_playing(vcan_channel)(first)  # the first table plays, mid-table
    capsys.readouterr()
    code2 = main(["stream", str(second_path), *link, "--quiet", *extra])
    err2 = capsys.readouterr().err
    still_playing = first.poll() is None
    out1, err1 = first.communicate(timeout=600)
    time.sleep(0.1)
    code, summary, trace = run.stop()
    print(out1, err1, err2, summary, sep="\n")
    assert code2 == 1 and "busy with another session" in err2, err2
    assert still_playing, "the first table ended before the second host's handshake: no test"
    assert len(err2.strip().splitlines()) == 1 and "Traceback" not in err2, err2
    assert first.returncode == 0 and "verdict        ok" in out1, (out1, err1)
    counts = summary_counts(summary)
    assert counts["rejected_rows"] == counts["holes"] == counts["underruns"] == 0, summary
    assert counts["watchdog trips"] == 0 and counts["config_errors"] == 1, summary  # the BUSY
    armed = [k for k, s in enumerate(trace.state) if s == "ARMED"]
    assert trace.seq[armed].tolist() == list(range(n))  # the first table, each row once, in order
    exact = [k for k in armed if (trace.w[k] == payload[trace.seq[k]]).all()]
    assert len(exact) >= n - 5  # its rows as planned (ramp-in from rest aside)
    assert second_table.rows < n and (second_table.payload_lsb() != payload[:second_table.rows]).any()
