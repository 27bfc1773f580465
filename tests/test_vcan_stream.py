"""``omnistream stream`` of a table planned by ``omnistream plan``, on real SocketCAN (vcan0), as
``candump -L`` sees it.  cantools decodes the capture with the project's DBC (an oracle independent
of the project's code): every SETPOINT/SYNC pair once, in order, CRC-8 valid, the table's values;
then the ramp and the STOP frames, after the end of the table or after SIGINT/SIGTERM.  The
firmware-side receiver (``firmware_protocol.CanLatch``) accepts the same capture.  A transmit queue
that is full (ENOBUFS) before the first row or fills mid-table, or an interface that goes down
(ENETDOWN) mid-table, is exit 1 with one line, never a hang.  The simulated base on vcan0 (the
library API, and ``stream --dry-run --interface socketcan --channel vcan0``) lands where the one on
the virtual bus does.

Streams are short and at 200 Hz: the VM of tools/vcan-vm runs code several times slower.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path

import can
from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("cantools", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
import cantools  # noqa: E402
import numpy as np
import pytest

import firmware_protocol as fp
from streamer.loop import StreamResult, Streamer
from streamer.protocols.native import NativeAdapter
from streamer.sim import SimReport, SimulatedBase
from streamer.table import SetpointTable
from streamer.transport import CanTransport
from tests.helpers import REPO, cli_env, run_cli
from tests.loopfakes import FakeClock
from tests.test_stream_pty import write_mission
from tests.vcan_support import CandumpFrame, full_tx_queue, interface_down

pytestmark = pytest.mark.vcan
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="changes interfaces: needs root")

RATE_HZ = 200.0
DBC = cantools.database.load_file(str(REPO / "firmware_protocol" / "omnistream.dbc"))
SETPOINT_ID = DBC.get_message_by_name("SETPOINT_0_3").frame_id
SYNC_ID = DBC.get_message_by_name("SYNC").frame_id
STOP_ID = DBC.get_message_by_name("STOP").frame_id
FEEDBACK_IDS = {DBC.get_message_by_name(name).frame_id for name in ("FEEDBACK_0_3", "FEEDBACK_4_7")}
FIRMWARE_IDS = {m.frame_id for m in DBC.messages if m.senders == ["FIRMWARE"]}  # FEEDBACK, STATUS


def split_feedback(frames: list[CandumpFrame]) -> tuple[list[CandumpFrame], list[dict]]:
    """The host's frames, and the FEEDBACK the simulated firmware of a dry run sends on the same
    bus (its measured wheel speeds), each decoded with the DBC; its other frames left out."""
    host = [f for f in frames if f.arbitration_id not in FIRMWARE_IDS]
    feedback = [DBC.decode_message(f.arbitration_id, f.data, decode_choices=False)
                for f in frames if f.arbitration_id in FEEDBACK_IDS]
    return host, feedback
DBC_SCALE_RADPS = DBC.get_message_by_name("SETPOINT_0_3").get_signal_by_name("wheel0").scale
SLOTS = 4  # wheels per SETPOINT_0_3 frame
TIMEOUT_S = 300.0  # hang guard only: the VM is slow and the machine shared


@dataclass(frozen=True)
class Planned:
    path: Path
    table: SetpointTable


@dataclass(frozen=True)
class WireTick:
    """One SETPOINT_0_3 + SYNC pair as cantools decodes it (wheels in rad/s, all four slots)."""

    seq: int
    flags: int
    crc_ok: bool
    wheel_radps: tuple[float, ...]


def plan(directory: Path, length_m: float, speed_mps: float) -> Planned:
    """``omnistream plan`` of the short test mission at RATE_HZ."""
    path = directory / "table.npz"
    proc = run_cli("plan", write_mission(directory, length_m, speed_mps), "-o", path,
                   "--rate", f"{RATE_HZ:g}", timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    return Planned(path, SetpointTable.load(path))


@pytest.fixture(scope="module")
def short_table(tmp_path_factory) -> Planned:
    return plan(tmp_path_factory.mktemp("short"), 0.4, 0.4)  # about 400 rows


@pytest.fixture(scope="module")
def long_table(tmp_path_factory) -> Planned:
    return plan(tmp_path_factory.mktemp("long"), 2.4, 0.8)  # about 6 s: to interrupt mid-table


def stream(table_path: Path, channel: str) -> subprocess.Popen:
    """``omnistream stream TABLE --interface socketcan --channel CHANNEL --quiet --max-skipped
    none``, running (this machine's stalls would otherwise end a stream: not what is tested)."""
    return subprocess.Popen(
        [sys.executable, "-m", "streamer", "stream", str(table_path), "--interface", "socketcan",
         "--channel", channel, "--quiet", "--max-skipped", "none",  # host stalls: not tested here
         "--no-handshake"], env=cli_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)


def session_edge(frames: list[CandumpFrame]) -> list[CandumpFrame]:
    """The frames after the session edge a stream without the handshake begins with: three STOP
    frames (reason end of table), after which a firmware of protocol 1 arms on row 0."""
    edge = [DBC.decode_message(f.arbitration_id, f.data, decode_choices=False)["reason"]
            for f in frames[:3] if f.arbitration_id == STOP_ID]
    assert edge == [int(fp.StopReason.END_OF_TABLE)] * 3, frames[:3]
    return frames[3:]


def wire_ticks(frames: list[CandumpFrame]) -> tuple[list[WireTick], list[int]]:
    """Past the session edge: pair each SETPOINT_0_3 with the SYNC after it; the STOP reasons,
    which must come last."""
    ticks: list[WireTick] = []
    stops: list[int] = []
    pending: bytes | None = None
    for frame in session_edge(frames):
        assert not (frame.is_extended_id or frame.is_remote_frame), frame
        ident = frame.arbitration_id
        assert not stops or ident == STOP_ID, f"{ident:#x} after a STOP frame"
        if ident == SETPOINT_ID:
            assert pending is None, "two SETPOINT frames without a SYNC between them"
            pending = frame.data
        elif ident == SYNC_ID:
            assert pending is not None, "a SYNC without its SETPOINT frame"
            sync = DBC.decode_message(ident, frame.data, decode_choices=False)
            wheels = DBC.decode_message(SETPOINT_ID, pending, decode_choices=False)
            ticks.append(WireTick(
                seq=sync["seq"], flags=sync["flags"],
                crc_ok=fp.crc8(pending + frame.data[:3]) == sync["crc8"],
                wheel_radps=tuple(float(wheels[f"wheel{i}"]) for i in range(SLOTS))))
            pending = None
        elif ident == STOP_ID:
            assert pending is None, "a STOP frame between a SETPOINT and its SYNC"
            stops.append(DBC.decode_message(ident, frame.data, decode_choices=False)["reason"])
        else:
            pytest.fail(f"unexpected frame {ident:#x} on the bus")
    assert pending is None, "a SETPOINT frame without its SYNC at the end"
    return ticks, stops


def split_table_ramp(ticks: list[WireTick]) -> tuple[list[WireTick], list[WireTick]]:
    """The table ticks (ENABLE) then the ramp (ENABLE|STOP); nothing else, in that order."""
    first_ramp = next(i for i, t in enumerate(ticks) if t.flags & fp.Flag.STOP)
    table, ramp = ticks[:first_ramp], ticks[first_ramp:]
    assert all(t.flags & ~int(fp.Flag.LAST) == fp.Flag.ENABLE for t in table)
    assert all(t.flags == fp.Flag.ENABLE | fp.Flag.STOP for t in ramp)
    return table, ramp


def reported(stdout: str) -> tuple[int, int, int, int]:
    """rows sent, table rows, rows skipped, frames sent, from the streamer's report."""
    rows = re.search(r"rows sent\s+(\d+) / (\d+) at .*\((\d+) skipped", stdout)
    frames = re.search(r"frames sent\s+(\d+)", stdout)
    assert rows is not None and frames is not None, stdout
    return (*map(int, rows.groups()), int(frames.group(1)))


def padded_payload_radps(table: SetpointTable) -> np.ndarray:
    """The table's wire payload in rad/s (controller units), unused slots 0: (rows, 4)."""
    payload = table.payload_lsb().astype(np.float64) * table.scale_radps_per_lsb
    return np.pad(payload, ((0, 0), (0, SLOTS - table.n_wheels)))


def assert_ramp_to_zero(table: SetpointTable, last_row: WireTick, ramp: list[WireTick]) -> None:
    """Seq continues without a gap (the ramp never skips a tick), each wheel changes by at most
    max_wheel_accel / rate per tick (+1 LSB of rounding), the last tick is zero."""
    seqs = np.array([last_row.seq] + [t.seq for t in ramp])
    wheels = np.array([last_row.wheel_radps] + [t.wheel_radps for t in ramp])
    assert np.all(np.diff(seqs) == 1)
    step_radps = table.robot.max_wheel_accel_radps2 / table.rate_hz
    limit = step_radps + table.scale_radps_per_lsb * 1.001
    assert np.all(np.abs(np.diff(wheels, axis=0)) <= limit)
    assert np.all(np.diff(np.abs(wheels), axis=0) <= table.scale_radps_per_lsb * 0.501)
    assert np.all(wheels[-1] == 0.0)


def wait_for_seq(rx: can.BusABC, seq: int) -> None:
    """Block until a SYNC with at least ``seq`` is on the bus: the table is playing."""
    deadline_s = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline_s:
        msg = rx.recv(timeout=1.0)
        if msg is not None and msg.arbitration_id == SYNC_ID \
                and int.from_bytes(msg.data[:2], "little") >= seq:
            return
    pytest.fail(f"no SYNC with seq >= {seq} within {TIMEOUT_S:g} s")


def sync_receiver(channel: str) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel,
                   can_filters=[{"can_id": SYNC_ID, "can_mask": 0x7FF}])


# ------------------------------------------------------------------ the whole table


def test_candump_sees_every_planned_row_once_in_order_with_the_table_values(
        vcan_channel, candump, short_table):
    table = short_table.table
    assert table.scale_radps_per_lsb == DBC_SCALE_RADPS and table.n_wheels <= SLOTS
    capture = candump()
    proc = stream(short_table.path, vcan_channel)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    frames = capture.stop()
    assert proc.returncode == 0, err
    sent, rows, skipped, frames_sent = reported(out)
    assert rows == table.rows and len(frames) == frames_sent
    ticks, stops = wire_ticks(frames)
    assert all(t.crc_ok for t in ticks)
    played, ramp = split_table_ramp(ticks)
    seqs = np.array([t.seq for t in played])
    assert seqs[0] == 0 and seqs[-1] == rows - 1 and played[-1].flags & fp.Flag.LAST
    assert np.all(np.diff(seqs) >= 1) and int(np.sum(np.diff(seqs) - 1)) == skipped
    assert len(played) == sent == rows - skipped
    decoded = np.array([t.wheel_radps for t in played])
    np.testing.assert_allclose(decoded, padded_payload_radps(table)[seqs], rtol=0,
                               atol=0.5 * table.scale_radps_per_lsb)
    assert_ramp_to_zero(table, played[-1], ramp)
    assert stops == [fp.StopReason.END_OF_TABLE] * 3
    # The firmware-side receiver, fed the same capture, applies every tick cantools decoded, with
    # the same values, and ends stopped with its outputs at zero.
    latch = fp.CanLatch(table.n_wheels, table.stream.base_id)
    applied = [a for f in frames if (a := latch.feed(f.arbitration_id, f.data)) is not None]
    assert (latch.errors.crc, latch.errors.rejected) == (0, 0)
    assert [(a.seq, int(a.flags)) for a in applied] == [(t.seq, t.flags) for t in ticks]
    np.testing.assert_allclose(np.array([a.wheel_lsb for a in applied]) * DBC_SCALE_RADPS,
                               np.array([t.wheel_radps[:table.n_wheels] for t in ticks]),
                               rtol=0, atol=1e-9)
    # three STOP frames of the session edge before row 0, three after the table
    assert latch.stop_count == 6 and latch.stop_reason == fp.StopReason.END_OF_TABLE
    assert latch.stopped and latch.output_lsb == (0,) * table.n_wheels


# ------------------------------------------------------------------ operator abort


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_signal_mid_table_ends_the_capture_with_the_ramp_then_stop_frames(
        vcan_channel, candump, long_table, sig, code):
    table = long_table.table
    speed_radps = np.abs(padded_payload_radps(table)).max(axis=1)
    fast_row = int(np.argmax(speed_radps >= 0.5 * speed_radps.max()))  # wheels well under way
    capture = candump()
    with sync_receiver(vcan_channel) as rx:
        proc = stream(long_table.path, vcan_channel)
        try:
            wait_for_seq(rx, fast_row)
        finally:
            proc.send_signal(sig)
        out, err = proc.communicate(timeout=TIMEOUT_S)
    frames = capture.stop()
    assert proc.returncode == code, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"interrupted by {sig.name}" in lines[0] and "safe stop sent" in lines[0]
    ticks, stops = wire_ticks(frames)
    assert all(t.crc_ok for t in ticks) and len(frames) == reported(out)[3]
    played, ramp = split_table_ramp(ticks)
    assert not played[-1].flags & fp.Flag.LAST  # stopped mid-table
    step_radps = table.robot.max_wheel_accel_radps2 / table.rate_hz
    assert max(map(abs, played[-1].wheel_radps)) > 3 * step_radps  # moving: a real ramp
    # the ramp starts right after the last row sent, however long stopping took (no jump to 0)
    assert ramp[0].seq == played[-1].seq + 1 and any(ramp[0].wheel_radps)
    assert_ramp_to_zero(table, played[-1], ramp)
    assert stops == [fp.StopReason.OPERATOR_ABORT] * 3


# ------------------------------------------------------------------ bus failure


@needs_root
@pytest.mark.parametrize("failure, at_seq", [(full_tx_queue, 0), (full_tx_queue, 20),
                                             (interface_down, 20)],
                         ids=["queue-full-before-the-first-row", "queue-filling-mid-table",
                              "interface-down-mid-table"])
def test_bus_failure_is_exit_1_with_one_line(
        vcan_channel, long_table, failure: Callable[[str], AbstractContextManager[None]],
        at_seq: int):
    """ENOBUFS (a netem queue of one frame) or ENETDOWN, from the start or while the base moves."""
    if at_seq == 0:
        with failure(vcan_channel):
            proc = stream(long_table.path, vcan_channel)
            out, err = proc.communicate(timeout=TIMEOUT_S)
    else:
        with sync_receiver(vcan_channel) as rx:
            proc = stream(long_table.path, vcan_channel)
            try:
                wait_for_seq(rx, at_seq)
            except BaseException:
                proc.kill()
                raise
        with failure(vcan_channel):
            out, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 1, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "send failed" in lines[0] and vcan_channel in lines[0]
    sent, rows, _, _ = reported(out)
    assert at_seq <= sent < rows


# ------------------------------------------------------------------ simulated base on vcan0


class SteadyClock(FakeClock):
    """Sleeps for real, but its time advances only by what was slept (+1 us per read).

    The loop then paces the bus at about the table rate, yet a stall of this
    process never makes a tick late: both runs send every row, so their pose errors
    differ only by what the bus did to the frames, not by which rows a busy host skipped.
    """

    def sleep_s(self, seconds: float) -> None:
        time.sleep(seconds)
        super().sleep_s(seconds)


def stream_to_sim(table: SetpointTable, interface: str, channel: str) -> tuple[StreamResult,
                                                                               SimReport]:
    """The real loop and native adapter through CanTransport to a SimulatedBase on the same bus."""
    clock = SteadyClock()
    with CanTransport(interface=interface, channel=channel) as transport:
        sim = SimulatedBase(table, channel, base_id=table.stream.base_id,
                            interface=interface).start()
        try:
            streamer = Streamer(transport, NativeAdapter(table, "can", table.stream),
                                rate_hz=table.rate_hz,
                                max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2,
                                clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
            result = streamer.run()
        finally:
            report = sim.finish()
    return result, report


@pytest.fixture(scope="module")
def virtual_result(short_table) -> tuple[StreamResult, SimReport]:
    return stream_to_sim(short_table.table, "virtual", f"vcan-stream-ref-{id(short_table)}")


def assert_base_saw_everything(result: StreamResult, report: SimReport) -> None:
    assert result.error is None and report.frames_received == result.frames_sent
    assert (report.crc_errors, report.seq_gaps, report.rejected_frames) == (0, 0, 0)
    assert report.stop_count == 3 and report.stop_reason == fp.StopReason.END_OF_TABLE


def test_simulated_base_on_vcan0_lands_where_the_virtual_one_does(vcan_channel, short_table,
                                                                  virtual_result):
    result, report = stream_to_sim(short_table.table, "socketcan", vcan_channel)
    ref_result, ref = virtual_result
    for res, rep in ((result, report), (ref_result, ref)):
        assert_base_saw_everything(res, rep)
        assert res.table.skipped == 0 and rep.ticks_applied == res.rows + res.ramp_len
    assert report.pose_error_mm < 1.0 and ref.pose_error_mm < 1.0
    assert report.pose_error_mm == pytest.approx(ref.pose_error_mm, abs=0.01)


def test_dry_run_on_vcan0_is_watched_by_candump(vcan_channel, candump, short_table):
    """What candump saw is what the simulated base saw: frames, seq gaps (rows a busy host
    skipped), CRC-valid ticks, the STOP frames; and the base lands within a millimetre."""
    capture = candump()
    # --no-handshake: the live wire of a v1 firmware (buffered dry runs are tests/test_buffered_*)
    proc = run_cli("stream", short_table.path, "--dry-run", "--interface", "socketcan",
                   "--channel", vcan_channel, "--quiet", "--no-handshake", timeout=TIMEOUT_S)
    frames, feedback = split_feedback(capture.stop())
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert f"simulated base on socketcan/{vcan_channel}" in out.splitlines()[0]
    # the simulated firmware reads the wheels back on the same bus, as a real one would
    assert feedback and all(abs(float(f["wheel0"])) < 400.0 for f in feedback), feedback[:3]
    ticks, stops = wire_ticks(frames)
    assert all(t.crc_ok for t in ticks) and stops == [fp.StopReason.END_OF_TABLE] * 3
    jumps = int(np.count_nonzero(np.diff([t.seq for t in ticks]) != 1))
    assert len(frames) == reported(out)[3]
    received, applied = (int(v) for v in re.search(
        r"sim frames\s+(\d+) received, (\d+) ticks applied", out).groups())
    crc, sim_gaps, rejected = (int(v) for v in re.search(
        r"sim errors\s+CRC (\d+), seq gaps (\d+), rejected (\d+)", out).groups())
    assert received <= len(frames) and applied <= len(ticks), (received, len(frames), applied)
    # (the session edge's STOPs can go out before a slow guest's simulated base reads its socket)
    if received < len(frames) - 3:
        # a slow guest's simulated base fell behind its socket and the kernel dropped frames: it
        # applied only what it got, and the verdict says so.  (Its seq gaps are not more than
        # the wire's by necessity: a dropped run between two of the wire's jumps merges them --
        # CI saw 66 against 76.)
        assert applied < len(ticks), (received, applied, sim_gaps, jumps)
        assert "verdict        ok" not in out, out
        return
    # a tick whose row a later one replaced before the firmware's tick (a stalled guest) is not
    # applied; with every row sent in time, each is
    assert applied == len(ticks) or jumps > 0, out
    assert (crc, sim_gaps, rejected) == (0, jumps, 0) and "reason end of table" in out, out
    error_mm = float(re.search(r"pose error\s+([0-9.]+) mm", out).group(1))
    if jumps == 0:  # every row went out: the base lands where the plan does
        assert error_mm < 1.0
    else:  # the guest stalled and rows were skipped: what stays true is that the report says so
        assert "degraded" in out and "rows skipped" in out, out
