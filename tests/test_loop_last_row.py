"""The final row (LAST) goes out even when the tick due for it is late, on a fake clock:
a stall past the end of the table sends the last row, not nothing, and the native adapter's
LAST flag is on it; the ramp and the STOP ticks follow with the seq continued."""

from __future__ import annotations

import numpy as np

import firmware_protocol as fp
from streamer.loop import Streamer
from streamer.mission import StreamConfig
from streamer.protocols.native import NativeAdapter
from streamer.safestop import StopCause
from streamer.transport.can_bus import message_from_record
from tests.loopfakes import FakeClock, FakeTable, RecordingTransport, label_adapter

RATE_HZ = 1000.0
PERIOD_NS = 1_000_000


def test_a_tick_late_past_the_end_of_the_table_sends_the_last_row():
    clock = FakeClock()
    # the send of row 47 returns 5.5 periods after its deadline; the next tick may leave half a
    # period later, when row 53 would be due: past the end, so the last row (49) goes out and
    # row 48 is the one row skipped
    transport = RecordingTransport(clock, stalls={47: 5 * PERIOD_NS + PERIOD_NS // 2}).open()
    streamer = Streamer(transport, label_adapter(50, RATE_HZ), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=400.0, clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    result = streamer.run()
    rows = [label[1] for label in transport.labels("row")]
    assert rows == list(range(48)) + [49]
    assert result.table.skipped == 1 and result.table.last_index == 49
    assert result.cause is StopCause.END_OF_TABLE and result.stop_sent


class CanRecording(RecordingTransport):
    kind = "can"


def test_the_native_last_flag_goes_out_after_a_late_tick():
    clock = FakeClock()
    rows = 40
    table = FakeTable(np.linspace(1.0, 12.0, rows * 3).reshape(rows, 3), RATE_HZ)
    transport = CanRecording(clock, stalls={36: 9 * PERIOD_NS + PERIOD_NS // 2}).open()
    streamer = Streamer(transport, NativeAdapter(table, "can", StreamConfig()), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=400.0, clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    result = streamer.run()
    latch = fp.CanLatch(3)
    applied = [a for sent in transport.sent for m in map(message_from_record, sent.frames)
               if (a := latch.feed(m.arbitration_id, m.data)) is not None]
    table_ticks = [a for a in applied if not a.flags & fp.Flag.STOP]
    assert [a.seq for a in table_ticks] == list(range(37)) + [rows - 1]
    assert table_ticks[-1].flags == fp.Flag.ENABLE | fp.Flag.LAST
    assert table_ticks[-1].wheel_lsb == tuple(table.payload_lsb()[-1].tolist())
    ramp = [a for a in applied if a.flags & fp.Flag.STOP]
    assert [a.seq for a in ramp] == list(range(rows, rows + result.ramp_len))
    assert latch.stop_count == 3 and result.stop_sent
