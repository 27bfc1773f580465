"""Raw frames: a whole table as one array of ``struct can_frame`` records (CAN) or one buffer
(serial), byte-identical to what python-can packs for a ``can.Message`` and to the per-tick
scalar encoders; the CAN transport turns records back into the same messages on a virtual bus."""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest
from can.interfaces.socketcan.socketcan import build_can_frame

import firmware_protocol as fp
from streamer.mission import StreamConfig
from streamer.protocols.frames import CanRecordTicks, SerialBufferTicks
from streamer.protocols.native import NativeAdapter
from streamer.transport import CanTransport
from streamer.transport.can_bus import message_from_record
from tests.loopfakes import FakeTable


def random_table(rows: int, wheels: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    table = rng.integers(-32768, 32768, (rows, wheels)).astype(np.int16)
    table[::7] = 0  # rows full of zeros: COBS code bytes everywhere
    return table


@pytest.mark.parametrize("wheels", [1, 3, 4, 5, 8])
def test_records_are_what_python_can_packs_for_the_same_frames(wheels):
    table = random_table(300, wheels, wheels)
    flags = np.full(300, int(fp.Flag.ENABLE), dtype=np.uint8)
    flags[-1] |= int(fp.Flag.LAST)
    frames = fp.encode_can_ticks(table, 65400, flags, base_id=0x2A0)  # seq wraps through 0
    records = frames.records()
    assert records.shape == (300, frames.frames_per_tick, fp.CAN_FRAME_RECORD_SIZE)
    for row in range(300):
        # today's scalar path: encode_can_tick, then a can.Message as python-can sends it
        scalar = fp.encode_can_tick(table[row].tolist(), 65400 + row, int(flags[row]), 0x2A0)
        packed = [build_can_frame(can.Message(arbitration_id=i, data=d, is_extended_id=False))
                  for i, d in scalar]
        assert [records[row, j].tobytes() for j in range(len(scalar))] == packed, row


@pytest.mark.parametrize("ident, data, extended", [(0x000, b"", False), (0x7FF, b"\x01\x02", False),
                                                   (0x1ABCDE0F, bytes(range(8)), True)])
def test_one_record_matches_python_can_and_reads_back(ident, data, extended):
    record = fp.can_frame_record(ident, data, is_extended_id=extended)
    assert record == build_can_frame(can.Message(arbitration_id=ident, data=data,
                                                 is_extended_id=extended))
    msg = message_from_record(record)
    assert (msg.arbitration_id, bytes(msg.data), msg.is_extended_id) == (ident, data, extended)


@pytest.mark.parametrize("bad", [lambda: fp.can_frame_record(0x800, b""),
                                 lambda: fp.can_frame_record(0x100, bytes(9))])
def test_a_record_that_cannot_exist_is_refused(bad):
    with pytest.raises(fp.EncodeError):
        bad()


@pytest.mark.parametrize("width", [0, 1, 2, 9, 21, 200, 253])
def test_cobs_of_all_rows_at_once_equals_cobs_of_each_row(width):
    rng = np.random.default_rng(width)
    rows = rng.integers(0, 3, (200, width)).astype(np.uint8)  # many zeros, runs of them
    rows[:3] = 0
    rows[3:6] = 7
    encoded = fp.cobs_encode_rows(rows)
    assert [encoded[r].tobytes() for r in range(200)] == [fp.cobs_encode(r.tobytes()) for r in rows]


def test_cobs_rows_refuse_more_than_one_block():
    with pytest.raises(ValueError):
        fp.cobs_encode_rows(np.ones((2, 254), dtype=np.uint8))


@pytest.mark.parametrize("wheels", [1, 4, 8])
def test_serial_buffer_holds_the_scalar_frames_back_to_back(wheels):
    table = random_table(257, wheels, 10 + wheels)
    buffer, offsets = fp.encode_serial_buffer(table, 65500, int(fp.Flag.ENABLE))
    assert offsets[0] == 0 and offsets[-1] == len(buffer) and np.all(np.diff(offsets) > 0)
    scalar = [fp.encode_serial_setpoint(65500 + r, int(fp.Flag.ENABLE), table[r].tolist())
              for r in range(257)]
    assert b"".join(scalar) == buffer
    ticks = SerialBufferTicks(buffer, offsets)
    assert [tick[0] for tick in ticks] == scalar and ticks[-1] == (scalar[-1],)


def test_native_can_ticks_are_one_array_no_bigger_than_the_payload_frames():
    table = FakeTable(np.linspace(-5.0, 5.0, 4000).reshape(1000, 4), 1000.0)
    ticks = NativeAdapter(table, "can", StreamConfig()).table_ticks()
    assert isinstance(ticks, CanRecordTicks)
    assert ticks.nbytes == 1000 * 2 * fp.CAN_FRAME_RECORD_SIZE  # SETPOINT_0_3 + SYNC per row
    assert all(len(tick) == 2 and all(len(f) == 16 for f in tick) for tick in ticks)
    latch = fp.CanLatch(4)
    applied = [a for tick in ticks for m in map(message_from_record, tick)
               if (a := latch.feed(m.arbitration_id, m.data)) is not None]
    assert [a.wheel_lsb for a in applied] == [tuple(r) for r in table.payload_lsb().tolist()]
    assert ticks[-1] == ticks[999] and ticks[0:2] == [ticks[0], ticks[1]]
    with pytest.raises(IndexError):
        ticks[1000]


def test_records_sent_on_a_virtual_bus_arrive_as_the_same_messages():
    channel = f"raw-frames-{uuid.uuid4().hex[:8]}"
    table = random_table(20, 5, 3)
    frames = fp.encode_can_ticks(table, 0, int(fp.Flag.ENABLE))
    ticks = CanRecordTicks(frames.records())
    with can.Bus(interface="virtual", channel=channel) as rx:
        with CanTransport(interface="virtual", channel=channel) as tx:
            for tick in ticks:
                tx.send_tick(tick)
            tx.send(fp.can_frame_record(0x7AB, b"\x05"))  # bytes work too
            tx.send(can.Message(arbitration_id=0x123, data=b"\x09", is_extended_id=False))
        got = [rx.recv(timeout=1.0) for _ in range(20 * 3 + 2)]
    expected = [f for row in range(20) for f in frames.tick(row)] + [(0x7AB, b"\x05"), (0x123, b"\x09")]
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == expected
    assert not any(m.is_extended_id for m in got)
