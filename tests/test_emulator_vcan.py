"""The firmware emulator on real SocketCAN (vcan0), fed by ``omnistream stream --interface
socketcan``: the same properties as on the pty (tests/test_emulator.py) -- no step, outputs only
towards their target, the table's rows played, the end and a 100 ms SIGSTOP of the streamer a ramp
to zero -- plus the IDE/RTR bits reaching the receiver.  Runs where tests/conftest.py finds vcan0
(host or the VM of tools/vcan-vm, where everything is several times slower: content, not timing)."""

from __future__ import annotations

import shutil
import time

import can
import numpy as np
import pytest

pytest.importorskip("tests.vcan_support")

from streamer.mission import load_mission  # noqa: E402
from streamer.tablebuild import build_table  # noqa: E402
from tests.emulator_support import (ACCEL_STEP_LSB, FINAL_COUNTS_MISSING, MOVING_END,  # noqa: E402
                                    EmulatorRun, Reaper, assert_no_step,
                                    assert_states_are_consistent, exact_ticks, start_streamer,
                                    stall, summary_counts, verdict_line, wait_streaming)

pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")]


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    path = tmp_path_factory.mktemp("emu_vcan") / "moving_end.npz"
    (path.parent / "moving_end.toml").write_text(MOVING_END)
    table, _ = build_table(load_mission(path.parent / "moving_end.toml"), rate_hz=1000.0)
    table.save(path)
    return path, table.payload_lsb()


@pytest.fixture()
def reaper():
    reaper = Reaper()
    yield reaper
    reaper.reap()


def can_link(channel: str) -> list[str]:
    return ["--interface", "socketcan", "--channel", channel]


def run_stream(tmp_path, reaper, channel, table_path, stall_s: float | None = None):
    run = EmulatorRun(reaper, tmp_path, ["--can", channel])
    streamer = start_streamer(reaper, table_path, can_link(channel))
    if stall_s is not None:
        wait_streaming(streamer)
        stall(streamer, after_s=1.0, for_s=stall_s)
    out, err = streamer.communicate(timeout=600)
    # after a stall: not what is tested; without one, a slow guest may still skip rows past the
    # firmware watchdog at 1 kHz live: then the stream ends on the trip (exit 1 naming it)
    assert streamer.returncode == 0 or stall_s is not None or (
        streamer.returncode == 1 and "the firmware's watchdog tripped" in err), err
    time.sleep(0.2)
    code, summary, trace = run.stop()
    assert code == 143, summary
    counts = summary_counts(summary)
    assert counts["ticks"] == len(trace.state) == counts["log rows"]
    counts["streamer exit"] = streamer.returncode
    return counts, trace, out


def test_the_emulator_plays_the_table_from_vcan(tmp_path, reaper, vcan_channel, table):
    path, payload = table
    counts, trace, out = run_stream(tmp_path, reaper, vcan_channel, path)
    assert_no_step(trace)
    assert_states_are_consistent(trace, payload)
    assert counts["crc"] == counts["missing"] == counts["bad_frame"] == 0
    rows = set(trace.seq[exact_ticks(trace, payload)].tolist())
    armed_seqs = trace.seq[np.array(trace.state) == "ARMED"]
    if counts["watchdog trips"] == 0:
        # played to the end: the streamer's exit 0, armed up to the table's last 50 ms (the loop
        # always sends the LAST row), and rows reaching the outputs exactly (not all of them in
        # a one-vCPU guest: in one CI run the last exact one was row 1903 of 2510)
        assert counts["streamer exit"] == 0
        assert len(rows) >= 10 and armed_seqs.max() >= len(payload) - 50, (sorted(rows)[-5:],
                                                                           armed_seqs.max())
    else:
        # the guest stalled past the 20 ms watchdog: the firmware ramped out (checked below) and
        # the rows before it were played (checked above tick by tick).  The streamer said so:
        # exit 1 naming it, or -- its reader starved in the guest, the trip's page read after
        # its last row -- exit 0 with the trip in its verdict (one CI run: at row 2454 of 2510)
        verdict = verdict_line(out)
        named = "firmware watchdog trips" in verdict or FINAL_COUNTS_MISSING in verdict
        assert counts["streamer exit"] == 1 or ("verdict        degraded" in verdict and named), out
    last_armed = max(k for k, s in enumerate(trace.state) if s == "ARMED")
    # the table ends moving: a whole play's last armed output is not zero (a trip may come
    # during the still rows at the start)
    assert trace.w[last_armed].any() or counts["watchdog trips"], trace.w[last_armed]
    assert trace.state[-1] == "DISARMED" and not trace.w[-1].any()
    # from a moving output a ramp to zero: STOPPING ticks, or DISARMED at once from an output
    # within one accel step of zero (a slow guest's trip just after ramp-in, exit 1 naming it)
    assert trace.state[last_armed + 1] in ("STOPPING", "DISARMED")
    if np.abs(trace.w[last_armed]).max() > ACCEL_STEP_LSB:
        assert trace.state[last_armed + 1] == "STOPPING", trace.w[last_armed]


def test_a_stalled_streamer_on_vcan_trips_and_ramps(tmp_path, reaper, vcan_channel, table):
    path, payload = table
    counts, trace, _ = run_stream(tmp_path, reaper, vcan_channel, path, stall_s=0.1)
    if counts["watchdog trips"] == 0:
        # the VM's one vCPU froze the emulator with the streamer: then its timer missed those
        # expirations too (it saw no 20 ms without a SYNC); otherwise it must have tripped
        assert counts["missed expirations"] >= 20, counts
        assert_no_step(trace)
        return
    assert_no_step(trace)
    assert_states_are_consistent(trace, payload)
    runs = trace.runs()
    # the trip ends the one armed run (in the VM it may come before the stall asked for, from
    # the guest's own delays, at a speed one tick ramps out): the rest of that stream never arms
    # again, no new session; rows sent on after it are refused
    assert [s for s, _, _ in runs].count("ARMED") == 1, runs
    assert trace.state[-1] == "DISARMED" and not trace.w[-1].any(), runs


def test_extended_and_remote_frames_of_the_block_are_counted_not_applied(tmp_path, reaper,
                                                                        vcan_channel):
    run = EmulatorRun(reaper, tmp_path, ["--can", vcan_channel])
    sync = bytes([0, 0, 1, 0])  # seq 0, ENABLE, a CRC that would not match anyway
    with can.Bus(interface="socketcan", channel=vcan_channel) as bus:
        bus.send(can.Message(arbitration_id=0x102, data=sync, is_extended_id=True))
        bus.send(can.Message(arbitration_id=0x102, is_remote_frame=True, dlc=4, is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=8, is_extended_id=False))
        time.sleep(0.3)
    code, summary, trace = run.stop()
    counts = summary_counts(summary)
    assert code == 143 and counts["rx frames"] == 3
    assert counts["bad_frame"] == 3 and counts["applied"] == 0
    assert set(trace.state) == {"DISARMED"} and not trace.w.any()
