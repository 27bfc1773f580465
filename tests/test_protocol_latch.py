"""CanLatch, the firmware's receive rules in Python: latch, apply on a valid SYNC,
count every kind of rejected frame, STOP and watchdog."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from firmware_protocol import (WATCHDOG_MS, AppliedSetpoint, CanLatch, EncodeError, Flag, StatusFlag,
                               StopReason, encode_can_stop, encode_can_tick)

E = Flag.ENABLE


def feed_all(latch: CanLatch, frames, t_s: float | None = None) -> list[AppliedSetpoint]:
    results = [latch.feed(i, d, t_s) for i, d in frames]
    return [r for r in results if r is not None]


@settings(deadline=None)
@given(st.lists(st.integers(-32768, 32767), min_size=1, max_size=8), st.integers(0, 65535),
       st.integers(0, 255))
def test_valid_tick_is_applied_on_sync_only(wheels, seq, flags):
    latch = CanLatch(len(wheels))
    frames = encode_can_tick(wheels, seq, flags)
    assert [latch.feed(i, d) for i, d in frames[:-1]] == [None] * (len(frames) - 1)
    applied = latch.feed(*frames[-1])
    assert applied == AppliedSetpoint(seq, Flag(flags), tuple(wheels))
    assert latch.errors.rejected == 0 and latch.applied_count == 1
    assert latch.output_lsb == (tuple(wheels) if flags & E else (0,) * len(wheels))


def test_corrupted_setpoint_is_rejected_by_the_crc():
    latch = CanLatch(3)
    frames = encode_can_tick([10, 20, 30], 1, E)
    bad = bytearray(frames[0][1])
    bad[2] ^= 0x10
    assert latch.feed(frames[0][0], bytes(bad)) is None
    assert latch.feed(*frames[1]) is None
    assert latch.errors.crc == 1 and latch.applied_count == 0 and latch.output_lsb == (0, 0, 0)


def test_sync_without_its_setpoint_frame_is_rejected():
    latch = CanLatch(6)
    first = encode_can_tick([1, 2, 3, 4, 5, 6], 1, E)
    assert len(feed_all(latch, first)) == 1
    second = encode_can_tick([1, 2, 3, 4, 5, 6], 2, E)  # same setpoints: only the check can tell
    assert feed_all(latch, [second[0], second[2]]) == []
    assert latch.errors.missing_setpoint == 1


def test_seq_gap_is_counted_but_the_tick_is_applied():
    latch = CanLatch(2)
    feed_all(latch, encode_can_tick([1, 1], 65535, E))
    feed_all(latch, encode_can_tick([2, 2], 0, E))  # wrap is not a gap
    applied = feed_all(latch, encode_can_tick([3, 3], 5, E))
    assert [a.seq for a in applied] == [5] and latch.errors.seq_gap == 1


@pytest.mark.parametrize("arbitration_id, data, kind", [
    (0x100, bytes(7), "bad_length"),
    (0x102, bytes(3), "bad_length"),
])
def test_malformed_frames_are_counted(arbitration_id, data, kind):
    latch = CanLatch(4)
    assert latch.feed(arbitration_id, data) is None
    assert latch.errors.as_dict()[kind] == 1 and latch.errors.rejected == 1


@pytest.mark.parametrize("arbitration_id", [0x0FF, 0x108, 0x000, 0x7FF])
def test_foreign_traffic_is_ignored(arbitration_id):
    latch = CanLatch(4)
    assert latch.feed(arbitration_id, bytes(8)) is None
    assert latch.errors.rejected == 0


@pytest.mark.parametrize("frame, reason", [
    (encode_can_stop(StopReason.OPERATOR_ABORT), StopReason.OPERATOR_ABORT),
    ((0x103, b"\x07"), 7),
    ((0x103, b""), StopReason.EMERGENCY),
])
def test_any_stop_frame_stops_the_motors(frame, reason):
    latch = CanLatch(3)
    feed_all(latch, encode_can_tick([5, 6, 7], 0, E))
    assert latch.output_lsb == (5, 6, 7)
    latch.feed(*frame)
    assert latch.stopped and latch.stop_reason == reason and latch.output_lsb == (0, 0, 0)
    assert latch.status().status & StatusFlag.STOPPED


def test_new_stream_after_stop_rearms_without_a_seq_gap():
    latch = CanLatch(1)
    feed_all(latch, encode_can_tick([5], 100, E))
    latch.feed(*encode_can_stop(StopReason.END_OF_TABLE))
    feed_all(latch, encode_can_tick([9], 0, E))
    assert not latch.stopped and latch.output_lsb == (9,) and latch.errors.seq_gap == 0


def test_watchdog_zeroes_the_motors_after_watchdog_ms():
    latch = CanLatch(2)
    feed_all(latch, encode_can_tick([5, 6], 0, E), t_s=1.0)
    assert not latch.check_watchdog(1.0 + WATCHDOG_MS / 1000 * 0.99)
    assert latch.output_lsb == (5, 6)
    assert latch.check_watchdog(1.0 + WATCHDOG_MS / 1000 * 1.01)
    assert latch.output_lsb == (0, 0) and latch.watchdog_trips == 1
    assert latch.status().status == StatusFlag.WATCHDOG
    feed_all(latch, encode_can_tick([7, 8], 1, E), t_s=1.1)
    assert latch.output_lsb == (7, 8) and latch.status().status == StatusFlag.ENABLED


def test_status_reports_counters():
    latch = CanLatch(1)
    feed_all(latch, encode_can_tick([5], 3, E))
    latch.feed(0x102, b"\x04\x00\x01\x00")  # bad CRC
    faults = latch.faults()
    assert (latch.last_applied.seq, faults.rx_errors) == (3, 1)


def test_control_frames_are_not_the_latchs():
    latch = CanLatch(4)
    assert latch.feed(0x107, bytes(8)) is None and latch.errors.rejected == 0


@pytest.mark.parametrize("n_wheels", [0, 9])
def test_wheel_count_is_checked(n_wheels):
    with pytest.raises(EncodeError):
        CanLatch(n_wheels)


@settings(deadline=None)
@given(st.lists(st.tuples(st.integers(0x0F0, 0x110), st.binary(max_size=8)), max_size=60),
       st.integers(1, 8))
def test_random_frames_never_raise_and_a_valid_tick_still_applies(frames, n_wheels):
    latch = CanLatch(n_wheels)
    for arbitration_id, data in frames:
        latch.feed(arbitration_id, data)
    wheels = list(range(1, n_wheels + 1))
    applied = feed_all(latch, encode_can_tick(wheels, 7, E))
    assert applied == [AppliedSetpoint(7, E, tuple(wheels))]
