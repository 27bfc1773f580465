"""CAN codec of the native protocol: round trips of every message, the vectorised
table encoder against the per-tick one, and decode errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from .protocol_strategies import control_values, status_values

from firmware_protocol import (CAN_MESSAGES, DEFAULT_BASE_ID, CanFeedback, CanSetpoint,
                               CanStop, CanSync, DecodeError, EncodeError, ErrorFlag, Flag,
                               StatusFlag, StopReason, ControlConfigA, Mode, ReceiverState,
                               StatusState, can_frame_record, can_id, crc8, decode_can_frame,
                               encode_can_frame, encode_can_stop, encode_can_tick, encode_can_ticks)

i16 = st.integers(-32768, 32767)
u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)
wheels4 = st.tuples(i16, i16, i16, i16)
base_ids = st.integers(0, 0x7F8)
bank = st.sampled_from([0, 4])
can_messages = st.one_of(
    st.builds(CanSetpoint, bank, wheels4),
    st.builds(CanSync, u16, u8.map(Flag), u8),
    st.builds(CanStop, st.sampled_from(list(StopReason))),
    st.builds(CanFeedback, bank, wheels4),
    status_values,
    control_values,
)


@settings(deadline=None)
@given(can_messages, base_ids)
def test_every_message_round_trips(message, base_id):
    arbitration_id, data = encode_can_frame(message, base_id)
    assert decode_can_frame(arbitration_id, data, base_id) == message


@pytest.mark.parametrize("spec", CAN_MESSAGES, ids=lambda m: m.name)
def test_encoded_length_is_the_definition_dlc(spec):
    limits = {"SETPOINT": CanSetpoint(0, (-32768, 32767, 0, -1)),
              "FEEDBACK": CanFeedback(4, (32767, -32768, 1, 0))}
    samples = {"SYNC": CanSync(65535, Flag(15), 255), "STOP": CanStop(StopReason.EMERGENCY),
               "STATUS": StatusState(ReceiverState.ARMED, StatusFlag(15), ErrorFlag(31), 1, 2),
               "CONTROL": ControlConfigA(1, 3, Mode.BUFFERED, 1_000_000)}
    message = samples.get(spec.name) or limits[spec.name.split("_")[0]]
    if hasattr(message, "first_wheel"):
        message = type(message)(spec.fields[0].index_base, message.wheel_lsb)
    arbitration_id, data = encode_can_frame(message)
    assert (arbitration_id, len(data)) == (DEFAULT_BASE_ID + spec.id_offset, spec.dlc)


def test_int16_limits_are_little_endian_on_the_wire():
    frames = encode_can_tick([-32768, 32767, -1, 1], 0x1234, Flag.ENABLE | Flag.LAST)
    assert frames[0] == (0x100, bytes.fromhex("0080ff7fffff0100"))
    head = bytes.fromhex("341203")
    assert frames[1] == (0x102, head + bytes((crc8(frames[0][1] + head),)))


@settings(deadline=None)
@given(st.lists(i16, min_size=1, max_size=8), st.integers(0, 200_000), u8, base_ids)
def test_tick_frames_decode_back(wheels, seq, flags, base_id):
    frames = encode_can_tick(wheels, seq, flags, base_id)
    assert len(frames) == (2 if len(wheels) > 4 else 1) + 1
    decoded = [decode_can_frame(i, d, base_id) for i, d in frames]
    got = sum((list(m.wheel_lsb) for m in decoded[:-1]), [])
    assert got[:len(wheels)] == wheels and not any(got[len(wheels):])
    assert decoded[-1].seq == seq % 65536 and decoded[-1].flags == flags


@settings(deadline=None)
@given(st.integers(1, 8), st.integers(0, 40), st.integers(0, 70_000), st.data())
def test_vectorised_ticks_equal_per_tick_encoding(n_wheels, rows, seq0, data):
    table = np.array(data.draw(st.lists(st.lists(i16, min_size=n_wheels, max_size=n_wheels),
                                        min_size=rows, max_size=rows)), dtype=np.int16).reshape(rows, n_wheels)
    flags = np.array(data.draw(st.lists(u8, min_size=rows, max_size=rows)), dtype=np.uint8)
    ticks = encode_can_ticks(table, seq0, flags, 0x200)
    assert ticks.rows == rows
    records = ticks.records()  # what the stream sends on SocketCAN
    for row in range(rows):
        expected = encode_can_tick(table[row].tolist(), seq0 + row, int(flags[row]), 0x200)
        assert ticks.tick(row) == expected
        assert [bytes(r) for r in records[row]] == [can_frame_record(i, d) for i, d in expected]


def test_tick_frames_are_read_only():
    ticks = encode_can_ticks(np.zeros((3, 3), np.int16), 0, Flag.ENABLE)
    with pytest.raises(ValueError):
        ticks.data[0, 0, 0] = 1


@pytest.mark.parametrize("call", [
    lambda: encode_can_tick([32768], 0, 0),
    lambda: encode_can_tick([-32769], 0, 0),
    lambda: encode_can_tick([], 0, 0),
    lambda: encode_can_tick([0] * 9, 0, 0),
    lambda: encode_can_tick([1.5], 0, 0),
    lambda: encode_can_tick([0], -1, 0),
    lambda: encode_can_tick([0], 0, 256),
    lambda: encode_can_tick([0], 0, 0, base_id=0x7F9),
    lambda: encode_can_ticks(np.array([[40000]]), 0, 0),
    lambda: encode_can_ticks(np.array([[0.5]]), 0, 0),
    lambda: encode_can_ticks(np.zeros((2, 9), np.int16), 0, 0),
    lambda: encode_can_ticks(np.zeros((2, 2), np.int16), 0, np.array([0, 300])),
    lambda: encode_can_stop(256),
    lambda: can_id("NOPE"),
])
def test_out_of_range_values_raise_encode_error(call):
    with pytest.raises(EncodeError):
        call()


@pytest.mark.parametrize("arbitration_id, data", [
    (0x0FF, b""),  # below the block
    (0x107, b"\x00"),  # reserved id of the block
    (0x108, b"\x00"),  # above the block
    (0x102, b"\x00\x00\x00"),  # SYNC with DLC 3
    (0x100, bytes(7)),  # SETPOINT with DLC 7
    (0x103, b""),  # STOP with DLC 0
])
def test_bad_frames_raise_decode_error(arbitration_id, data):
    with pytest.raises(DecodeError):
        decode_can_frame(arbitration_id, data)


def test_unknown_stop_reason_decodes_to_its_code():
    assert decode_can_frame(0x103, b"\x09") == CanStop(9)
    assert encode_can_stop(StopReason.OPERATOR_ABORT) == (0x103, b"\x01")
