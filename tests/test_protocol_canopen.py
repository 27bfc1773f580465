"""CANopen CiA 402 adapter, checked against the ``canopen`` package playing the drives.

One ``canopen.LocalNode`` per wheel, built from ``tests/data/cia402_velocity_drive.eds``
(a test EDS, separate from the adapter's own dictionary), sits on the other end of a
python-can virtual bus inside a ``canopen.Network``: its NMT slave handles the
NMT start, its SDO server the mode and controlword writes (seen through
``add_write_callback``), its RPDO1 map decodes the target velocities (seen through
the map's callback).  The stream goes through the real loop and CanTransport.
"""

from __future__ import annotations

import math
import sys

from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("canopen", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
import canopen  # noqa: E402
import numpy as np
import pytest

from streamer.errors import InputError
from streamer.safestop import StopCause
from tests import controller_support as cs

EDS = str(cs.DATA / "cia402_velocity_drive.eds")
CONTROLWORD, MODES_OF_OPERATION = 0x6040, 0x6060


class Drives:
    """canopen LocalNodes on a virtual channel, logging what each one is told, in order."""

    def __init__(self, node_ids, channel: str, interface: str = "virtual") -> None:
        self.events: list[tuple] = []
        self.network = canopen.Network()
        self.network.connect(interface=interface, channel=channel)
        self.nodes = {}
        for node_id in node_ids:
            node = canopen.LocalNode(node_id, EDS)
            self.network.add_node(node)
            node.rpdo.read(from_od=True)
            node.rpdo.subscribe()
            node.add_write_callback(self._on_write(node_id))
            node.rpdo[1].add_callback(self._on_pdo(node_id, node))
            self.nodes[node_id] = node

    def _on_write(self, node_id):
        def callback(index, subindex, od, data):
            self.events.append(("sdo", node_id, index, od.decode_raw(data)))
        return callback

    def _on_pdo(self, node_id, node):
        def callback(pdo_map):
            self.events.append(("pdo", node_id, pdo_map["Target velocity"].raw, node.nmt.state))
        return callback

    def of(self, kind, node_id):
        return [e for e in self.events if e[0] == kind and e[1] == node_id]

    def close(self) -> None:
        self.network.disconnect()


def expected_units(tbl, wheel_radps, per_rev):
    robot = tbl.robot
    revps = np.asarray(wheel_radps) * robot.gear_ratio * np.asarray(robot.directions) / (2 * math.pi)
    return np.rint(revps * per_rev).astype(np.int64)


@pytest.mark.parametrize("config,per_rev", [
    ({}, 60.0),
    ({"velocity_unit": "counts_per_s", "counts_per_rev": 10_000, "operation_mode": "pv"}, 10_000.0),
    ({"node_ids": (9, 4, 12, 33), "operation_mode": "none", "end_state": "disable"}, 60.0),
], ids=["rpm-csv", "counts-pv", "custom-ids"])
def test_local_nodes_see_nmt_start_controlwords_then_the_tables_velocities(config, per_rev):
    tbl = cs.table(rows=40, gear_ratio=5.0, directions=[1, -1, 1, -1])
    adapter = cs.adapter("canopen", tbl, **config)
    channel = cs.channel_name()
    drives = Drives(adapter.node_ids, channel)
    try:
        assert all(n.nmt.state != "OPERATIONAL" for n in drives.nodes.values())
        with cs.CanTransport(interface="virtual", channel=channel) as transport:
            result = cs.run_loop(transport, adapter)
        assert result.error is None and result.stop_sent
        settle = adapter.ticks_for(adapter.config.state_delay_s)
        mode_steps = 0 if adapter.config.operation_mode == "none" else 1
        pdos_per_node = (settle + (mode_steps + 3) * (1 + settle) + tbl.rows + result.ramp_len
                         + len(adapter.stop_ticks(result.cause, tbl.rows - 1, result.ramp_len)))
        assert cs.wait_for(lambda: all(len(drives.of("pdo", n)) == pdos_per_node
                                       for n in adapter.node_ids))
    finally:
        drives.close()
    mode = {"csv": [9], "pv": [3], "none": []}[adapter.config.operation_mode]
    end = {"quick_stop": 0x02, "disable": 0x00}[adapter.config.end_state]
    want = expected_units(tbl, tbl.wheel_radps, per_rev)
    assert np.abs(want).max() > 10
    for wheel, node_id in enumerate(adapter.node_ids):
        writes = [(index, value) for _, _, index, value in drives.of("sdo", node_id)]
        assert writes == ([(MODES_OF_OPERATION, m) for m in mode]
                          + [(CONTROLWORD, w) for w in (0x06, 0x07, 0x0F)]
                          + [(CONTROLWORD, end)] * 3)
        mine = [e for e in drives.events if e[1] == node_id]
        enabled_at = mine.index(("sdo", node_id, CONTROLWORD, 0x0F))
        after = [e for e in mine[enabled_at + 1:] if e[0] == "pdo"]
        velocities = [v for _, _, v, _ in after]
        assert all(state == "OPERATIONAL" for *_, state in after)
        played = velocities[settle:settle + tbl.rows]  # zero-velocity settle ticks, then the table
        assert velocities[:settle] == [0] * settle
        assert played == list(want[:, wheel])
        ramp = velocities[settle + tbl.rows:settle + tbl.rows + result.ramp_len]
        assert ramp[-1] == 0 and all(abs(b) <= abs(a) for a, b in zip(ramp, ramp[1:]))


def test_numpy_payloads_equal_canopens_own_pdo_encoding():
    tbl = cs.table(rows=30, gear_ratio=10.0)
    adapter = cs.adapter("canopen", tbl, velocity_unit="counts_per_s", counts_per_rev=2**20)
    values = adapter.velocity_units(tbl.wheel_radps)
    for row, tick in enumerate(adapter.table_ticks()):
        for wheel in range(tbl.n_wheels):
            cob_id, data = adapter.canopen_pdo(wheel, int(values[row, wheel]))
            assert (tick[wheel].arbitration_id, bytes(tick[wheel].data)) == (cob_id, data)
        sync = tick[-1]
        assert (sync.arbitration_id, sync.dlc) == (0x080, 0)


def test_every_tick_ends_with_sync_after_the_pdos():
    adapter = cs.adapter("canopen", cs.table(rows=10), sync_id=0x081, rpdo_cob_id_base=0x300)
    for tick in list(adapter.table_ticks()) + adapter.ramp_ticks(9, np.ones((3, 4))):
        assert [m.arbitration_id for m in tick] == [0x301, 0x302, 0x303, 0x304, 0x081]


def test_heartbeat_producer_is_seen_operational_by_a_canopen_master():
    tbl = cs.table(rows=30)
    adapter = cs.adapter("canopen", tbl, heartbeat_node_id=0x7E, heartbeat_period_s=0.01)
    channel = cs.channel_name()
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        watcher = network.add_node(canopen.RemoteNode(0x7E, canopen.ObjectDictionary()))
        with cs.CanTransport(interface="virtual", channel=channel) as transport:
            cs.run_loop(transport, adapter)
        assert cs.wait_for(lambda: watcher.nmt.state == "OPERATIONAL")
    finally:
        network.disconnect()
    beats = [i for i, tick in enumerate(adapter.table_ticks())
             if any(m.arbitration_id == 0x77E for m in tick)]
    assert beats == list(range(0, tbl.rows, 10))


@pytest.mark.parametrize("config,key", [
    ({"node_ids": (1, 2, 3)}, "stream.canopen.node_ids"),
    ({"sync_id": 0x202}, "stream.canopen.sync_id"),
])
def test_bad_ids_are_bad_input(config, key):
    with pytest.raises(InputError) as err:
        cs.adapter("canopen", cs.table(rows=5), **config)
    assert key in str(err.value)


def test_default_node_ids_are_wheel_plus_one():
    adapter = cs.adapter("canopen", cs.table(rows=5))
    assert adapter.node_ids == (1, 2, 3, 4) and adapter.rpdo_ids == [0x201, 0x202, 0x203, 0x204]


def test_missing_canopen_package_is_a_clear_input_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "canopen", None)  # import canopen -> ImportError
    with pytest.raises(InputError) as err:
        cs.adapter("canopen", cs.table(rows=5))
    assert "pip install 'omnistream[canopen]'" in str(err.value)


def test_stop_first_tick_is_zero_velocity_sync_then_quick_stop():
    adapter = cs.adapter("canopen", cs.table(rows=5))
    first = adapter.stop_ticks(StopCause.OPERATOR_ABORT, 2, 4)[0]
    ids = [m.arbitration_id for m in first]
    assert ids == [0x201, 0x202, 0x203, 0x204, 0x080, 0x601, 0x602, 0x603, 0x604]
    assert all(bytes(m.data) == bytes(4) for m in first[:4])
    # expedited download of 2 bytes (0x2B) to 0x6040:00, value 0x0002
    assert all(bytes(m.data) == bytes([0x2B, 0x40, 0x60, 0x00, 0x02, 0, 0, 0]) for m in first[5:])


def test_a_late_start_still_sends_every_start_tick():
    # a stalled first tick makes the loop late: table rows may then be skipped, start ticks not
    # (a skipped controlword step would leave the drives disabled for the whole table)
    from streamer.loop import Streamer
    from tests.loopfakes import FakeClock, RecordingTransport
    adapter = cs.adapter("canopen", cs.table(rows=20))
    clock = FakeClock()
    transport = RecordingTransport(clock, stalls={0: 80 * 1_000_000}).open()
    Streamer(transport, adapter, rate_hz=1000.0, max_wheel_accel_radps2=400.0,
             clock_ns=clock.clock_ns, sleep_s=clock.sleep_s).run()
    def frames(tick):
        return [(m.arbitration_id, bytes(m.data)) for m in tick]

    start = adapter.start_ticks()
    assert [frames(s.frames) for s in transport.sent[:len(start)]] == [frames(t) for t in start]
    assert transport.sent[-1].frames[-1].arbitration_id == 0x604  # ... and the stop after them
