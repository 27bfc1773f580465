"""Serial frames: round trips, the vectorised encoder, and the stream decoder's
resynchronisation and error counts."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from .protocol_strategies import control_values, status_values

from firmware_protocol import (EncodeError, ErrorFlag, Flag, SerialControl, SerialFeedback, SerialSetpoint,
                               SerialStatus, SerialStop,
                               SerialStreamDecoder, StatusFlag, StopReason, cobs_encode,
                               crc16_ccitt_false, decode_serial_frame, encode_serial_frame,
                               encode_serial_setpoint, encode_serial_stop, encode_serial_ticks)
from firmware_protocol.definition import SERIAL_MAX_ENCODED

i16 = st.integers(-32768, 32767)
u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)
wheel_lists = st.lists(i16, min_size=1, max_size=8).map(tuple)
serial_messages = st.one_of(
    st.builds(SerialSetpoint, u16, u8.map(Flag), wheel_lists),
    st.builds(SerialStop, u16, st.sampled_from(list(StopReason))),
    st.builds(SerialStatus, u16, status_values),
    st.builds(SerialControl, u16, control_values),
    st.builds(SerialFeedback, u16, wheel_lists),
)


def raw_frame(body: bytes) -> bytes:
    """A frame with a correct CRC over any body, COBS-framed between two 0x00 (to build odd frames)."""
    return b"\x00" + cobs_encode(body + struct.pack("<H", crc16_ccitt_false(body))) + b"\x00"


@settings(deadline=None)
@given(serial_messages)
def test_every_message_round_trips(message):
    framed = encode_serial_frame(message)
    assert framed[0] == 0 == framed[-1] and 0 not in framed[1:-1]  # 0x00, COBS bytes, 0x00
    assert decode_serial_frame(framed[1:-1]) == message


@settings(deadline=None)
@given(serial_messages, st.integers(1, 7))
def test_stream_decoder_reassembles_any_chunking(message, chunk):
    stream = encode_serial_frame(message) * 3
    decoder = SerialStreamDecoder()
    got = sum((decoder.feed(stream[i:i + chunk]) for i in range(0, len(stream), chunk)), [])
    assert got == [message] * 3 and decoder.errors.total == 0


def test_worked_example_bytes():
    framed = encode_serial_setpoint(7, Flag.ENABLE, [100, -100, 0])
    body = bytes.fromhex("01070001036400 9cff 0000".replace(" ", ""))
    assert framed == b"\x00" + cobs_encode(body + struct.pack("<H", crc16_ccitt_false(body))) + b"\x00"


@settings(deadline=None)
@given(st.integers(1, 8), st.integers(0, 30), st.integers(0, 70_000), st.data())
def test_vectorised_ticks_equal_per_frame_encoding(n_wheels, rows, seq0, data):
    table = np.array(data.draw(st.lists(st.lists(i16, min_size=n_wheels, max_size=n_wheels),
                                        min_size=rows, max_size=rows)), dtype=np.int16).reshape(rows, n_wheels)
    flags = np.array(data.draw(st.lists(u8, min_size=rows, max_size=rows)), dtype=np.uint8)
    expected = [encode_serial_setpoint(seq0 + r, int(flags[r]), table[r].tolist()) for r in range(rows)]
    assert encode_serial_ticks(table, seq0, flags) == expected


GOOD = encode_serial_setpoint(1, Flag.ENABLE, [1, 2, 3, 4])
BAD_CRC = bytearray(GOOD)
BAD_CRC[-2] ^= 0x01 if BAD_CRC[-2] != 0x01 else 0x03


@pytest.mark.parametrize("junk, kind", [
    (b"\x7fgarbage\x00", "cobs"),
    (GOOD[:6] + b"\x00", "cobs"),  # cut inside a COBS block
    (raw_frame(bytes.fromhex("0101000104") + bytes(6)), "truncated"),  # n = 4, 3 wheels sent
    (raw_frame(bytes.fromhex("010100")), "truncated"),  # header only
    (raw_frame(bytes.fromhex("0101000101") + bytes(4)), "oversize"),  # n = 1, 2 wheels sent
    (raw_frame(bytes.fromhex("0101000109") + bytes(18)), "oversize"),  # n = 9
    (b"\x05" * (SERIAL_MAX_ENCODED + 40) + b"\x00", "oversize"),  # no delimiter in time
    (bytes(BAD_CRC), "crc"),
    (raw_frame(bytes.fromhex("020100")), "unknown_type"),
])
def test_decoder_counts_the_error_and_resynchronises(junk, kind):
    decoder = SerialStreamDecoder()
    messages = decoder.feed(GOOD + junk + GOOD)
    assert len(messages) == 2 and decoder.frames == 2
    assert decoder.errors.as_dict()[kind] == 1 and decoder.errors.total == 1


def test_long_garbage_across_chunks_counts_one_oversize():
    decoder = SerialStreamDecoder()
    for _ in range(10):
        assert decoder.feed(b"\x11" * 20) == []
    assert decoder.feed(b"\x00" + GOOD) == [decode_serial_frame(GOOD[1:-1])]
    assert decoder.errors.oversize == 1 and decoder.errors.total == 1


def test_idle_delimiters_are_not_errors():
    decoder = SerialStreamDecoder()
    assert len(decoder.feed(b"\x00\x00" + GOOD + b"\x00\x00")) == 1
    assert decoder.errors.total == 0


@pytest.mark.parametrize("call", [
    lambda: encode_serial_setpoint(0, 0, []),
    lambda: encode_serial_setpoint(0, 0, [0] * 9),
    lambda: encode_serial_setpoint(0, 0, [32768]),
    lambda: encode_serial_setpoint(0, 300, [0]),
    lambda: encode_serial_stop(0, 256),
    lambda: encode_serial_ticks(np.array([[-40000]]), 0, 0),
])
def test_out_of_range_values_raise_encode_error(call):
    with pytest.raises(EncodeError):
        call()


@settings(deadline=None)
@given(st.binary(max_size=300), serial_messages)
def test_any_garbage_then_a_delimiter_never_raises_and_the_next_frame_gets_through(garbage, message):
    decoder = SerialStreamDecoder()
    decoder.feed(garbage)
    assert decoder.feed(b"\x00" + encode_serial_frame(message))[-1:] == [message]
