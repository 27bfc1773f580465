"""Raw ``struct can_frame`` records on real SocketCAN (vcan0): the native adapter's precomputed
array written with python-can's socketcan socket is what ``candump -L`` sees, byte for byte the
frames python-can sends for the same ``can.Message``s, and cantools decodes it with the project's
DBC to the table's values; a full transmit queue is a TransportError naming ENOBUFS."""

from __future__ import annotations

import errno

import can
from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("cantools", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
import cantools  # noqa: E402
import numpy as np
import pytest

import firmware_protocol as fp
from streamer.errors import TransportError
from streamer.mission import StreamConfig
from streamer.protocols.native import NativeAdapter
from streamer.transport import CanTransport
from tests.helpers import REPO
from tests.loopfakes import FakeTable
from tests.test_vcan_stream import needs_root
from tests.vcan_support import CandumpFrame, full_tx_queue

pytestmark = pytest.mark.vcan

DBC = cantools.database.load_file(str(REPO / "firmware_protocol" / "omnistream.dbc"))
WHEELS = 6  # SETPOINT_0_3, SETPOINT_4_7 and SYNC per tick
ROWS = 200


def adapter() -> NativeAdapter:
    rng = np.random.default_rng(7)
    wheel_radps = rng.uniform(-300.0, 300.0, (ROWS, WHEELS))
    wheel_radps[::9] = 0.0
    return NativeAdapter(FakeTable(wheel_radps, 1000.0), "can", StreamConfig())


def keys(frames: list[CandumpFrame]) -> list[tuple[int, bool, bool, bytes]]:
    return [(f.arbitration_id, f.is_extended_id, f.is_remote_frame, f.data) for f in frames]


def test_records_on_vcan0_are_the_frames_python_can_sends_and_decode_to_the_table(
        vcan_channel: str, candump) -> None:
    native = adapter()
    ticks = native.table_ticks()
    capture = candump()
    with CanTransport(interface="socketcan", channel=vcan_channel, send_timeout_s=1.0) as tx:
        assert tx.writes_records
        for tick in ticks:
            tx.send_tick(tick)
    raw = capture.stop()
    # the same frames as can.Message objects through python-can's own send
    flags = np.full(ROWS, int(fp.Flag.ENABLE), dtype=np.uint8)
    flags[-1] |= int(fp.Flag.LAST)
    frames = fp.encode_can_ticks(native.table.payload_lsb(), 0, flags)
    capture = candump()
    with can.Bus(interface="socketcan", channel=vcan_channel) as bus:
        for row in range(ROWS):
            for ident, data in frames.tick(row):
                bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False), 1.0)
    sent_by_python_can = capture.stop()
    assert (len(raw), len(sent_by_python_can)) == (3 * ROWS, 3 * ROWS)
    assert keys(raw) == keys(sent_by_python_can)
    # the receiving side: cantools and the DBC only
    wheels, syncs = [], []
    for first, second, sync in zip(raw[0::3], raw[1::3], raw[2::3]):
        low = DBC.decode_message(first.arbitration_id, first.data, decode_choices=False, scaling=False)
        high = DBC.decode_message(second.arbitration_id, second.data, decode_choices=False, scaling=False)
        wheels.append([low[f"wheel{i}"] for i in range(4)] + [high[f"wheel{i}"] for i in range(4, 8)])
        syncs.append(DBC.decode_message(sync.arbitration_id, sync.data, decode_choices=False))
        assert fp.crc8(first.data + second.data + sync.data[:3]) == syncs[-1]["crc8"]
    expected = native.table.payload_lsb()
    assert np.array_equal(np.array(wheels)[:, :WHEELS], expected)
    assert np.all(np.array(wheels)[:, WHEELS:] == 0)
    assert [s["seq"] for s in syncs] == list(range(ROWS))
    assert [s["flags"] for s in syncs] == [1] * (ROWS - 1) + [3]


@needs_root
def test_a_full_transmit_queue_is_a_transport_error_naming_enobufs(vcan_channel: str) -> None:
    ticks = adapter().table_ticks()
    with CanTransport(interface="socketcan", channel=vcan_channel, send_timeout_s=0.2) as tx:
        assert tx.writes_records
        with full_tx_queue(vcan_channel):
            with pytest.raises(TransportError, match="No buffer space available") as caught:
                for tick in ticks[:4]:
                    tx.send_tick(tick)
    assert isinstance(caught.value.__cause__, can.CanOperationError)
    assert caught.value.__cause__.error_code == errno.ENOBUFS
