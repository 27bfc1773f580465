"""The safe-stop ramp: linear, every wheel within max_wheel_accel per tick, all wheels
reaching zero together on the last tick; and the native adapter's ramp/stop frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

import firmware_protocol as fp
from streamer.mission import StreamConfig
from streamer.protocols.native import NativeAdapter
from streamer.safestop import StopCause, ramp_steps, ramp_to_zero
from streamer.transport.can_bus import message_from_record
from tests.loopfakes import FakeTable

speeds = arrays(np.float64, st.integers(1, 8), elements=st.floats(-200, 200))


@settings(deadline=None)  # a shared machine: these check values, not time
@given(speeds, st.floats(50.0, 5000.0), st.sampled_from([100.0, 500.0, 1000.0, 4000.0]))
def test_ramp_respects_the_acceleration_limit_and_ends_at_zero(start, accel, rate):
    ramp = ramp_to_zero(start, accel, rate)
    steps = np.abs(np.diff(np.vstack([start, ramp]), axis=0))
    assert np.all(steps <= accel / rate * (1 + 1e-9))
    assert np.all(ramp[-1] == 0.0)
    assert ramp.shape == (ramp_steps(start, accel, rate), start.size)
    # no longer than needed: one tick fewer would break the limit for the fastest wheel
    if ramp.shape[0] > 1:
        assert np.abs(start).max() / (ramp.shape[0] - 1) > accel / rate


@settings(deadline=None)
@given(speeds)
def test_ramp_is_linear_and_keeps_the_wheel_ratios(start):
    ramp = ramp_to_zero(start, 400.0, 1000.0)
    steps = np.diff(np.vstack([start, ramp]), axis=0)
    # linear: every tick takes the same step (from the start speeds to the first tick too)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-9)
    # the ratios between wheels hold on every tick: each tick is parallel to the start vector
    cross = ramp[:, :, None] * start[None, None, :] - ramp[:, None, :] * start[None, :, None]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9 * max(1.0, float(np.abs(start).max())) ** 2)
    # and it shrinks towards zero, never past it
    assert np.all(np.abs(ramp) <= np.abs(start) + 1e-12)
    assert np.all(ramp * start >= 0.0)


def test_a_base_at_rest_still_gets_one_stop_flagged_tick():
    assert ramp_to_zero(np.zeros(3), 400.0, 1000.0).shape == (1, 3)


@pytest.mark.parametrize("bad", [(0.0, 1000.0), (400.0, 0.0), (-1.0, 1000.0)])
def test_nonpositive_limits_are_refused(bad):
    with pytest.raises(ValueError):
        ramp_to_zero(np.ones(3), *bad)


def native(kind: str, rows: int = 5) -> NativeAdapter:
    return NativeAdapter(FakeTable(np.full((rows, 3), 10.0), 1000.0), kind, StreamConfig())


@pytest.mark.parametrize("cause", list(StopCause))
def test_native_can_ramp_and_stop_frames_decode_as_stop_ticks(cause):
    adapter = native("can")
    ramp = adapter.ramp_ticks(4, ramp_to_zero(np.full(3, 10.0), 400.0, 1000.0))
    stop = adapter.stop_ticks(cause, 4, len(ramp))
    latch = fp.CanLatch(3)
    messages = [message_from_record(record) for tick in ramp for record in tick]
    applied = [latch.feed(m.arbitration_id, m.data) for m in messages]
    applied = [a for a in applied if a is not None]
    assert [a.seq for a in applied] == list(range(5, 5 + len(ramp)))
    assert all(a.flags == fp.Flag.ENABLE | fp.Flag.STOP for a in applied)
    assert applied[0].wheel_lsb == (960, 960, 960) and applied[-1].wheel_lsb == (0, 0, 0)
    for tick in stop:
        for m in map(message_from_record, tick):
            latch.feed(m.arbitration_id, m.data)
    assert latch.stop_count == 3 and latch.stop_reason == int(cause)


def test_native_serial_stop_frames_continue_the_seq():
    adapter = native("serial")
    stop = adapter.stop_ticks(StopCause.FAULT, 4, 25)
    decoder = fp.SerialStreamDecoder()
    msgs = [m for tick in stop for frame in tick for m in decoder.feed(frame)]
    assert [(m.seq, int(m.reason)) for m in msgs] == [(30, 2), (31, 2), (32, 2)]


def test_native_table_ticks_flag_enable_and_last():
    adapter = native("can", rows=4)
    latch = fp.CanLatch(3)
    applied = [a for tick in adapter.table_ticks() for m in map(message_from_record, tick)
               if (a := latch.feed(m.arbitration_id, m.data)) is not None]
    assert [int(a.flags) for a in applied] == [1, 1, 1, 3]
    assert [a.seq for a in applied] == [0, 1, 2, 3]


def test_native_refuses_more_wheels_than_it_carries():
    from streamer.errors import InputError
    with pytest.raises(InputError, match="at most 8 wheels"):
        NativeAdapter(FakeTable(np.zeros((3, 9)), 1000.0), "can", StreamConfig())


def test_native_refuses_an_unknown_transport_kind():
    from streamer.errors import InputError
    with pytest.raises(InputError, match="runs on can or serial"):
        native("carrier-pigeon")
