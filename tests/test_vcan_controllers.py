"""``omnistream stream --protocol odrive|vesc|canopen`` on real SocketCAN (vcan0).

The real command streams a table to ``socketcan`` vcan0; what arrives is seen by
can-utils' candump (ODrive, VESC) or by ``canopen.LocalNode`` drives on their own
socketcan bus (CANopen), and decoded with the same external definitions as the
unit tests: ODrive's DBC through cantools, the decoder written from the VESC
firmware's source, canopen's PDO map and SDO server.  Rows may be skipped on a
slow VM (the loop never bursts), so what must hold is: the ticks received are
the table's rows, in order, as many as the command reports sent, ending with
the last row, then the ramp to zero and the protocol's stop.  Runs where
tests/conftest.py finds vcan0 (host or the VM of tools/vcan-vm).
"""

from __future__ import annotations

import dataclasses
import os
import re
import socket

import can
import numpy as np
import pytest

from streamer.mission import StreamConfig
from streamer.protocolconf import PROTOCOLS
from streamer.table import SetpointTable
from tests import controller_support as cs
from tests.helpers import run_cli
from tests.test_protocol_canopen import CONTROLWORD, Drives
from tests.test_protocol_odrive import decode as odrive_decode, expected_turns_per_s
from tests.test_protocol_vesc import expected_erpm, vesc_decode

pytestmark = pytest.mark.vcan

RATE_HZ = 500.0
ROWS = 400
CONTROLLER = {
    "odrive": {"node_ids": (4, 5, 6, 7)},
    "vesc": {"controller_ids": (21, 22, 23, 24), "pole_pairs": 11},
    "canopen": {"node_ids": (11, 12, 13, 14)},
}


def table_path(tmp_path, protocol: str):
    """A TABLE.npz carrying the ``[stream.<protocol>]`` settings, as ``omnistream plan`` writes.

    The table is the synthetic circle of tests/tablemaker.py rather than a planned mission:
    under the VM's emulated CPU (qemu TCG) numpy's vectorised argsort, which the planner
    uses, crashed the interpreter (SIGSEGV) on a 44-element array.
    """
    tbl = cs.table(rows=ROWS, rate_hz=RATE_HZ)
    stream = StreamConfig(rate_hz=RATE_HZ, protocol=protocol)
    sub = dataclasses.replace(PROTOCOLS[protocol].default_config(), bitrate=1_000_000,
                              **CONTROLLER[protocol])
    tbl = dataclasses.replace(tbl, stream=dataclasses.replace(stream, config=sub))
    path = tmp_path / f"{protocol}.npz"
    tbl.save(path)
    return path, SetpointTable.load(path)


def stream(path, protocol: str, channel: str):
    proc = run_cli("stream", path, "--protocol", protocol, "--interface", "socketcan",
                   "--channel", channel, "--quiet", timeout=300)
    assert proc.returncode == 0, proc.stderr
    sent, rows, skipped = map(int, re.search(r"rows sent\s+(\d+) / (\d+) at .*\((\d+) skipped",
                                             proc.stdout).groups())
    assert sent == rows - skipped and sent >= 1
    return proc.stdout, sent


def as_message(frame) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id,
                       data=frame.data)


def match_rows(received: np.ndarray, table_rows: np.ndarray) -> list[int]:
    """Indices of the table rows the received ticks are, in order (greedy subsequence match)."""
    rows, j = [], 0
    for tick in received:
        while j < len(table_rows) and not np.array_equal(table_rows[j], tick):
            j += 1
        assert j < len(table_rows), f"tick {tick} is no later table row"
        rows.append(j)
        j += 1
    return rows


def check_played(values: np.ndarray, want: np.ndarray, sent: int) -> np.ndarray:
    """The first ``sent`` ticks are table rows in order ending with the last; returns the rest."""
    match_rows(values[:sent], want)
    assert np.array_equal(values[sent - 1], want[-1])  # the final row is always sent
    rest = values[sent:]
    assert len(rest) and np.all(rest[-1] == 0)
    assert np.all(np.abs(rest[1:]) <= np.abs(rest[:-1]))  # the ramp only decreases
    return rest


def test_odrive_on_vcan0(vcan_channel, candump, tmp_path):
    path, table = table_path(tmp_path, "odrive")
    cap = candump()
    out, sent = stream(path, "odrive", vcan_channel)
    decoded = [odrive_decode(as_message(f)) for f in cap.stop()]
    assert {node for node, _, _ in decoded} == {4, 5, 6, 7}
    names = [name for _, name, _ in decoded]
    assert names[:4] == ["Set_Controller_Mode"] * 4 and names[8:12] == ["Set_Axis_State"] * 4
    vel = np.array([s["Input_Vel"] for _, n, s in decoded if n == "Set_Input_Vel"],
                   dtype=np.float32).reshape(-1, 4)
    settle = 1 + int(round(0.05 * table.rate_hz))  # the zero tick before closed loop + state_delay_s
    assert np.all(vel[:settle] == 0)
    check_played(vel[settle:], expected_turns_per_s(table, table.wheel_radps), sent)
    states = [s["Axis_Requested_State"] for _, n, s in decoded if n == "Set_Axis_State"]
    assert states[:4] == [8] * 4 and states[4:] == [1] * (len(states) - 4) and len(states) > 4


def test_vesc_on_vcan0(vcan_channel, candump, tmp_path):
    path, table = table_path(tmp_path, "vesc")
    cap = candump()
    out, sent = stream(path, "vesc", vcan_channel)
    decoded = [vesc_decode(as_message(f)) for f in cap.stop()]
    rpm = np.array([v for _, cmd, v in decoded if cmd == "SET_RPM"]).reshape(-1, 4)
    ids = np.array([cid for cid, cmd, _ in decoded if cmd == "SET_RPM"]).reshape(-1, 4)
    assert np.all(ids == [21, 22, 23, 24])
    want = np.rint(expected_erpm(table, table.wheel_radps, 11))
    check_played(rpm, want, sent)
    tail = [(cid, cmd, v) for cid, cmd, v in decoded if cmd != "SET_RPM"]
    assert tail and all(cmd == "SET_CURRENT" and v == 0 for _, cmd, v in tail)


def test_canopen_on_vcan0_drives_are_canopen_local_nodes(vcan_channel, tmp_path):
    path, table = table_path(tmp_path, "canopen")
    node_ids = (11, 12, 13, 14)
    drives = Drives(node_ids, vcan_channel, interface="socketcan")
    # the drives' Python reader falls behind on a slow VM: give its socket a kernel buffer for
    # the whole stream (the default, about 200 frames, drops frames, which says nothing of the sender)
    option = getattr(socket, "SO_RCVBUFFORCE", 33) if os.geteuid() == 0 else socket.SO_RCVBUF
    drives.network.bus.socket.setsockopt(socket.SOL_SOCKET, option, 64 * 1024 * 1024)
    try:
        out, sent = stream(path, "canopen", vcan_channel)
        stop_ticks = 3
        assert cs.wait_for(lambda: all(
            len([e for e in drives.of("sdo", n) if e[3] == 0x02]) == stop_ticks for n in node_ids),
            timeout_s=180.0)
    finally:
        drives.close()
    want = np.rint(table.wheel_radps / (2 * np.pi) * 60).astype(np.int64)
    received = []
    for node_id in node_ids:
        writes = [(index, value) for _, _, index, value in drives.of("sdo", node_id)]
        assert writes == [(0x6060, 9)] + [(CONTROLWORD, w) for w in (6, 7, 15)] + [(CONTROLWORD, 2)] * 3
        mine = [e for e in drives.events if e[1] == node_id]
        enabled = mine.index(("sdo", node_id, CONTROLWORD, 0x0F))
        stopped = mine.index(("sdo", node_id, CONTROLWORD, 0x02))
        pdos = [e for e in mine[enabled + 1:stopped] if e[0] == "pdo"]
        assert pdos and all(state == "OPERATIONAL" for *_, state in pdos)
        received.append([velocity for _, _, velocity, _ in pdos])
    velocities = np.array(received).T  # (ticks, wheels): every node got every tick
    settle = int(round(0.02 * table.rate_hz))
    assert np.all(velocities[:settle] == 0)
    check_played(velocities[settle:], want, sent)


def test_odrive_feedback_on_vcan0_reads_the_estimates_back(vcan_channel, tmp_path):
    # the streaming process reads the ODrive's answers on its own socketcan socket (the
    # transport's receive side, on a reader thread), stamped on arrival
    from tests.tablemaker import circle_table
    from tests.test_protocol_odrive import LAG_TURNS_PER_S, lagging_odrive
    tbl = circle_table(rows=200, rate_hz=RATE_HZ, speed_mps=0.0, robot_config=cs.robot())
    stream_config = StreamConfig(rate_hz=RATE_HZ, protocol="odrive")
    odrive = dataclasses.replace(PROTOCOLS["odrive"].default_config(), bitrate=1_000_000)
    tbl = dataclasses.replace(tbl, stream=dataclasses.replace(stream_config, config=odrive))
    path = tmp_path / "feedback.npz"
    tbl.save(path)
    responder = cs.Responder(vcan_channel, lagging_odrive, interface="socketcan")
    try:
        out, sent = stream(path, "odrive", vcan_channel)
    finally:
        responder.close()
    lag = f"{LAG_TURNS_PER_S * 2 * np.pi:.3f}"  # gear 1: turns/s -> rad/s at the wheel
    lines = [line for line in out.splitlines() if line.startswith("  wheel ")]
    assert len(lines) == 4 and all(f"rms {lag}, max {lag}" in line for line in lines), out
    assert "controller     wheel 2: ODrive node 2: axis error 0x00000800" in out
