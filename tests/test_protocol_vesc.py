"""VESC CAN adapter, checked by a decoder written from the VESC firmware's public source.

What was read (repository vedderb/bldc, via the search tool):
* documentation/comm_can.md: every VESC frame is a 29-bit extended id with the
  command id in bits 15..8 and the VESC id in bits 7..0; "simple" commands carry
  a 32-bit big-endian signed number; command ids CAN_PACKET_SET_CURRENT = 1
  (scale 1000, A), CAN_PACKET_SET_CURRENT_BRAKE = 2 (scale 1000, A),
  CAN_PACKET_SET_RPM = 3, CAN_PACKET_STATUS = 9.
* comm/comm_can.c, comm_can_set_rpm(): ``buffer_append_int32(buffer, (int32_t)rpm, ...)``
  sent to ``controller_id | ((uint32_t)CAN_PACKET_SET_RPM << 8)``, i.e. ERPM unscaled.
* util/buffer.c, buffer_get_int32(): ``b[0] << 24 | b[1] << 16 | b[2] << 8 | b[3]``, and
  buffer_get_float32(buffer, scale) = that int32 / scale (the firmware's decode of
  SET_RPM uses scale 1e0, of the currents 1e3).
The decoder below follows those lines, independently of streamer/protocols/vesc.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from streamer.errors import InputError
from streamer.safestop import StopCause
from tests import controller_support as cs

VESC_PACKET = {1: "SET_CURRENT", 2: "SET_CURRENT_BRAKE", 3: "SET_RPM", 9: "STATUS"}
VESC_SCALE = {"SET_CURRENT": 1e3, "SET_CURRENT_BRAKE": 1e3, "SET_RPM": 1e0}


def buffer_get_int32(b: bytes) -> int:
    """util/buffer.c buffer_get_int32: big-endian, then the uint32 is read as int32."""
    res = (b[0] << 24) | (b[1] << 16) | (b[2] << 8) | b[3]
    return res - (1 << 32) if res & 0x80000000 else res


def vesc_decode(msg) -> tuple[int, str, float]:
    """(VESC id, command name, value in its unit) as the firmware reads a simple command."""
    assert msg.is_extended_id and msg.dlc == 4
    controller_id = msg.arbitration_id & 0xFF
    command = VESC_PACKET[(msg.arbitration_id >> 8) & 0xFF]
    assert msg.arbitration_id >> 16 == 0  # B28..B16 unused
    return controller_id, command, buffer_get_int32(bytes(msg.data)) / VESC_SCALE[command]


def expected_erpm(tbl, wheel_radps, pole_pairs):
    robot = tbl.robot
    rpm = np.asarray(wheel_radps) * robot.gear_ratio * np.asarray(robot.directions) * 60 / (2 * math.pi)
    return rpm * pole_pairs


@pytest.mark.parametrize("robot_kw,pole_pairs", [
    ({}, 7), ({"gear_ratio": 9.0}, 7), ({"gear_ratio": 4.0, "directions": [-1, 1, -1, 1]}, 15),
    ({"kind": "omni3"}, 1),
], ids=["plain", "geared", "reversed-15pp", "omni3-1pp"])
def test_erpm_and_ids_match_the_firmwares_set_rpm(robot_kw, pole_pairs):
    tbl = cs.table(rows=50, **robot_kw)
    adapter = cs.adapter("vesc", tbl, pole_pairs=pole_pairs)
    want = expected_erpm(tbl, tbl.wheel_radps, pole_pairs)
    for row, tick in enumerate(adapter.table_ticks()):
        decoded = [vesc_decode(m) for m in tick]
        assert [(cid, cmd) for cid, cmd, _ in decoded] == [(i, "SET_RPM") for i in range(tbl.n_wheels)]
        got = np.array([value for _, _, value in decoded])
        assert np.all(np.abs(got - want[row]) <= 0.5)  # rounded to the nearest ERPM
    assert np.abs(want).max() > 100


def test_controller_ids_from_the_mission():
    adapter = cs.adapter("vesc", cs.table(rows=5), controller_ids=(10, 255, 0, 42))
    assert [vesc_decode(m)[0] for m in adapter.table_ticks()[1]] == [10, 255, 0, 42]
    assert [m.arbitration_id for m in adapter.table_ticks()[1]] == [0x30A, 0x3FF, 0x300, 0x32A]


def test_wrong_number_of_controller_ids_is_bad_input():
    with pytest.raises(InputError) as err:
        cs.adapter("vesc", cs.table(rows=5), controller_ids=(1, 2))
    assert "stream.vesc.controller_ids" in str(err.value)


TABLE4 = cs.table(rows=3)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-2000.0, 2000.0), min_size=4, max_size=4), st.integers(1, 50))
def test_erpm_round_trip_through_the_firmware_decoder(wheel_radps, pole_pairs):
    adapter = cs.adapter("vesc", TABLE4, pole_pairs=pole_pairs)
    tick = adapter.ramp_ticks(0, np.array([wheel_radps]))[0]
    got = [vesc_decode(m)[2] for m in tick]
    want = expected_erpm(TABLE4, np.array(wheel_radps), pole_pairs)
    assert np.all(np.abs(np.array(got) - want) <= 0.5)


@pytest.mark.parametrize("end_state,brake_a,command,value", [
    ("release", 0.0, "SET_CURRENT", 0.0),
    ("brake", 7.25, "SET_CURRENT_BRAKE", 7.25),
    ("none", 0.0, "SET_RPM", 0.0),
])
def test_stop_in_vesc_terms(end_state, brake_a, command, value):
    adapter = cs.adapter("vesc", TABLE4, end_state=end_state, brake_current_a=brake_a)
    stop = adapter.stop_ticks(StopCause.FAULT, 1, 5)
    assert len(stop) >= 2 and all(t == stop[0] for t in stop)
    assert [vesc_decode(m) for m in stop[0]] == [(i, command, value) for i in range(4)]


def test_stream_on_the_virtual_bus_table_then_ramp_to_zero_then_release():
    tbl = cs.table(rows=40)
    adapter = cs.adapter("vesc", tbl)
    result, frames = cs.stream_virtual(adapter)
    assert result.error is None and result.stop_sent
    decoded = [vesc_decode(m) for m in frames]
    rpm = np.array([v for _, cmd, v in decoded if cmd == "SET_RPM"]).reshape(-1, 4)
    assert rpm.shape[0] == tbl.rows + result.ramp_len  # no start sequence for a VESC
    np.testing.assert_allclose(rpm[:tbl.rows], expected_erpm(tbl, tbl.wheel_radps, 7), atol=0.5)
    assert np.all(rpm[-1] == 0)
    tail = decoded[4 * rpm.shape[0]:]
    assert tail and all(cmd == "SET_CURRENT" and v == 0 for _, cmd, v in tail)


@pytest.mark.parametrize("status_hz,bitrate,expected", [
    (0.0, 500_000, 4 * 1000 * 120 / 500_000),
    (50.0, 500_000, (4 * 1000 * 120 + 4 * 50 * 160) / 500_000),
    (50.0, 1_000_000, (4 * 1000 * 120 + 4 * 50 * 160) / 1_000_000),
])
def test_bus_load_counts_29_bit_frames_and_status(status_hz, bitrate, expected):
    # worst-case bits of a 29-bit frame: 80 + 10 * dlc (4-byte SET_RPM 120, 8-byte STATUS 160)
    adapter = cs.adapter("vesc", cs.table(rows=5), status_rate_hz=status_hz)
    assert adapter.bus_load(bitrate) == pytest.approx(expected)
    assert adapter.bus_load(None) == adapter.bus_load(500_000)  # VESC's default CAN baud


# ---------------------------------------------------------------- feedback (read back)

ERPM_LAG = 700


def vesc_status(controller_id: int, erpm_value: int):
    """CAN_PACKET_STATUS as comm_can.md lays it out: int32 ERPM, int16 current x10, int16 duty x1000,
    big-endian (buffer_append_int32/int16)."""
    import can
    data = erpm_value.to_bytes(4, "big", signed=True) + (12).to_bytes(2, "big") + (50).to_bytes(2, "big")
    return can.Message(arbitration_id=controller_id | (9 << 8), data=data, is_extended_id=True)


def lagging_vesc(msg):
    controller_id, command, value = vesc_decode(msg)
    return [vesc_status(controller_id, int(value) - ERPM_LAG)] if command == "SET_RPM" else []


def test_the_feedback_report_has_the_error_from_vesc_status():
    from tests.tablemaker import circle_table
    # at rest every command is 0 ERPM: each STATUS is ERPM_LAG below whichever command it meets
    tbl = circle_table(rows=50, rate_hz=1000.0, speed_mps=0.0, robot_config=cs.robot(gear_ratio=3.0))
    channel = cs.channel_name()
    vesc = cs.Responder(channel, lagging_vesc)
    try:
        session = cs.run_session_virtual(tbl, "vesc", channel, pole_pairs=7, bitrate=1_000_000)
    finally:
        vesc.close()
    wheels = session.feedback.report.wheels
    assert session.result.error is None
    assert all(0 < w.samples <= session.result.frames_sent // 4 for w in wheels)
    lag_radps = ERPM_LAG / 7 / 60 * 2 * math.pi / 3.0
    np.testing.assert_allclose([w.rms_radps for w in wheels], lag_radps, rtol=1e-9)
    np.testing.assert_allclose([w.max_radps for w in wheels], lag_radps, rtol=1e-9)
    assert session.feedback.faults == ()  # STATUS carries no fault code


def test_with_status_off_nothing_is_read_back_unless_asked():
    from streamer.feedback.recorder import FeedbackOptions
    from streamer.session import LinkOptions, run_session
    tbl = cs.table(rows=10)
    stream = cs.adapter("vesc", tbl, status_rate_hz=0.0, bitrate=1_000_000).stream
    link = LinkOptions(interface="virtual", channel=cs.channel_name())
    assert run_session(tbl, stream, link).feedback is None
    asked = run_session(tbl, stream, link, feedback=FeedbackOptions(read=True)).feedback
    assert asked is not None and asked.report.received == 0
    assert asked.lines()[0].startswith("feedback       none received from vesc CAN_PACKET_STATUS")
